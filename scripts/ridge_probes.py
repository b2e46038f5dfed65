"""Linear probes: how much held-out force a feature carries, before any head is trained on it.

Ridge regression (features standardised on the training frames, α picked on val) from per-frame features to the
force, on the default synthetic liver benchmark and its blocked split, for: EfficientNet-Lite0's pooled
features (raw, and centred on each recording's training median), descriptors of its 7 × 7 feature map minus
each recording's rest map (per-cell median of the training frames), and the deformation histogram. Prints
val / test MAE and test r beside the median baseline (docs/results.md quotes it).

Run: ``python scripts/ridge_probes.py`` (about 3 minutes on 2 cores; extracts the maps once).
"""

from __future__ import annotations

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from forcevision.config.components import register_component_configs, to_container
from forcevision.data.deformation import deformation_inputs, fit_rest_depths
from forcevision.lit.datamodule import ForceDataModule
from forcevision.models.encoders.deformation_histogram import DeformationHistogramEncoder
from forcevision.models.encoders.timm_backbone import create_backbone
from forcevision.runner.finetune import per_frame_targets
from forcevision.utils.paths import config_dir

SPLITS = ("train", "val", "test")
ALPHAS = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)


def ridge(
    x_train: np.ndarray, y_train: np.ndarray, alpha: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Ridge on standardised features: (mean, std, weights, intercept)."""
    mu, sd = x_train.mean(0), x_train.std(0) + 1e-8
    a = (x_train - mu) / sd
    w = np.linalg.solve(a.T @ a + alpha * len(a) * np.eye(a.shape[1]), a.T @ (y_train - y_train.mean()))
    return mu, sd, w, float(y_train.mean())


def probe(name: str, x: dict[str, np.ndarray], y: dict[str, np.ndarray]) -> None:
    """Fit on train for every α, keep the best on val, print val/test MAE and test r."""
    best = None
    for alpha in ALPHAS:
        mu, sd, w, b = ridge(x["train"], y["train"], alpha)
        pred = {s: ((x[s] - mu) / sd) @ w + b for s in ("val", "test")}
        val = float(np.abs(pred["val"] - y["val"]).mean())
        if best is None or val < best[0]:
            test = float(np.abs(pred["test"] - y["test"]).mean())
            best = (val, alpha, test, float(np.corrcoef(pred["test"], y["test"])[0, 1]))
    median = float(np.median(y["train"]))
    base = {s: float(np.abs(y[s] - median).mean()) for s in ("val", "test")}
    print(
        f"{name:44s} α={best[1]:<6g} val {best[0]:6.2f} (median {base['val']:.2f})  "
        f"test {best[2]:6.2f} (median {base['test']:.2f})  r {best[3]:.3f}",
        flush=True,
    )


def main() -> None:
    register_component_configs()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["experiment=dh_tcn_liver"])
    dm = ForceDataModule(to_container(cfg.data), 7, 7, ("deformation",), seed=0)
    dm.setup()
    frames = {s: per_frame_targets(dm.splits[s]) for s in SPLITS}
    fit_rest_depths(dm.recordings, frames["train"])
    y = {s: np.concatenate([dm.recordings[r].target[f] for r, f in frames[s].items()]) for s in SPLITS}

    backbone, _ = create_backbone("tf_efficientnet_lite0", True)
    backbone.eval()
    histogram = DeformationHistogramEncoder()
    per_recording: dict[str, list[np.ndarray]] = {}
    with torch.no_grad():
        for r, rec in enumerate(dm.recordings):
            x = torch.from_numpy(rec.rgb).permute(0, 3, 1, 2).float().div(255.0)
            x = torch.nn.functional.interpolate(x, size=224, mode="bilinear") if x.shape[-1] != 224 else x
            maps = torch.cat(
                [backbone.forward_features((x[i : i + 50] - 0.5) / 0.5) for i in range(0, len(x), 50)]
            )
            maps = maps.numpy()
            rest = np.median(maps[frames["train"][r]], axis=0)
            pooled = maps.mean((2, 3))
            delta = maps - rest
            descriptors = {
                "lite0 pooled": pooled,
                "lite0 pooled − recording's training median": pooled
                - np.median(pooled[frames["train"][r]], 0),
                "lite0 map − rest map: spatial mean of |Δ|": np.abs(delta).mean((2, 3)),
                "lite0 map − rest map: spatial max of Δ": delta.max((2, 3)),
                "lite0 map − rest map: spatial max of |Δ|": np.abs(delta).max((2, 3)),
                "deformation histogram": histogram(
                    torch.from_numpy(deformation_inputs(rec, np.arange(len(rec))))
                ).numpy(),
            }
            for key, value in descriptors.items():
                per_recording.setdefault(key, []).append(value)
    for key, arrays in per_recording.items():
        x = {
            s: np.concatenate([arrays[r][f] for r, f in frames[s].items()]).astype(np.float64) for s in SPLITS
        }
        probe(key, x, y)


if __name__ == "__main__":
    main()
