"""Evaluate a checkpoint on any data (``python -m forcevision eval``): metrics.json and predictions.csv.

Needs nothing but the checkpoint (component configs, normalisation statistics, the training split's
max |force|, point-cloud spec and weights are in it) and the data; writes metrics.json and
predictions.csv like a training run. Percent-of-max and the per-bin edges use the checkpoint's training
max, so the same checkpoint scores comparably on any data.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from forcevision.config.components import to_container
from forcevision.data.features import extract_precision
from forcevision.inference.checkpoint import load_checkpoint
from forcevision.lit.datamodule import ForceDataModule
from forcevision.runner.assemble import serve_features
from forcevision.runner.evaluate import evaluate, evaluation_trainer
from forcevision.runner.report import baselines, write_figures, write_outputs
from forcevision.utils.cpu import machine_record
from forcevision.utils.outputs import atomic_write_text, run_output_dir
from forcevision.utils.progress import quiet_mode

__all__ = ["run"]


def run(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``cfg.ckpt_path`` on ``cfg.data``; return the metrics written to the run dir."""
    with quiet_mode(cfg.get("quiet")):  # quiet=true: no bars (CI logs); the summary is still printed
        return _run(cfg)


def _run(cfg: DictConfig) -> dict[str, Any]:
    started = time.perf_counter()
    module = load_checkpoint(cfg.ckpt_path)
    est, targets, provenance = module.estimator, module.targets, module.provenance
    max_abs_force = targets.max_abs_force  # the training split's, from the checkpoint
    data_cfg = to_container(cfg.data)
    data_cfg["points"] = dict(provenance["points"] or data_cfg.get("points") or {})  # as in training
    dm = ForceDataModule(
        data_cfg,
        est.lookbehind,
        est.lookahead,
        est.input_keys,
        max_abs_force=max_abs_force,
        tangential=est.target == "xyz",
    )
    dm.setup()
    precision = extract_precision(cfg.extract, fallback=provenance["extract_precision"])
    extract = {**to_container(cfg.extract), "precision": precision}
    dm, _ = serve_features(est, dm, extract, cfg.paths.cache_dir, dm.eval_splits)
    bin_width = float(cfg.metrics.bin_width or targets.bin_width)
    angle_above_n = float(cfg.metrics.get("angle_above_n") or 10.0)
    results, rows = evaluate(
        evaluation_trainer(str(cfg.accelerator)), module, dm, max_abs_force, bin_width, angle_above_n
    )
    out_dir = run_output_dir(cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    metrics: dict[str, Any] = dict(results)
    metrics["baselines"] = baselines(
        dm, max_abs_force, bin_width, train_median=targets.median, angle_above_n=angle_above_n
    )
    metrics["pretrained"] = dict(provenance["pretrained"] or {})
    metrics["max_abs_force"] = max_abs_force
    metrics["checkpoint"] = str(Path(cfg.ckpt_path).resolve())
    metrics["extract_precision"] = precision
    metrics["model"] = to_container(module.hparams.model)
    metrics["wall_time_s"] = round(time.perf_counter() - started, 2)
    metrics["machine"] = machine_record()
    write_outputs(out_dir, metrics, rows, **write_figures(out_dir, metrics, rows))
    return metrics
