"""Evaluate a checkpoint on any data: ``python -m forcevision.eval ckpt_path=<file> data=... [data.split=all]``.

Needs nothing but the checkpoint (component configs, normalisation statistics, point-cloud spec and
weights are in it) and the data; writes metrics.json and predictions.csv like a training run.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import lightning as L
from omegaconf import DictConfig, OmegaConf

from forcevision.config import to_container
from forcevision.data.features import canonical_precision
from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule
from forcevision.outputs import atomic_write_text


def load_checkpoint(path: str | Path) -> ForceLitModule:
    """The Lightning module of a checkpoint, on the CPU, in eval mode; a clear error for a bad path."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ckpt_path: '{path}' is not a file")
    return ForceLitModule.load_from_checkpoint(path, map_location="cpu", weights_only=False).eval()


def run(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``cfg.ckpt_path`` on ``cfg.data``; return the metrics written to the run dir."""
    from forcevision.train import (
        baselines,
        evaluate,
        run_output_dir,
        serve_features,
        write_figures,
        write_outputs,
    )

    started = time.perf_counter()
    module = load_checkpoint(cfg.ckpt_path)
    est = module.estimator
    data_cfg = to_container(cfg.data)
    data_cfg["points"] = dict(module.hparams.points or data_cfg.get("points") or {})  # as in training
    dm = ForceDataModule(data_cfg, est.lookbehind, est.lookahead, est.input_keys)
    dm.setup()
    precision = cfg.extract.get("precision") or module.hparams.get("extract_precision", "32")
    serve_features(est, dm, cfg, dm.eval_splits, precision=str(precision))
    bin_width = float(cfg.metrics.bin_width or module.hparams.bin_width)
    module.max_abs_force = dm.max_abs_force  # percent-of-max of the evaluated data
    module.hparams["bin_width"] = bin_width
    trainer = L.Trainer(
        accelerator=str(cfg.accelerator),
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_model_summary=False,
    )
    results, rows = evaluate(trainer, module, dm)
    out_dir = run_output_dir(cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    metrics: dict[str, Any] = dict(results)
    metrics["baselines"] = baselines(dm, bin_width, train_median=module.hparams.get("train_median"))
    metrics["pretrained"] = dict(module.hparams.pretrained or {})
    metrics["max_abs_force"] = dm.max_abs_force
    metrics["checkpoint"] = str(Path(cfg.ckpt_path).resolve())
    metrics["extract_precision"] = canonical_precision(precision)
    metrics["model"] = to_container(module.hparams.model)
    metrics["wall_time_s"] = round(time.perf_counter() - started, 2)
    write_outputs(out_dir, metrics, rows, **write_figures(out_dir, metrics, rows))
    return metrics


def main() -> None:
    """Console entry (Hydra, config ``conf/eval.yaml``)."""
    import hydra

    from forcevision import discovery
    from forcevision.paths import config_dir

    discovery.discover()
    hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="eval")(run)()


if __name__ == "__main__":
    main()
