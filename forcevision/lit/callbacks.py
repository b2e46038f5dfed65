"""Lightning callbacks: per-epoch learning curves (train and val MAE; other splits opt-in) for Fig. 5C/D, and
the random-number state a resumed run needs to continue as an uninterrupted one."""

from __future__ import annotations

import csv
import io
import random
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch

from forcevision.utils.outputs import atomic_write_text


class LearningCurves(L.Callback):
    """Keep train and val MAE after each validation; write ``<dirpath>/curves.csv``.

    ``score_splits`` adds splits scored by this callback every ``every_n_epochs`` (e.g. ``[test]`` for the
    paper's test-MAE-against-epoch figure). It is opt-in: a test curve in view invites tuning by eye, and
    in end_to_end mode it re-encodes the split every epoch. Model selection never looks at these numbers:
    checkpoints and early stopping use val only. Columns: ``epoch, train_mae, val_mae, <split>_mae…``.
    """

    def __init__(self, dirpath: str, score_splits: Sequence[str] = (), every_n_epochs: int = 1) -> None:
        self.path = Path(dirpath) / "curves.csv"
        self.score_splits = tuple(str(s) for s in score_splits or ())
        unknown = [s for s in self.score_splits if s not in ("train", "val", "test")]
        if unknown:
            raise ValueError(
                f"callbacks.learning_curves.score_splits: unknown split '{unknown[0]}'; valid: train, val, test"
            )
        self.every_n_epochs = max(1, int(every_n_epochs))
        self.rows: list[dict[str, float | int | None]] = []

    @torch.no_grad()
    def _score(self, trainer: L.Trainer, module: L.LightningModule, split: str) -> float | None:
        dm = trainer.datamodule
        if dm is None or not hasattr(dm, "loader") or not dm.splits.get(split):
            return None
        was_training = module.training
        module.eval()
        # a DataLoader iterator draws its base seed from the global RNG: scoring must not shift the
        # training's shuffles and dropout, so an opt-in curve leaves the trained model unchanged
        with torch.random.fork_rng(devices=[]):
            try:
                return self._mean_error(trainer, module, dm.loader(split))
            finally:
                module.train(was_training)

    @staticmethod
    def _mean_error(trainer: L.Trainer, module: L.LightningModule, loader) -> float | None:
        total, count = 0.0, 0
        for batch in loader:
            batch = trainer.strategy.batch_to_device(batch)
            errors = module.absolute_errors(batch)
            total += float(errors.sum())
            count += int(errors.numel())
        return total / count if count else None

    def on_validation_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if trainer.sanity_checking or trainer.current_epoch % self.every_n_epochs:
            return

        # this hook runs before the module's own epoch-end hooks reset its metrics, so both hold this epoch
        def mae(metrics) -> float | None:
            return float(metrics["mae"].compute()) if metrics is not None and metrics.n else None

        row: dict[str, float | int | None] = {
            "epoch": trainer.current_epoch,
            "train_mae": mae(getattr(module, "train_metrics", None)),
            "val_mae": mae(getattr(module, "val_metrics", None)),
        }
        row.update({f"{split}_mae": self._score(trainer, module, split) for split in self.score_splits})
        self.rows.append(row)

    def state_dict(self) -> dict[str, Any]:
        """The rows so far, saved in checkpoints: a resumed run's curves.csv has every epoch."""
        return {"rows": [dict(r) for r in self.rows]}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        self.rows = [dict(r) for r in state_dict.get("rows", [])]

    def on_fit_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if not self.rows or trainer.fast_dev_run or not trainer.is_global_zero:
            return
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(self.rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.path, buf.getvalue())


class RandomState(L.Callback):
    """Saves the torch, numpy and Python RNG states in every checkpoint and restores them on resume.

    With the training order a function of (seed, epoch) (:class:`forcevision.lit.sampling.EpochShuffle`),
    dropout and any other draw from the global generators are what remains; restoring their state at the
    checkpoint makes a run resumed from ``last.ckpt`` end with the same weights as one never interrupted.
    Stored as tensors and plain lists, so checkpoints still load with ``weights_only=True``.
    """

    def state_dict(self) -> dict[str, Any]:
        numpy_state = np.random.get_state(legacy=False)
        version, internal, gauss = random.getstate()
        state: dict[str, Any] = {
            "torch": torch.get_rng_state(),
            "numpy": {
                "bit_generator": str(numpy_state["bit_generator"]),
                "key": torch.from_numpy(np.asarray(numpy_state["state"]["key"], dtype=np.int64)),
                "pos": int(numpy_state["state"]["pos"]),
                "has_gauss": int(numpy_state["has_gauss"]),
                "gauss": float(numpy_state["gauss"]),
            },
            "python": {"version": int(version), "internal": list(internal), "gauss": gauss},
        }
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        if not state_dict:
            return
        torch.set_rng_state(state_dict["torch"])
        n = state_dict["numpy"]
        np.random.set_state(
            {
                "bit_generator": n["bit_generator"],
                "state": {"key": n["key"].numpy().astype(np.uint32), "pos": int(n["pos"])},
                "has_gauss": int(n["has_gauss"]),
                "gauss": float(n["gauss"]),
            }
        )
        p = state_dict["python"]
        random.setstate((int(p["version"]), tuple(int(v) for v in p["internal"]), p["gauss"]))
        if "cuda" in state_dict and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(list(state_dict["cuda"]))
