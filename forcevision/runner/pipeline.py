"""The run pipeline: a resolved config → the run's parts (assembled once) → fit → evaluate → report.

``assemble`` is the one place that turns a config into parts: the estimator (fine-tuned where asked, its
standardisers fitted on training frames), the data module (split, serving cached features when staged),
the training targets' statistics and the Lightning module. Nothing downstream patches them. ``run``
fits, evaluates on one device and reports; ``objective`` is the value a sweep minimises (validation only).
"""

from __future__ import annotations

import copy
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from forcevision.registry import discovery
from forcevision.config.components import to_container
from forcevision.data.features import FeatureCache, canonical_precision, extract_features, feature_statistics
from forcevision.data.sharding import Shard
from forcevision.data.splits import CALIBRATION_SPLIT
from forcevision.data.windows import evenly_spaced
from forcevision.runner.finetune import finetune_encoders, per_frame_targets
from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.ddp import leave_process_group, start_ranks
from forcevision.lit.module import ForceLitModule
from forcevision.evaluation.metrics import evaluate_arrays
from forcevision.models.estimator import ForceEstimator
from forcevision.models.weights import set_frozen
from forcevision.utils.outputs import atomic_write_text, run_output_dir
from forcevision.utils.progress import quiet_mode, training_callbacks
from forcevision.runner.report import baselines, finish_loggers, prediction_rows, write_figures, write_outputs
from forcevision.utils.runtime import keep_freed_memory
from forcevision.utils.safety import UnsafeConfigError, check_targets, safe_load
from forcevision.lit.targets import TargetStatistics
from forcevision.config.keys import CompositionError, ConfigKeyError, check_composition
from forcevision.evaluation.vector_metrics import vector_report

__all__ = [
    "CONFIG_ERRORS",
    "END_TO_END_STATISTICS_FRAMES",
    "TRAIN_MODES",
    "LAST_CHECKPOINT",
    "RESUME_MODES",
    "RunParts",
    "assemble",
    "estimator_seed",
    "evaluate",
    "evaluation_trainer",
    "event_reports",
    "objective",
    "quick_check_data",
    "quick_check_targets",
    "resume_checkpoint",
    "run",
    "serve_features",
    "store_calibration",
    "spread_sample",
]

TRAIN_MODES = ("staged", "end_to_end")
#: a config that cannot run (unknown key, impossible composition, disallowed _target_): the entry points
#: print these as one line, since the message says what to change (no traceback)
CONFIG_ERRORS: tuple[type[Exception], ...] = (ConfigKeyError, CompositionError, UnsafeConfigError)
#: end_to_end: training frames encoded once (evenly spread) for the standardisers' initial statistics
END_TO_END_STATISTICS_FRAMES = 512


@dataclass(frozen=True)
class RunParts:
    """A training run's parts, built once by :func:`assemble` and not mutated afterwards."""

    module: ForceLitModule
    datamodule: ForceDataModule
    targets: TargetStatistics
    finetune: dict[str, dict[str, float]] = field(default_factory=dict)
    #: target frames per split a quick check (trainer.fast_dev_run) kept; 0 for a full run
    quick_check: int = 0

    @property
    def estimator(self) -> ForceEstimator:
        """The model (encoders, fusion, temporal head) the Lightning module trains."""
        return self.module.estimator


def spread_sample(frames: dict[int, np.ndarray], at_most: int) -> dict[int, np.ndarray]:
    """At most ``at_most`` of the given frames in all, evenly spread over each recording's frames."""
    total = sum(len(v) for v in frames.values())
    if total <= at_most:
        return frames
    return {rec: evenly_spaced(idx, round(len(idx) * at_most / total)) for rec, idx in frames.items()}


def quick_check_targets(fast_dev_run: Any, batch_size: int) -> int:
    """Target frames per split that ``trainer.fast_dev_run`` reads (true → 1 batch, n → n), else 0."""
    if fast_dev_run is None or fast_dev_run is False:
        return 0
    if fast_dev_run is True:
        return batch_size
    if isinstance(fast_dev_run, int) and fast_dev_run >= 0:
        return int(fast_dev_run) * batch_size
    raise ValueError(
        f"trainer.fast_dev_run: expected true, false or a number of batches, got {fast_dev_run!r}"
    )


#: split methods that split every recording alike: a quick check needs only the first recording
_PER_RECORDING_SPLITS = ("blocked", "random")


def quick_check_data(data: Mapping[str, Any]) -> dict[str, Any]:
    """The data config a quick check reads: the synthetic benchmark's first recording alone where the split
    cuts every recording alike (recording i does not depend on how many follow it), else ``data`` as is."""
    split = data.get("split")
    method = "all" if split == "all" else (split or {}).get("method") or "blocked"
    synthetic = data.get("root") is None or data.get("format") == "synthetic"
    if not synthetic or method not in _PER_RECORDING_SPLITS:
        return dict(data)
    return {**data, "synthetic": {**(data.get("synthetic") or {}), "n_recordings": 1}}


def serve_features(
    estimator: ForceEstimator,
    dm: ForceDataModule,
    extract: Mapping[str, Any],
    cache_dir: str | Path | None,
    splits: tuple[str, ...] | None = None,
    shard: Shard | None = None,
) -> tuple[ForceDataModule, list[dict[str, np.ndarray]]]:
    """Encode (or read from the cache) every frame the splits' windows need, as ``extract`` says; return a
    data module that serves those features instead of raw frames (``dm`` itself is left as it was).
    ``shard``: this rank's share of a multi-process run; the ranks fill the shared cache together."""
    features = extract_features(
        estimator,
        dm.recordings,
        dm.frames_needed() if splits is None else dm.frames_needed(splits),
        dm.points,
        batch_size=int(extract["batch_size"]),
        device=str(extract["device"]),
        precision=canonical_precision(extract["precision"]),
        num_workers=int(extract.get("num_workers", 0)),
        cache=FeatureCache(cache_dir) if extract.get("cache") and cache_dir else None,
        shard=shard,
    )
    served = copy.copy(dm)
    served.use_features(features, splits)
    return served, features


def _finetune(cfg: DictConfig, estimator: ForceEstimator, dm: ForceDataModule) -> dict[str, dict[str, float]]:
    """Staged step (a): fine-tune the ``finetune.slots`` encoders on per-frame force; their summary."""
    slots = list((cfg.get("finetune") or {}).get("slots") or [])
    if not slots:
        return {}
    if cfg.train_mode != "staged":
        raise ValueError(
            "finetune.slots: fine-tuning before caching is staged step (a); end_to_end trains "
            "the encoders anyway, so leave finetune.slots empty"
        )
    ft = cfg.finetune
    return finetune_encoders(
        estimator.encoders,
        dm.recordings,
        per_frame_targets(dm.splits["train"]),
        per_frame_targets(dm.splits["val"]),
        dm.points,
        slots,
        epochs=int(ft.epochs),
        lr=float(ft.lr),
        weight_decay=float(ft.weight_decay),
        patience=int(ft.patience),
        batch_size=int(ft.batch_size),
        num_workers=int(cfg.data.num_workers),
        accelerator=str(cfg.trainer.accelerator),
        progress=bool(cfg.trainer.get("enable_progress_bar", True)),
    )


def estimator_seed(cfg: DictConfig) -> int:
    """The seed of the randomly initialised encoders and heads: ``encoder_seed``, or ``seed`` when it is null."""
    encoder_seed = cfg.get("encoder_seed")
    return int(cfg.seed if encoder_seed is None else encoder_seed)


def assemble(cfg: DictConfig, shard: Shard | None = None) -> RunParts:
    """Build every part of a training run from its resolved config (staged: fill the feature cache; with
    ``shard``, one rank of several, each encoding its share into the shared cache)."""
    if cfg.train_mode not in TRAIN_MODES:
        raise ValueError(f"train_mode: unknown mode '{cfg.train_mode}'; valid: {', '.join(TRAIN_MODES)}")
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)  # same seed → same random init → cache hits
    discovery.discover(plugin_dirs=list(cfg.plugins.dirs or []))
    check_composition(cfg)  # unknown keys, impossible compositions: before any data is generated or encoded
    model_cfg = to_container(cfg.model)
    estimator = ForceEstimator(**model_cfg, seed=estimator_seed(cfg))
    data_cfg = to_container(cfg.data)
    data_cfg["points"] = {**(data_cfg.get("points") or {}), "displacement": estimator.points_displacement}
    quick = quick_check_targets(cfg.trainer.get("fast_dev_run"), int(data_cfg.get("batch_size", 32)))
    if quick:
        data_cfg = quick_check_data(data_cfg)
    dm = ForceDataModule(
        data_cfg,
        estimator.lookbehind,
        estimator.lookahead,
        estimator.input_keys,
        clip_centres=int(cfg.data.clip_centres) if cfg.train_mode == "end_to_end" else None,
        on_nan=str(cfg.get("on_nan", "stop")),
        seed=int(cfg.seed),
        tangential=estimator.target == "xyz",
    )
    dm.setup()
    if quick:  # fast_dev_run: its batches' windows are all that is read, fine-tuned on and encoded
        dm.keep_first_targets(quick)
    targets = TargetStatistics.of(
        dm.targets("train"),
        float(cfg.metrics.bin_width),
        normalise=bool(cfg.normalise_target),
        inverse_bin=cfg.get("loss_weighting") == "inverse_bin",
        tangential=dm.tangential_targets("train") if dm.tangential else None,
    )
    finetuned = _finetune(cfg, estimator, dm)
    if cfg.train_mode == "staged":
        for encoder in estimator.encoders.values():
            set_frozen(encoder)
        dm, features = serve_features(
            estimator, dm, to_container(cfg.extract), cfg.paths.cache_dir, shard=shard
        )
        statistics = feature_statistics(features, dm.training_frames())
    else:  # end_to_end: the initial encoders' statistics over (a sample of) the training frames
        sample = spread_sample(dm.training_frames(), END_TO_END_STATISTICS_FRAMES)
        features = extract_features(
            estimator,
            dm.recordings,
            sample,
            dm.points,
            batch_size=int(cfg.extract.batch_size),
            device=str(cfg.extract.device),
            precision="32",
            progress=False,
        )
        statistics = feature_statistics(features, sample)
    for slot, (mean, std) in statistics.items():
        estimator.standardisers[slot].set_statistics(mean, std)
    module = ForceLitModule(
        model=model_cfg,
        optim=to_container(cfg.optim),
        loss=cfg.loss,
        loss_weighting=str(cfg.get("loss_weighting", "none")),
        loss_weight_scale=float(cfg.get("loss_weight_scale", 20.0)),
        targets=targets,
        provenance={
            "points": data_cfg["points"],
            "plugins": discovery.loaded_plugins(),
            "pretrained": {slot: bool(enc.pretrained_loaded) for slot, enc in estimator.encoders.items()},
            "extract_precision": canonical_precision(cfg.extract.precision),
        },
        estimator=estimator,
        on_nan=str(cfg.get("on_nan", "stop")),
        member_bootstrap=cfg.get("member_bootstrap"),
        bootstrap_seed=int(cfg.seed),
    )
    # training randomness (shuffles, dropout) starts from the seed whatever assembly drew: a cold feature
    # cache (extraction DataLoaders draw seeds) and a warm one then train the same model
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    return RunParts(module=module, datamodule=dm, targets=targets, finetune=finetuned, quick_check=quick)


def evaluation_trainer(accelerator: str = "auto", loggers: Any = False) -> L.Trainer:
    """A one-device trainer for scoring: no DistributedSampler, so no window is duplicated or dropped."""
    return L.Trainer(
        accelerator=accelerator,
        devices=1,
        logger=loggers,
        enable_checkpointing=False,
        enable_model_summary=False,
        enable_progress_bar=False,
    )


def evaluate(
    trainer: L.Trainer,
    module: ForceLitModule,
    dm: ForceDataModule,
    max_abs_force: float,
    bin_width: float,
    angle_above_n: float = 10.0,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Score the module on the data module's evaluation splits: per-split metrics and prediction rows.

    The metrics come from the collected predictions with the same code as the baselines
    (:func:`forcevision.evaluation.metrics.evaluate_arrays`), with the training split's ``max_abs_force`` as the
    percent-of-max divisor and bin range, so a checkpoint scores the same way on any data. Each target
    frame of a split is scored exactly once (checked: a repeat or a gap is an error, not a number).
    A 3-axis model (``model.target=xyz``) adds ``xyz`` to each split: per-axis errors, the magnitude's and
    the angle's above ``angle_above_n`` N (:func:`forcevision.evaluation.vector_metrics.vector_report`).
    """
    if trainer.world_size != 1:
        raise ValueError(
            f"evaluate: needs a one-device trainer (this one has {trainer.world_size} processes, and its "
            "DistributedSampler would pad the splits with duplicates); use evaluation_trainer()"
        )
    module.eval_splits = dm.eval_splits
    trainer.test(module, dataloaders=dm.test_dataloader(), verbose=False)
    results = {}
    for split, chunks in module.eval_predictions.items():
        _check_scored_once(split, chunks, dm.splits[split])
        if chunks:
            ref = torch.cat([c["reference"] for c in chunks]).numpy()
            pred = torch.cat([c["prediction"] for c in chunks]).numpy()
            results[split] = evaluate_arrays(ref, pred, max_abs_force, bin_width)
            if "prediction_xy" in chunks[0]:
                results[split]["xyz"] = vector_report(
                    np.column_stack([torch.cat([c["reference_xy"] for c in chunks]).numpy(), ref]),
                    np.column_stack([torch.cat([c["prediction_xy"] for c in chunks]).numpy(), pred]),
                    angle_above_n,
                )
    rows = prediction_rows(module.eval_predictions, [r.name for r in dm.recordings])
    return results, rows


def _check_scored_once(
    split: str, chunks: list[dict[str, torch.Tensor]], targets: list[tuple[int, np.ndarray]]
) -> None:
    """Raise unless the predictions of ``split`` cover its target frames once each (no repeat, no gap)."""
    expected = {(int(rec), int(f)) for rec, idx in targets for f in idx}
    got = [
        (int(r), int(f))
        for c in chunks
        for r, f in zip(c["recording"].reshape(-1).tolist(), c["frame"].reshape(-1).tolist(), strict=True)
    ]
    if len(got) != len(expected) or set(got) != expected:
        raise RuntimeError(
            f"evaluate: split '{split}' has {len(expected)} target frames but {len(got)} predictions of "
            f"{len(set(got))} distinct frames; every window must be scored once (a distributed sampler "
            "repeats or drops some: use evaluation_trainer(), one device, no batch limits)"
        )


def interval_bins(bins: Any, dm: ForceDataModule) -> list[float]:
    """``intervals.scale=mondrian``'s |ŷ| bin edges (N): ``intervals.bins`` as given, or for null the
    rest / contact split of the training targets (:func:`forcevision.evaluation.intervals.otsu_edge`, no val or test
    frame read), or none (one bin, with a warning) where the training forces hold no such split."""
    from forcevision.evaluation.intervals import rest_contact_edges

    if bins is None:
        edges = rest_contact_edges(dm.targets("train"))
        if not edges:
            warnings.warn(
                "intervals.scale=mondrian: the training forces hold fewer than two distinct values, so there "
                "is no rest / contact split; the interval has one threshold for every frame",
                stacklevel=2,
            )
        return edges
    if isinstance(bins, (str, bytes)) or not isinstance(bins, Sequence) or not len(bins):
        raise ValueError(
            f"intervals.bins: null (the training forces' split) or a list of forces (N), got {bins!r}"
        )
    return [float(b) for b in bins]


def event_reports(
    cfg: DictConfig,
    rows: list[dict[str, Any]],
    module: ForceLitModule,
    dm: ForceDataModule,
    targets: TargetStatistics,
) -> dict[str, Any]:
    """What per-frame MAE does not say, from the prediction rows: calibrated intervals (written into the rows
    too), excess-force alarms as events, and the errors by condition (issue 14)."""
    from forcevision.evaluation.alarms import AlarmSpec, alarm_report, resolve_threshold
    from forcevision.evaluation.breakdown import breakdown
    from forcevision.runner.crossfit import calibration_rows
    from forcevision.evaluation.intervals import calibrate_rows

    out: dict[str, Any] = {}
    intervals = dict(cfg.get("intervals") or {})
    coverage = intervals.get("coverage")
    if coverage is not None:
        scale = str(intervals.get("scale", "none"))
        if scale not in ("none", "magnitude", "mondrian"):
            raise ValueError(f"intervals.scale: unknown '{scale}'; valid: none, magnitude, mondrian")
        # magnitude: s0 = the training targets' std, a force scale fixed by the training data alone
        magnitude = max(float(np.std(dm.targets("train"))), 1e-6) if scale == "magnitude" else None
        edges = interval_bins(intervals.get("bins"), dm) if scale == "mondrian" else None
        # val, or the calib split held out of it (intervals.calibrate_on=calib); with crossfit the training
        # split's out-of-fold rows join it (crossfit.py)
        split, extra, how = calibration_rows(cfg, module, dm)
        calibration, per_split = calibrate_rows(
            rows,
            float(coverage),
            split,
            magnitude_n=magnitude,
            extra=extra,
            bin_edges=edges,
            bin_width=targets.bin_width,
        )
        if calibration is not None:
            out["intervals"] = {**calibration.to_dict(), **how, **per_split}
            module.calibration = calibration.to_dict()  # saved with the checkpoint for predict and stream
    alarm = dict(cfg.get("alarm") or {})
    if alarm.get("threshold") is not None:
        spec = AlarmSpec(
            threshold=resolve_threshold(alarm["threshold"], targets.max_abs_force),
            min_frames=int(alarm.get("min_frames", 2)),
            merge_gap=int(alarm.get("merge_gap", 2)),
            tolerance=int(alarm.get("tolerance", 0)),
        )
        out["alarm"] = alarm_report(rows, spec, lookahead=module.estimator.lookahead)
    report = dict(cfg.get("report") or {})
    out["breakdown"] = breakdown(
        rows,
        {r.name: r.meta for r in dm.recordings},
        bin_width=targets.bin_width,
        contact_n=float(report.get("contact_n", 2.0)),
        phase_frames=int(report.get("phase_frames", 2)),
        conditions=tuple(report.get("conditions") or ()),
    )
    return out


def store_calibration(checkpoint: Path, calibration: Mapping[str, Any]) -> None:
    """Add the interval calibration to a checkpoint written before it existed (atomically: a temporary file
    in the same folder, then a rename), so the checkpoint alone gives predict and stream their intervals."""
    state = safe_load(checkpoint, map_location="cpu")
    state["calibration"] = dict(calibration)
    partial = checkpoint.with_name(checkpoint.name + ".partial")
    torch.save(state, partial)
    partial.replace(checkpoint)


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


RESUME_MODES = ("auto", "never")
#: the checkpoint a run leaves after every epoch (``callbacks.model_checkpoint.save_last``)
LAST_CHECKPOINT = Path("checkpoints") / "last.ckpt"
#: config keys that may differ between an interrupted run and its resumption
_RESUME_FREE_KEYS = ("ckpt_path", "resume", "quiet")  # quiet: progress bars only


def _config_lines(text: str) -> dict[str, str]:
    """Flattened ``key: value`` lines of a resolved config (for naming what changed)."""
    import yaml

    flat: dict[str, str] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{prefix}.{k}" if prefix else str(k))
        else:
            flat[prefix] = repr(node)

    walk(yaml.safe_load(text) or {}, "")
    return {k: v for k, v in flat.items() if k.split(".")[0] not in _RESUME_FREE_KEYS}


def resume_checkpoint(cfg: DictConfig, out_dir: Path) -> str | None:
    """The checkpoint ``fit`` resumes from: ``ckpt_path`` (a file, or ``last`` for this run dir's
    ``checkpoints/last.ckpt``), else with ``resume=auto`` the run dir's last.ckpt where an interrupted run
    left one. A run dir resumed automatically must hold the same config as before (its config.yaml),
    else the error names the keys that differ."""
    mode = str(cfg.get("resume") or "auto")
    if mode not in RESUME_MODES:
        raise ValueError(f"resume: unknown mode '{mode}'; valid: {', '.join(RESUME_MODES)}")
    asked = cfg.get("ckpt_path")
    last = out_dir / LAST_CHECKPOINT
    if asked:
        path = last if str(asked) == "last" else Path(str(asked)).expanduser()
        if not path.is_file():
            raise FileNotFoundError(
                f"ckpt_path: '{asked}' → {path} is not a file"
                + (" (no epoch of this run dir finished yet)" if str(asked) == "last" else "")
            )
        return str(path)
    if mode == "never" or not last.is_file():
        return None
    previous = out_dir / "config.yaml"
    if previous.is_file():
        old, new = _config_lines(previous.read_text()), _config_lines(OmegaConf.to_yaml(cfg, resolve=True))
        changed = sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))
        if changed:
            raise ValueError(
                f"resume: {out_dir} holds an interrupted run ({LAST_CHECKPOINT}) of another config; "
                f"changed: {', '.join(changed[:5])}{' …' if len(changed) > 5 else ''}. Resume it with the "
                "same config, start afresh with resume=never (its checkpoints are overwritten), or use "
                "another hydra.run.dir"
            )
    return str(last)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Train, evaluate val and test with the best checkpoint, write the run outputs; return metrics.

    ``quiet: true`` (or ``FORCEVISION_QUIET=1``) turns the progress bars off; the summary is still printed.
    """
    with quiet_mode(cfg.get("quiet")):
        return _run(cfg)


def _run(cfg: DictConfig) -> dict[str, Any]:
    started = time.perf_counter()
    check_targets(cfg)  # every _target_ (trainer, callbacks, loggers) allow-listed before anything runs
    keep_freed_memory()  # no page-fault storm from re-mapped activations (forcevision/runtime.py)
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
    figures = write_figures(out_dir, metrics, rows, list(trainer.loggers))
    finish_loggers(trainer.loggers)  # TensorBoard's file closed, the wandb run finished: all on disk
    write_outputs(out_dir, metrics, rows, **({"checkpoint": Path(best)} if best else {}), **figures)
    return metrics
