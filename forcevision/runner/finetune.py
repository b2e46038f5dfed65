"""Staged training's optional step (a): fine-tune encoders on per-frame force regression, then cache.

Each chosen encoder gets a linear force head and trains on the training split's target frames only (one
frame in, that frame's force out), with early stopping on the validation frames; the best weights are kept
and frozen. The feature cache is keyed by a hash of the weights, so fine-tuned features never mix with the
frozen backbone's, and the run's checkpoint carries the fine-tuned encoder.
"""

from __future__ import annotations

import logging
import tempfile
import time
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint, RichProgressBar
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset

from forcevision.data.augment import ImageAugment
from forcevision.data.datasets import FrameDataset
from forcevision.data.frames import PointCloudSpec
from forcevision.data.recording import Recording
from forcevision.models.base import Encoder
from forcevision.models.weights import set_frozen
from forcevision.utils.progress import training_callbacks
from forcevision.utils.safety import safe_load

__all__ = ["FrameRegression", "finetune_encoders", "per_frame_targets"]

log = logging.getLogger(__name__)


def per_frame_targets(pairs: Sequence[tuple[int, np.ndarray]]) -> dict[int, np.ndarray]:
    """A split's (recording, target indices) pairs as {recording: frames}."""
    out: dict[int, list[np.ndarray]] = {}
    for rec, idx in pairs:
        out.setdefault(int(rec), []).append(np.asarray(idx))
    return {rec: np.unique(np.concatenate(parts)) for rec, parts in out.items()}


class _FramesWithForce(Dataset):
    """FrameDataset items with the frame's reference force (N) added under ``force``."""

    def __init__(self, frames: FrameDataset) -> None:
        self.frames = frames

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> dict[str, Any]:
        item = self.frames[i]
        rec = self.frames.recordings[int(item["recording"])]
        item["force"] = torch.tensor(float(rec.target[int(item["frame"])]))
        return item


#: the inputs :class:`~forcevision.data.augment.ImageAugment` applies to (uint8 images)
AUGMENTED_INPUTS = ("rgb", "rgb_change")


class FrameRegression(L.LightningModule):
    """An encoder and a linear head regressing each frame's (standardised) force; MSE, Adam. ``augment``
    varies each training batch's images (an image encoder's only; validation frames are never augmented)."""

    def __init__(
        self,
        encoder: Encoder,
        lr: float,
        weight_decay: float,
        target_mean: float,
        target_std: float,
        augment: ImageAugment | None = None,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.augment = augment if augment is not None and encoder.input_key in AUGMENTED_INPUTS else None
        self.head = nn.Linear(int(encoder.out_dim), 1)
        self.lr, self.weight_decay = float(lr), float(weight_decay)
        self.target_mean, self.target_std = float(target_mean), max(float(target_std), 1e-6)

    def forward(self, x: Tensor) -> Tensor:
        """Force (N) of each frame."""
        return self.head(self.encoder(x)).squeeze(-1) * self.target_std + self.target_mean

    def training_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> Tensor:
        x = batch[self.encoder.input_key]
        if self.augment is not None and self.augment.enabled:
            x = self.augment(x)  # torch's RNG: seeded with the run
        pred = self.head(self.encoder(x)).squeeze(-1)
        loss = nn.functional.mse_loss(pred, (batch["force"] - self.target_mean) / self.target_std)
        self.log("finetune/train_loss", loss, prog_bar=True, batch_size=len(pred))
        return loss

    def validation_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> None:
        mae = (self(batch[self.encoder.input_key]) - batch["force"]).abs().mean()
        self.log("finetune/val_mae", mae, prog_bar=True, batch_size=len(batch["force"]))

    def configure_optimizers(self) -> torch.optim.Optimizer:
        params = [p for p in self.parameters() if p.requires_grad]
        return torch.optim.Adam(params, lr=self.lr, weight_decay=self.weight_decay)


def finetune_encoders(
    encoders: Mapping[str, Encoder],
    recordings: Sequence[Recording],
    train_frames: dict[int, np.ndarray],
    val_frames: dict[int, np.ndarray],
    points: PointCloudSpec,
    slots: Sequence[str],
    epochs: int = 10,
    lr: float = 1e-4,
    weight_decay: float = 0.0,
    patience: int = 3,
    batch_size: int = 16,
    num_workers: int = 0,
    accelerator: str = "auto",
    precision: str = "32",
    progress: bool = True,
    augment: ImageAugment | None = None,
) -> dict[str, dict[str, float]]:
    """Fine-tune ``encoders[slot]`` for each slot in place, on training frames only; return per-slot summary
    (best validation MAE in N, the epochs run and the seconds taken). Frames of other splits are never seen
    by the optimiser; ``augment`` varies an image slot's training frames (:class:`ImageAugment`)."""
    unknown = [s for s in slots if s not in encoders]
    if unknown:
        raise ValueError(
            f"finetune.slots: no encoder slot {unknown[0]!r}; the model's slots are {', '.join(encoders)}"
        )
    if not train_frames or not any(len(v) for v in train_frames.values()):
        raise ValueError("finetune: the training split has no target frames")
    forces = np.concatenate([recordings[r].target[idx] for r, idx in train_frames.items()])
    summary: dict[str, dict[str, float]] = {}
    for slot in slots:
        enc = encoders[slot]
        if not any(True for _ in enc.parameters()):
            log.info("finetune: encoder slot %s has no parameters; nothing to fine-tune", slot)
            continue
        set_frozen(enc, False)
        module = FrameRegression(enc, lr, weight_decay, float(forces.mean()), float(forces.std()), augment)
        started = time.perf_counter()

        def loader(frames: dict[int, np.ndarray], shuffle: bool, key: str = enc.input_key) -> DataLoader:
            data = _FramesWithForce(FrameDataset(recordings, frames, [key], points))
            return DataLoader(data, batch_size=batch_size, shuffle=shuffle, num_workers=num_workers)

        has_val = bool(val_frames) and any(len(v) for v in val_frames.values())
        with tempfile.TemporaryDirectory(prefix=f"forcevision-finetune-{slot}-") as tmp:
            callbacks: list[L.Callback] = []
            if has_val:
                best = ModelCheckpoint(dirpath=tmp, monitor="finetune/val_mae", mode="min", save_top_k=1)
                callbacks = [best, EarlyStopping(monitor="finetune/val_mae", mode="min", patience=patience)]
            # the rich bar (batches done/total, elapsed, ETA) where forcevision.utils.progress draws bars
            callbacks, show_bar = training_callbacks([*callbacks, RichProgressBar()], progress)
            trainer = L.Trainer(
                max_epochs=int(epochs),
                accelerator=accelerator,
                devices=1,
                precision=precision,
                logger=False,
                callbacks=callbacks,
                enable_checkpointing=has_val,
                enable_progress_bar=show_bar,
                enable_model_summary=False,
                num_sanity_val_steps=0,
            )
            trainer.fit(
                module,
                train_dataloaders=loader(train_frames, shuffle=True),
                val_dataloaders=loader(val_frames, shuffle=False) if has_val else None,
            )
            if has_val and best.best_model_path:
                state = safe_load(best.best_model_path, map_location="cpu")["state_dict"]
                module.load_state_dict(state)
        set_frozen(enc.cpu())
        summary[slot] = {
            "best_val_mae": float(best.best_model_score)
            if has_val and best.best_model_score is not None
            else float("nan"),
            "epochs": int(trainer.current_epoch),
            "seconds": round(time.perf_counter() - started, 1),
            "augmented": bool(module.augment is not None and module.augment.enabled),
        }
        log.info(
            "finetune: %s best val MAE %.3f N after %d epochs",
            slot,
            summary[slot]["best_val_mae"],
            summary[slot]["epochs"],
        )
    return summary
