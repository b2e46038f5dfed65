"""The run: a resolved config → the run's parts (assembled once, :mod:`forcevision.runner.assemble`) → fit
→ evaluate (:mod:`forcevision.runner.evaluate`) → report (:mod:`forcevision.runner.report`,
:mod:`forcevision.runner.events`). ``objective`` is the value a sweep minimises (validation only).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from omegaconf import DictConfig, OmegaConf

from forcevision.data.splits import CALIBRATION_SPLIT
from forcevision.lit.ddp import leave_process_group, start_ranks
from forcevision.runner.assemble import CONFIG_ERRORS, RunParts, assemble
from forcevision.runner.evaluate import evaluate, evaluation_trainer
from forcevision.runner.events import event_reports, store_calibration
from forcevision.runner.report import baselines, finish_loggers, write_figures, write_outputs
from forcevision.runner.resume import resume_checkpoint
from forcevision.utils.cpu import machine_record
from forcevision.utils.outputs import atomic_write_text, run_output_dir
from forcevision.utils.progress import quiet_mode, training_callbacks
from forcevision.utils.runtime import keep_freed_memory
from forcevision.utils.safety import check_targets, safe_load
from forcevision.utils.warning_filters import in_memory_batches

__all__ = ["CONFIG_ERRORS", "RunParts", "assemble", "objective", "run"]


def objective(metrics: Mapping[str, Any], optimized_metric: str) -> float | None:
    """The value a sweep minimises: ``optimized_metric`` (``<split>/<key>``, a validation metric) of a run.

    Test metrics are refused: a sweep that minimises them selects on the test set.
    """
    split, _, key = str(optimized_metric).partition("/")
    if split != "val" or not key:
        raise ValueError(
            f"optimized_metric: '{optimized_metric}' is not a validation metric; use val/<key>, "
            "e.g. val/mae (a sweep must never select on the test split)"
        )
    value = (metrics.get(split) or {}).get(key)
    return float(value) if value is not None and np.isfinite(value) else None


def _instantiate_all(node: Any) -> list[Any]:
    from hydra.utils import instantiate

    if not node:
        return []
    return [instantiate(v) for v in node.values() if v and "_target_" in v]


def run(cfg: DictConfig) -> dict[str, Any]:
    """Train, evaluate val and test with the best checkpoint, write the run outputs; return metrics.

    ``quiet: true`` (or ``FORCEVISION_QUIET=1``) turns the progress bars off; the summary is still printed.
    """
    with quiet_mode(cfg.get("quiet")):
        return _run(cfg)


def _run(cfg: DictConfig) -> dict[str, Any]:
    started = time.perf_counter()
    check_targets(cfg)  # every _target_ (trainer, callbacks, loggers) allow-listed before anything runs
    keep_freed_memory()  # no page-fault storm from re-mapped activations (forcevision/utils/runtime.py)
    out_dir = run_output_dir(cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    resume = resume_checkpoint(cfg, out_dir)
    atomic_write_text(out_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    # trainer=ddp: the other local ranks start now (not at fit), so that they build the feature cache together
    shard = start_ranks(cfg.trainer)
    parts = assemble(cfg, shard=shard)
    module, dm = parts.module, parts.datamodule

    from hydra.utils import instantiate

    callbacks, show_bar = (
        training_callbacks(  # the config's RichProgressBar: off when quiet or not a terminal
            _instantiate_all(cfg.get("callbacks")), bool(cfg.trainer.get("enable_progress_bar", True))
        )
    )
    trainer: L.Trainer = instantiate(
        cfg.trainer,
        callbacks=callbacks,
        logger=_instantiate_all(cfg.get("logger")) or False,
        enable_progress_bar=show_bar,
    )
    if resume is not None:
        print(f"resuming from {resume}")
    with in_memory_batches(dm.features is not None):
        trainer.fit(module, datamodule=dm, ckpt_path=resume, weights_only=True if resume else None)
    leave_process_group(trainer)  # multi-process fit: the ranks part here, so each window is scored once
    if not trainer.is_global_zero:  # rank 0 alone evaluates, on one device, and writes the outputs
        return {}
    best = getattr(trainer.checkpoint_callback, "best_model_path", "") if trainer.checkpoint_callback else ""
    if best:
        state = safe_load(best, map_location=module.device)["state_dict"]
        module.load_state_dict(state)
    angle_above_n = float(cfg.metrics.get("angle_above_n", 10.0))  # model.target=xyz: the angle's threshold
    results, rows = evaluate(
        evaluation_trainer(str(cfg.trainer.accelerator)),
        module,
        dm,
        parts.targets.max_abs_force,
        parts.targets.bin_width,
        angle_above_n=angle_above_n,
    )

    metrics: dict[str, Any] = dict(results)
    metrics.update(event_reports(cfg, rows, module, dm, parts.targets))
    if best and module.calibration is not None:
        store_calibration(Path(best), module.calibration)
    metrics["baselines"] = baselines(
        dm, parts.targets.max_abs_force, parts.targets.bin_width, angle_above_n=angle_above_n
    )
    metrics["pretrained"] = dict(module.provenance["pretrained"])
    if module.provenance.get("init_from"):
        metrics["init_from"] = module.provenance["init_from"]
    if parts.finetune:
        metrics["finetune"] = parts.finetune
    metrics["max_abs_force"] = parts.targets.max_abs_force
    metrics["split"] = {
        "method": str(cfg.data.split.method),
        **{s: int(sum(len(i) for _, i in dm.splits[s])) for s in ("train", "val", CALIBRATION_SPLIT, "test")},
    }
    metrics["train_mode"] = str(cfg.train_mode)
    metrics["numerical_faults"] = {
        "on_nan": dm.on_nan,
        **dm.numerical_faults,
        "skipped_steps": module.skipped_steps,
    }
    metrics["extract_precision"] = str(module.provenance["extract_precision"])
    if dm.rest_sources:
        metrics["rest_depth"] = dict(dm.rest_sources)
    if dm.depth_glitches:
        metrics["depth_glitches"] = {
            "action": str((cfg.data.get("depth_glitches") or {}).get("action", "keep")),
            "frames": dict(dm.depth_glitches),
        }
    name = str(cfg.get("optimized_metric") or "val/mae")
    metrics["optimized_metric"] = {"name": name, "value": objective(metrics, name)}
    quick = parts.quick_check
    if quick:  # say so next to the numbers: they come from a few windows, not from the benchmark
        metrics["quick_check"] = {"targets_per_split": quick, "recordings": len(dm.recordings)}
        print(
            f"fast_dev_run: a check of the pipeline on the first {quick} target frames of each split "
            f"({len(dm.recordings)} recording(s)); the numbers below are not results"
        )
    metrics["wall_time_s"] = round(time.perf_counter() - started, 2)
    metrics["machine"] = machine_record()  # the CPU (model, capability, native precisions) the run ran on
    figures = write_figures(out_dir, metrics, rows, list(trainer.loggers))
    finish_loggers(trainer.loggers)  # TensorBoard's file closed, the wandb run finished: all on disk
    write_outputs(out_dir, metrics, rows, **({"checkpoint": Path(best)} if best else {}), **figures)
    return metrics
