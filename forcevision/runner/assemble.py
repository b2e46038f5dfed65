"""A resolved config → the run's parts, built once: the estimator (fine-tuned where asked, its standardisers
fitted on training frames), the data module (split, serving cached features when staged), the training
targets' statistics and the Lightning module. Nothing downstream patches them.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from omegaconf import DictConfig

from forcevision.config.components import to_container
from forcevision.config.errors import CompositionError, ConfigKeyError
from forcevision.data.augment import ImageAugment
from forcevision.data.features import FeatureCache, extract_features, extract_precision, feature_statistics
from forcevision.data.sharding import Shard
from forcevision.data.windows import evenly_spaced
from forcevision.inference.int8_slots import INT8, quantize_slots
from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule
from forcevision.lit.targets import TargetStatistics
from forcevision.models.estimator import ForceEstimator
from forcevision.models.weights import set_frozen
from forcevision.registry import discovery
from forcevision.runner.composition import check_composition
from forcevision.runner.finetune import finetune_encoders, per_frame_targets
from forcevision.runner.init_from import PARTS, load_initial_weights
from forcevision.utils.safety import UnsafeConfigError

__all__ = [
    "CONFIG_ERRORS",
    "END_TO_END_STATISTICS_FRAMES",
    "TRAIN_MODES",
    "RunParts",
    "assemble",
    "estimator_seed",
    "int8_encoders",
    "quick_check_data",
    "quick_check_targets",
    "serve_features",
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
    """The data config a quick check reads: the synthetic benchmark's first recording alone (none held out)
    where the split cuts every recording alike (recording i does not depend on how many follow it), else
    ``data`` as is."""
    split = data.get("split")
    method = "all" if split == "all" else (split or {}).get("method") or "blocked"
    synthetic = data.get("root") is None or data.get("format") == "synthetic"
    if not synthetic or method not in _PER_RECORDING_SPLITS:
        return dict(data)
    return {**data, "synthetic": {**(data.get("synthetic") or {}), "n_recordings": 1, "held_out": 0}}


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
    ``shard``: this rank's share of a multi-process run; the ranks fill the shared cache together.
    ``int8``: the image encoders run as int8 graphs calibrated on the training frames (:func:`int8_encoders`)."""
    frames = dm.frames_needed() if splits is None else dm.frames_needed(splits)
    precision = extract_precision(extract)
    replacements = int8_encoders(estimator, dm, frames, cache_dir) if precision == INT8 else {}
    features = extract_features(
        estimator,
        dm.recordings,
        frames,
        dm.points,
        batch_size=int(extract["batch_size"]),
        device=str(extract["device"]),
        precision="32" if precision == INT8 else precision,  # int8: the other slots run fp32
        num_workers=int(extract.get("num_workers", 0)),
        cache=FeatureCache(cache_dir) if extract.get("cache") and cache_dir else None,
        shard=shard,
        replacements=replacements,
    )
    served = copy.copy(dm)
    served.use_features(features, splits)
    return served, features


def int8_encoders(
    estimator: ForceEstimator,
    dm: ForceDataModule,
    frames: Mapping[int, np.ndarray],
    cache_dir: str | Path | None,
) -> dict[str, Any]:
    """``precision: int8``: an int8 runner per image slot, calibrated on a fixed sample of the training
    frames (of ``frames`` where the data has no train split, e.g. ``data.split=all``); the graphs are kept
    in ``<cache_dir>/int8`` (keyed by weights and calibration frames, so never stale)."""
    training = dm.training_frames() if dm.splits.get("train") else {}
    calibration = training if any(len(v) for v in training.values()) else frames
    return quantize_slots(
        estimator, dm.recordings, calibration, dm.points, Path(cache_dir) / "int8" if cache_dir else None
    )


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
        augment=ImageAugment.from_config(ft.get("augment")),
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
    extract_precision(cfg.extract)  # a bad extract.precision fails here too, naming the key
    model_cfg = to_container(cfg.model)
    estimator = ForceEstimator(**model_cfg, seed=estimator_seed(cfg))
    initial = None
    if cfg.get("init_from"):
        initial = load_initial_weights(
            estimator,
            str(cfg.init_from),
            list(cfg.get("init_parts") or PARTS),
            list(cfg.get("init_freeze") or ()),
        )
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
            "extract_precision": extract_precision(cfg.extract),  # auto resolved
            "init_from": initial,
        },
        estimator=estimator,
        on_nan=str(cfg.get("on_nan", "stop")),
        member_bootstrap=cfg.get("member_bootstrap"),
        bootstrap_seed=int(cfg.seed),
    )
    if initial and initial["frozen"] and not any(p.requires_grad for p in module.parameters()):
        raise ValueError(
            f"init_freeze: {initial['frozen']} leaves nothing of this composition to train "
            f"(train_mode={cfg.train_mode}); freeze fewer parts"
        )
    # training randomness (shuffles, dropout) starts from the seed whatever assembly drew: a cold feature
    # cache (extraction DataLoaders draw seeds) and a warm one then train the same model
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    return RunParts(module=module, datamodule=dm, targets=targets, finetune=finetuned, quick_check=quick)
