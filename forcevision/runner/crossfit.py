"""Cross-fitted (CV+ style) conformal calibration over blocked folds of the training split (issue 14).

Split-conformal calibration on the val split alone (forcevision/evaluation/intervals.py) rests on the few hundred
autocorrelated frames of the few presses that a blocked val block holds, so the threshold, and with it the
test coverage, moves with the seed. ``intervals.calibrate_on=crossfit`` adds the training frames as
calibration frames without scoring a model on frames it learnt from:

1. every recording's training target frames are cut into ``intervals.folds`` = K contiguous blocks in time;
   fold k holds out block k of every recording (:func:`blocked_folds`);
2. for each fold a fresh copy of the model (the same config, built under the same seed, the same staged
   feature cache: head-only training) is trained on the other blocks, less ``gap`` frames each side of the held-out
   block, so that no training window shares a frame with a held-out one (:func:`fold_gap`); with the run's
   trainer settings (on one device) and its checkpoint selection and early stopping on the val split;
3. the fold's model predicts its held-out block: out-of-fold residuals, each training frame exactly once
   (the run dir's out_of_fold.csv, split column fold1 … foldK).

The calibration scores are the out-of-fold residuals of all K folds plus the main model's residuals on the
calib split held out of val (data.split.calibration), or on val where none is held out;
the intervals are still applied around the main model's predictions. That is the usual cross-conformal
simplification: CV+ (Barber et al. 2021) would build each test interval from every fold model's own
prediction. The fold models reuse the main model's feature standardisers and target normalisation
(statistics over all training frames: label-free feature moments and two force moments, not any frame's
label).

Measured on the synthetic liver (docs/results.md), out-of-fold residuals are not like the test block's.
contact_tcn's are smaller, and its intervals under-cover. state_tcn's are larger where a fold holds out
the large presses, and its intervals over-cover. The held-out blocks lie inside the stretch of time that
the inputs were fitted on (the rest depth, the standardisers), while the test block is each recording's
end. So ``val`` stays the default, and this option is for comparing the two.

Needs ``train_mode=staged`` (end to end, every fold would train the encoders again) and no
``finetune.slots`` (encoders fine-tuned on every training label would leak the held-out blocks' labels
into the cached features).
"""

from __future__ import annotations

import contextlib
import copy
import random
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from omegaconf import DictConfig

from forcevision.data.splits import CALIBRATION_SPLIT
from forcevision.data.windows import WindowSpec
from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule
from forcevision.models.estimator import ForceEstimator
from forcevision.models.weights import set_frozen
from forcevision.runner.composition import check_intervals, no_calib_split
from forcevision.utils.outputs import run_output_dir, write_predictions
from forcevision.utils.safety import safe_load
from forcevision.utils.warning_filters import in_memory_batches

__all__ = [
    "OUT_OF_FOLD_CSV",
    "Fold",
    "blocked_folds",
    "calibration_rows",
    "fold_gap",
]

#: the run dir's file of the out-of-fold predictions (split column: fold1 … foldK), for auditing the calibration
OUT_OF_FOLD_CSV = "out_of_fold.csv"

Pairs = list[tuple[int, np.ndarray]]


@dataclass(frozen=True)
class Fold:
    """One cross-fitting fold: the (recording, target frames) its model trains on and those it predicts."""

    index: int
    train: Pairs
    held_out: Pairs

    @property
    def n_train(self) -> int:
        """Target frames the fold's model trains on."""
        return int(sum(len(idx) for _, idx in self.train))

    @property
    def n_held_out(self) -> int:
        """Target frames the fold's model predicts."""
        return int(sum(len(idx) for _, idx in self.held_out))


def fold_gap(spec: WindowSpec, margin: int = 0, split_gap: int | None = None) -> int:
    """Target frames left out each side of a held-out block: the blocked split's default gap,
    max(window length - 1, 2 · margin), or the configured ``data.split.gap`` where that is larger. Two
    targets more than window length - 1 frames apart have windows that share no frame."""
    return max(spec.length - 1, 2 * int(margin), int(split_gap or 0))


def blocked_folds(train: Sequence[tuple[int, np.ndarray]], k: int, gap: int) -> list[Fold]:
    """K folds of the training split: fold i holds out the i-th of K contiguous blocks of every recording's
    training targets and trains on the rest of them farther than ``gap`` frames from that block. Every
    training frame is held out by exactly one fold."""
    if k < 2:
        raise ValueError(f"intervals.folds must be >= 2, got {k}")
    if gap < 0:
        raise ValueError(f"crossfit gap must be >= 0 frames, got {gap}")
    blocks = [(int(rec), np.array_split(np.sort(np.asarray(idx, np.int64)), k)) for rec, idx in train]
    folds = []
    for i in range(k):
        trained: Pairs = []
        held: Pairs = []
        for rec, parts in blocks:
            frames, block = np.concatenate(parts), parts[i]
            if len(block):
                held.append((rec, block))
                frames = frames[(frames < block[0] - gap) | (frames > block[-1] + gap)]
            if len(frames):
                trained.append((rec, frames))
        folds.append(Fold(i, trained, held))
    return folds


@contextlib.contextmanager
def _rng_kept() -> Iterator[None]:
    """Python's, NumPy's and torch's random states kept as they were (the folds' seeding leaves no trace)."""
    states = random.getstate(), np.random.get_state()
    with torch.random.fork_rng(devices=range(torch.cuda.device_count()) if torch.cuda.is_available() else []):
        try:
            yield
        finally:
            random.setstate(states[0])
            np.random.set_state(states[1])


def _selection_callbacks(callbacks: Any, dirpath: Path) -> list[Any]:
    """The run's checkpoint selection and early stopping (as configured, into ``dirpath``); nothing else."""
    from hydra.utils import get_class, instantiate
    from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint

    out = []
    for node in (callbacks or {}).values():
        if not node or "_target_" not in node:
            continue
        kind = get_class(str(node["_target_"]))
        if issubclass(kind, ModelCheckpoint):
            out.append(instantiate(node, dirpath=str(dirpath), save_last=False))
        elif issubclass(kind, EarlyStopping):
            out.append(instantiate(node))
    return out


def _fresh_module(cfg: DictConfig, module: ForceLitModule) -> ForceLitModule:
    """An untrained copy of the main model: built from the same config under the same seed, its encoders
    frozen, with the main model's feature standardisers and target statistics."""
    from forcevision.runner.assemble import estimator_seed

    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    hparams = dict(module.hparams)
    estimator = ForceEstimator(**dict(hparams["model"]), seed=estimator_seed(cfg))
    for encoder in estimator.encoders.values():
        set_frozen(encoder)
    estimator.standardisers.load_state_dict(module.estimator.standardisers.state_dict())
    return ForceLitModule(**hparams, estimator=estimator, on_nan=module.on_nan)


def _with_splits(dm: ForceDataModule, splits: dict[str, Pairs]) -> ForceDataModule:
    """A shallow copy of the (feature-serving) data module with other splits; ``dm`` is left as it was."""
    served = copy.copy(dm)
    served.splits = splits
    return served


def _out_of_fold(
    cfg: DictConfig, module: ForceLitModule, dm: ForceDataModule, fold: Fold, workdir: Path
) -> list:
    """Train the fold's model on ``fold.train`` (selected on val) and return its rows on ``fold.held_out``."""
    from hydra.utils import instantiate

    from forcevision.runner.evaluate import evaluate, evaluation_trainer

    fresh = _fresh_module(cfg, module)
    fit_dm = _with_splits(
        dm, {"train": fold.train, "val": dm.splits["val"], CALIBRATION_SPLIT: [], "test": []}
    )
    trainer: L.Trainer = instantiate(
        cfg.trainer,
        callbacks=_selection_callbacks(cfg.get("callbacks"), workdir / f"fold{fold.index}"),
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=str(workdir),
        devices=1,
        strategy="auto",
        num_nodes=1,
    )
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    with in_memory_batches(fit_dm.features is not None):
        trainer.fit(fresh, datamodule=fit_dm)
    best = getattr(trainer.checkpoint_callback, "best_model_path", "") if trainer.checkpoint_callback else ""
    if best:
        fresh.load_state_dict(safe_load(best, map_location=fresh.device)["state_dict"])
    held_dm = _with_splits(
        dm, {"train": [], "val": [], CALIBRATION_SPLIT: [], "test": [], "all": fold.held_out}
    )
    targets = module.targets
    _, rows = evaluate(
        evaluation_trainer(str(cfg.trainer.accelerator)),
        fresh,
        held_dm,
        targets.max_abs_force,
        targets.bin_width,
    )
    return [{**row, "split": f"fold{fold.index + 1}"} for row in rows]


def calibration_split(how: str, dm: ForceDataModule) -> str:
    """The split whose prediction rows calibrate the intervals: ``calib`` for ``intervals.calibrate_on``
    calib (an error where data.split.calibration held none out), ``val`` for val, and for crossfit the calib
    split where there is one, else val."""
    held_out = bool(dm.splits.get(CALIBRATION_SPLIT))
    if how == "calib" and not held_out:
        raise no_calib_split()
    return CALIBRATION_SPLIT if how == "calib" or (how == "crossfit" and held_out) else "val"


def calibration_rows(
    cfg: DictConfig, module: ForceLitModule, dm: ForceDataModule
) -> tuple[str, list[dict[str, Any]], dict[str, Any]]:
    """The split that calibrates (:func:`calibration_split`), the calibration rows beyond its own, and what
    metrics.json says about them: no rows for ``intervals.calibrate_on`` calib or val; the K folds'
    out-of-fold rows for ``crossfit`` (the module docstring), also written to the run dir's out_of_fold.csv."""
    how, k = check_intervals(cfg)
    split = calibration_split(how, dm)
    n_split = {"calibration_split": split, f"n_{split}": int(sum(len(i) for _, i in dm.splits[split]))}
    if how != "crossfit":
        return split, [], {"calibrate_on": how, **n_split}
    if dm.features is None:
        raise ValueError("intervals.calibrate_on=crossfit: the data module serves no cached features")
    split_cfg = dm.cfg.get("split")
    gap = fold_gap(dm.spec, dm.margin, split_cfg.get("gap") if isinstance(split_cfg, Mapping) else None)
    folds = [f for f in blocked_folds(dm.splits["train"], k, gap) if f.n_held_out]
    for fold in folds:
        if not fold.n_train:
            raise ValueError(
                f"intervals.folds={k}: fold {fold.index + 1} leaves no training frame once {gap} frames each "
                "side of its held-out block are left out; use fewer folds, more training frames, or "
                "intervals.calibrate_on=val"
            )
    started = time.perf_counter()
    rows: list[dict[str, Any]] = []
    with _rng_kept(), tempfile.TemporaryDirectory(prefix="forcevision-crossfit-") as workdir:
        for fold in folds:
            print(
                f"crossfit fold {fold.index + 1}/{k}: training on {fold.n_train} frames, "
                f"predicting {fold.n_held_out} held out"
            )
            rows += _out_of_fold(cfg, module, dm, fold, Path(workdir))
    write_predictions(run_output_dir(cfg) / OUT_OF_FOLD_CSV, rows)
    return (
        split,
        rows,
        {
            "calibrate_on": "crossfit",
            "folds": k,
            "gap": gap,
            "n_out_of_fold": len(rows),
            **n_split,
            "crossfit_s": round(time.perf_counter() - started, 2),
        },
    )
