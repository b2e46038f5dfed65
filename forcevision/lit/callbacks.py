"""Lightning callbacks: per-epoch learning curves (train and val MAE; other splits opt-in) for Fig. 5C/D."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import lightning as L
import torch

from forcevision.outputs import atomic_write_text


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

    def on_fit_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if not self.rows or trainer.fast_dev_run or not trainer.is_global_zero:
            return
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(self.rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.path, buf.getvalue())
