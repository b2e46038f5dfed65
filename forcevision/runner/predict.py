"""Predict force on new data (``python -m forcevision predict``): a source through a checkpoint, to files.

:func:`run` reads the source (:mod:`forcevision.inference.sources`), encodes each frame once and runs the
head over every full window (:func:`predict_frames`), and writes predictions.csv, force_over_time.png and
overlay.mp4 (:mod:`forcevision.inference.writers`); where the source has forces, metrics.json too, scored
like ``forcevision.cli.eval`` (:func:`score`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from forcevision.config.components import to_container
from forcevision.data.features import extract_precision, resolve_device
from forcevision.data.recording import Recording
from forcevision.evaluation.metrics import evaluate_arrays
from forcevision.evaluation.overlay import write_overlay_video
from forcevision.inference.checkpoint import load_checkpoint
from forcevision.inference.predict import window_predictions
from forcevision.inference.sources import detect_source, frame_rate, has_force, read_source
from forcevision.inference.writers import (
    PREDICTION_FILE,
    force_figure,
    prediction_summary,
    write_prediction_csv,
)
from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule
from forcevision.registry import discovery
from forcevision.runner.assemble import serve_features
from forcevision.runner.report import baselines, print_summary
from forcevision.utils.cpu import machine_record
from forcevision.utils.outputs import atomic_write_text, run_output_dir, write_metrics

__all__ = ["WINDOW_BATCH", "predict_frames", "run", "score"]

#: windows per head batch (features only: cheap)
WINDOW_BATCH = 256


def predict_frames(
    module: ForceLitModule, recording: Recording, extract: Mapping[str, Any]
) -> tuple[dict[str, np.ndarray], ForceDataModule]:
    """Per-frame predictions of one recording (NaN where a frame has no full window), each frame encoded
    once as ``forcevision.cli.eval`` does; also the data module (every window: ``data.split=all``)."""
    est = module.estimator
    data_cfg = {"split": "all", "points": dict(module.provenance["points"] or {}), "batch_size": WINDOW_BATCH}
    dm = ForceDataModule(
        data_cfg,
        est.lookbehind,
        est.lookahead,
        est.input_keys,
        recordings=[recording],
        max_abs_force=module.targets.max_abs_force,
        labelled=bool(np.isfinite(recording.target).any()),  # a video without force: NaN targets by design
    )
    dm.setup()
    if not len(dm.splits["all"][0][1]):
        raise ValueError(
            f"source: recording '{recording.name}' has {len(recording)} frames; the checkpoint's head needs "
            f"windows of {dm.spec.length} ({est.lookbehind} before, {est.lookahead} after each frame)"
        )
    served, _ = serve_features(est, dm, extract, None, dm.eval_splits)
    windows = window_predictions(module, served, resolve_device(str(extract["device"])))
    out = {}
    for key, values in windows.items():
        if key == "frame":
            continue
        full = np.full(len(recording), np.nan, np.float64)
        full[windows["frame"]] = values
        out[key] = full
    return out, dm


def _positive(cfg: DictConfig, key: str, required: bool = False) -> float | None:
    """A positive number option (or null unless ``required``), with an error naming the key."""
    value = cfg.get(key)
    if value is None and not required:
        return None
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        raise ValueError(f"{key}: must be a positive number{'' if required else ' or null'}, got {value!r}")
    return float(value)


def score(
    module: ForceLitModule,
    dm: ForceDataModule,
    reference: np.ndarray,
    force: np.ndarray,
    bin_width: float | None = None,
) -> dict[str, Any]:
    """Metrics of the predicted frames against the measured force, scored as ``forcevision.cli.eval`` does:
    the checkpoint's training max |force| and bin width (``bin_width`` overrides it), the median baseline."""
    targets = module.targets
    width = float(bin_width or targets.bin_width)
    scored = np.isfinite(force)
    return {
        "all": evaluate_arrays(reference[scored], force[scored], targets.max_abs_force, width),
        "baselines": baselines(dm, targets.max_abs_force, width, train_median=targets.median),
        "max_abs_force": targets.max_abs_force,
        "model": to_container(module.hparams.model),
    }


def run(cfg: DictConfig) -> dict[str, Any]:
    """Predict ``cfg.source`` with ``cfg.ckpt_path``; write the outputs to ``cfg.out``; return a summary."""
    from forcevision.utils.progress import quiet_mode

    with quiet_mode(cfg.get("quiet")):  # quiet=true: no bars (CI logs); the summary is still printed
        return _run(cfg)


def _run(cfg: DictConfig) -> dict[str, Any]:
    started = time.perf_counter()
    threshold, max_force, _ = (_positive(cfg, k) for k in ("threshold_n", "max_force_n", "fps"))
    trace_s = _positive(cfg, "trace_s", required=True) or 0.0  # required: never None
    discovery.discover(plugin_dirs=list(cfg.plugins.dirs or []))
    source = detect_source(cfg.source)
    module = load_checkpoint(cfg.ckpt_path)
    recording = read_source(source, cfg, module)
    precision = extract_precision(cfg.extract, fallback=module.provenance["extract_precision"])
    extract = {**to_container(cfg.extract), "precision": precision, "cache": False}
    predictions, dm = predict_frames(module, recording, extract)
    force = predictions["force"]
    reference = np.asarray(recording.target, np.float64) if has_force(recording) else None

    out_dir = Path(str(cfg.out)).expanduser() if cfg.out is not None else run_output_dir(cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    options = OmegaConf.masked_copy(cfg, [key for key in cfg if key != "hydra"])  # the tool's, not Hydra's
    atomic_write_text(out_dir / "config.yaml", OmegaConf.to_yaml(options, resolve=True))
    time_s = (np.asarray(recording.t, np.int64) - int(recording.t[0])) / 1e9
    paths: dict[str, Path] = {
        "predictions": write_prediction_csv(out_dir / PREDICTION_FILE, time_s, predictions, reference)
    }
    from forcevision.evaluation import plots

    interval = (predictions["lower"], predictions["upper"]) if "lower" in predictions else None
    fig = force_figure(time_s, force, reference, threshold, f"{recording.name} ({source.kind})", interval)
    paths["figure force_over_time"] = plots.save(fig, out_dir / "force_over_time.png")
    if cfg.overlay:
        full_scale = max_force or float(module.targets.max_abs_force)
        paths["overlay"] = write_overlay_video(
            out_dir / "overlay.mp4",
            recording.rgb,
            force,
            frame_rate(recording),
            threshold,
            full_scale,
            trace_s,
        )
    result: dict[str, Any] = {
        "recording": recording.name,
        "source": str(source.path),
        "kind": source.kind,
        "n_frames": len(recording),
        "n_predicted": int(np.isfinite(force).sum()),
        "paths": paths,
    }
    from rich.console import Console

    Console().print(prediction_summary(recording, force, threshold), highlight=False)
    if reference is not None:
        metrics = score(module, dm, reference, force, cfg.metrics.bin_width)
        metrics.update(
            checkpoint=str(Path(str(cfg.ckpt_path)).resolve()),
            source=str(source.path),
            recording=recording.name,
            extract_precision=precision,
            wall_time_s=round(time.perf_counter() - started, 2),
            machine=machine_record(),
        )
        paths["metrics"] = write_metrics(out_dir / "metrics.json", metrics)
        result["metrics"] = metrics
        print_summary(metrics, paths)
    else:
        console = Console()
        for name, path in paths.items():
            console.print(f"{name}: {path}", soft_wrap=True, highlight=False)
    return result
