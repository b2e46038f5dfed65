"""Press by press: does anything a frame shows order the shared real sample's presses by their force?

The blocked split of gao2018-liver-1-1 trains on ~6 presses and tests on 3 others. A vision model can only
transfer if what a press looks like grows with its force the same way in training and test presses. This
script finds every press (a contiguous stretch with |F| > ``--contact`` N), and at each press's peak frame
measures what the models read, each against the recording's rest state fitted on the training frames
(no label read): the depth displacement (glitches repaired, forcevision/data/quality.py) as displaced
volume and as its 99th percentile, the deformation histogram's displaced volume per pixel (the dh_tcn
encoder's input summary), and the mean absolute change of the image against the rest image (what
``rgb_change`` hands EfficientNet). It prints one row per press and the Spearman rank correlation of
each measure with the peak force over all presses and over the training presses alone.

Run: ``python scripts/real_presses.py [--root ../shared/data/gao2018-liver-1-1]`` (about 20 s).
docs/results.md quotes its table.
"""

from __future__ import annotations

import argparse

import numpy as np
from hydra import compose, initialize_config_dir

from forcevision.config.components import register_component_configs, to_container
from forcevision.data.deformation import deformation_inputs, fit_rest_depths
from forcevision.data.quality import handle_depth_glitches
from forcevision.lit.datamodule import ForceDataModule
from forcevision.runner.finetune import per_frame_targets
from forcevision.utils.paths import config_dir

SPLITS = ("train", "val", "test")


def presses(force: np.ndarray, contact: float) -> list[tuple[int, int]]:
    """(first, last) frame of every contiguous stretch with |F| > ``contact``."""
    inside = np.abs(force) > contact
    edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(np.int8), 0]))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def ranks(values: np.ndarray) -> np.ndarray:
    """Ranks from 0, ties given their mean rank (the p99 displacement is in whole millimetres)."""
    order = np.argsort(values, kind="stable")
    rank = np.empty(len(values))
    rank[order] = np.arange(len(values), dtype=np.float64)
    for value in np.unique(values):
        tied = values == value
        rank[tied] = rank[tied].mean()
    return rank


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation (Pearson's r of the tie-averaged ranks)."""
    return float(np.corrcoef(ranks(a), ranks(b))[0, 1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default="../shared/data/gao2018-liver-1-1")
    parser.add_argument(
        "--contact", type=float, default=3.0, help="|F| (N) above which a frame is in a press"
    )
    args = parser.parse_args()
    register_component_configs()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["data=gao2018", f"data.root={args.root}"])
    dm = ForceDataModule(to_container(cfg.data), 7, 7, ("deformation",), seed=0)
    dm.setup()
    (rec,) = dm.recordings
    rec, _ = handle_depth_glitches(rec, action="repair")
    frames = {s: per_frame_targets(dm.splits[s]).get(0, np.array([], np.int64)) for s in SPLITS}
    fit_rest_depths([rec], {0: frames["train"]}, images=True)
    split_of = {int(f): s for s in SPLITS for f in frames[s]}
    force = np.asarray(rec.target, dtype=np.float64)
    rest_rgb = rec.rest_rgb.astype(np.float32)
    rows = []
    for first, last in presses(force, args.contact):
        peak = first + int(np.argmax(np.abs(force[first : last + 1])))
        disp_mm, valid = deformation_inputs(rec, np.array([peak]))[0] * np.array([1000.0, 1.0])[:, None, None]
        pushed = disp_mm[(valid > 0) & (disp_mm > 2.0)]
        centres = np.clip(disp_mm[valid > 0], -20.0, 10.0)  # the histogram's range, mm
        rows.append(
            {
                "frames": f"{first}–{last}",
                "split": split_of.get(peak, "gap"),
                "peak |F| (N)": abs(force[peak]),
                "volume > 2 mm (mm·px)": float(pushed.sum()),
                "p99 displacement (mm)": float(np.percentile(disp_mm[valid > 0], 99)),
                "histogram volume (mm/px)": float(centres.mean()),
                "image |Δ| (grey levels)": float(np.abs(rec.rgb[peak].astype(np.float32) - rest_rgb).mean()),
            }
        )
    keys = list(rows[0])
    print(" | ".join(keys))
    for row in rows:
        print(" | ".join(f"{row[k]:.2f}" if isinstance(row[k], float) else str(row[k]) for k in keys))
    peak = np.array([r["peak |F| (N)"] for r in rows])
    train = np.array([r["split"] == "train" for r in rows])
    for key in keys[3:]:
        values = np.array([r[key] for r in rows])
        print(
            f"Spearman ρ(peak |F|, {key}): all {len(rows)} presses {spearman(peak, values):+.2f}, "
            f"training presses ({int(train.sum())}) {spearman(peak[train], values[train]):+.2f}"
        )


if __name__ == "__main__":
    main()
