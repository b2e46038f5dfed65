"""Lightning callbacks: per-epoch learning curves (train, val and test MAE) for the paper's Fig. 5C/D."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import lightning as L
import torch

from forcevision.outputs import atomic_write_text


class LearningCurves(L.Callback):
    """After each validation, score the test split too (cheap on cached features) and keep a curve.

    Model selection never looks at these test numbers: checkpoints and early stopping use val only.
    The curve is written to ``<dirpath>/curves.csv`` (epoch, train_mae, val_mae, test_mae).
    """

    def __init__(self, dirpath: str, split: str = "test", every_n_epochs: int = 1) -> None:
        self.path = Path(dirpath) / "curves.csv"
        self.split = split
        self.every_n_epochs = max(1, int(every_n_epochs))
        self.rows: list[dict[str, float | int | None]] = []

    @torch.no_grad()
    def _score(self, trainer: L.Trainer, module: L.LightningModule) -> float | None:
        dm = trainer.datamodule
        if dm is None or not hasattr(dm, "loader") or not dm.splits.get(self.split):
            return None
        total, count = 0.0, 0
        was_training = module.training
        module.eval()
        try:
            for batch in dm.loader(self.split):
                batch = trainer.strategy.batch_to_device(batch)
                pred_n, info = module._normalised(batch)
                pred = pred_n * module.target_std + module.target_mean
                total += float((pred - info["force"].float()).abs().sum())
                count += int(pred.numel())
        finally:
            module.train(was_training)
        return total / count if count else None

    def on_validation_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if trainer.sanity_checking or trainer.current_epoch % self.every_n_epochs:
            return

        # this hook runs before the module's own epoch-end hooks reset its metrics, so both hold this epoch
        def mae(metrics) -> float | None:
            return float(metrics["mae"].compute()) if metrics is not None and metrics.n else None

        self.rows.append(
            {
                "epoch": trainer.current_epoch,
                "train_mae": mae(getattr(module, "train_metrics", None)),
                "val_mae": mae(getattr(module, "val_metrics", None)),
                f"{self.split}_mae": self._score(trainer, module),
            }
        )

    def on_fit_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if not self.rows or trainer.fast_dev_run:
            return
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(self.rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.path, buf.getvalue())
