"""ForceLitModule: the one LightningModule; trains any ForceEstimator composition and evaluates it.

Its hyper-parameters are plain component configs plus data statistics, so
``ForceLitModule.load_from_checkpoint(path)`` rebuilds the model with nothing but the checkpoint.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from forcevision.metrics import ForceMetrics, summarise
from forcevision.models.estimator import ForceEstimator

LOSSES = {"mse": nn.MSELoss, "l1": nn.L1Loss, "huber": nn.HuberLoss}
EVAL_SPLITS = ("val", "test")


class ForceLitModule(L.LightningModule):
    """Fits the estimator on normalised force; reports metrics in newtons per split."""

    def __init__(
        self,
        model: Mapping[str, Any],
        optim: Mapping[str, Any] | None = None,
        loss: str = "mse",
        target_mean: float = 0.0,
        target_std: float = 1.0,
        max_abs_force: float = 1.0,
        train_median: float | None = None,
        bin_width: float = 20.0,
        points: Mapping[str, Any] | None = None,
        plugins: Mapping[str, str] | None = None,
        pretrained: Mapping[str, bool] | None = None,
        estimator: ForceEstimator | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["estimator"])
        if loss not in LOSSES:
            raise ValueError(f"loss: unknown loss '{loss}'; valid: {', '.join(LOSSES)}")
        self.estimator = estimator if estimator is not None else ForceEstimator(**model)
        self.loss_fn = LOSSES[loss]()
        self.register_buffer("target_mean", torch.tensor(float(target_mean)))
        self.register_buffer("target_std", torch.tensor(max(float(target_std), 1e-6)))
        self.train_metrics = ForceMetrics(max_abs_force=max_abs_force, bin_width=bin_width)
        self.val_metrics = ForceMetrics(max_abs_force=max_abs_force, bin_width=bin_width)
        self.eval_splits: tuple[str, ...] = EVAL_SPLITS
        self.eval_metrics = nn.ModuleDict()
        self.max_abs_force = float(max_abs_force)
        self.eval_results: dict[str, dict[str, Any]] = {}
        self.eval_predictions: dict[str, list[dict[str, Tensor]]] = {}

    # -- inference ----------------------------------------------------------------------------
    def _normalised(self, batch: Mapping[str, Any]) -> tuple[Tensor, dict[str, Tensor]]:
        """Normalised predictions and their provenance, flat over windows (or over a clip's centres)."""
        if "valid" in batch:  # end-to-end clips: every real centre of every clip
            valid = batch["valid"]
            pred = self.estimator.forward_clip(batch)[valid]
            info = {
                "force": batch["force"][valid],
                "frame": batch["frame"][valid],
                "t": batch["t"][valid],
                "recording": batch["recording"][:, None].expand_as(valid)[valid],
            }
            return pred, info
        return self.estimator(batch), {
            k: batch[k] for k in ("force", "frame", "t", "recording") if k in batch
        }

    def forward(self, batch: Mapping[str, Any]) -> Tensor:
        """Force in newtons for each window in the batch (for each real centre of clip batches)."""
        return self._normalised(batch)[0] * self.target_std + self.target_mean

    def _normalised_loss(self, batch: Mapping[str, Any]) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
        pred_n, info = self._normalised(batch)
        target_n = (info["force"].float() - self.target_mean) / self.target_std
        loss = self.loss_fn(pred_n, target_n) + 1e-3 * self.estimator.extra_loss()
        return loss, pred_n * self.target_std + self.target_mean, info

    # -- loops --------------------------------------------------------------------------------
    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor:
        loss, pred, info = self._normalised_loss(batch)
        self.train_metrics.update(pred.detach(), info["force"].float())
        self.log("train/loss", loss, prog_bar=True, batch_size=len(pred), on_step=False, on_epoch=True)
        return loss

    def on_train_epoch_end(self) -> None:
        self.log("train/mae", self.train_metrics["mae"].compute(), prog_bar=False)
        self.train_metrics.reset()

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        loss, pred, info = self._normalised_loss(batch)
        self.val_metrics.update(pred, info["force"].float())
        self.log("val/loss", loss, batch_size=len(pred), on_step=False, on_epoch=True)

    def on_validation_epoch_end(self) -> None:
        self.log("val/mae", self.val_metrics["mae"].compute(), prog_bar=True)
        self.val_metrics.reset()

    def on_test_epoch_start(self) -> None:
        self.eval_predictions = {s: [] for s in self.eval_splits}
        self.eval_metrics = nn.ModuleDict(
            {
                s: ForceMetrics(max_abs_force=self.max_abs_force, bin_width=self.hparams.bin_width).to(
                    self.device
                )
                for s in self.eval_splits
            }
        )

    def test_step(self, batch: Mapping[str, Any], batch_idx: int, dataloader_idx: int = 0) -> None:
        """Dataloader i evaluates ``eval_splits[i]`` (val and test after training)."""
        split = self.eval_splits[dataloader_idx]
        pred_n, info = self._normalised(batch)
        pred = pred_n * self.target_std + self.target_mean
        self.eval_metrics[split].update(pred, info["force"].float())
        self.eval_predictions[split].append(
            {
                "recording": info["recording"].detach().cpu(),
                "frame": info["frame"].detach().cpu(),
                "t": info["t"].detach().cpu(),
                "reference": info["force"].detach().float().cpu(),
                "prediction": pred.detach().float().cpu(),
            }
        )

    def on_test_epoch_end(self) -> None:
        self.eval_results = {}
        for split, metric in self.eval_metrics.items():
            if not self.eval_predictions.get(split):
                continue
            result = summarise(metric)
            self.eval_results[split] = result
            for key in ("mae", "rmse", "percent_of_max", "pearson_r"):
                if result.get(key) is not None:
                    self.log(f"{split}/{key}", float(result[key]), add_dataloader_idx=False)

    def predict_step(self, batch: Mapping[str, Any], batch_idx: int, dataloader_idx: int = 0) -> Tensor:
        return self(batch)

    # -- optimisation -------------------------------------------------------------------------
    def configure_optimizers(self) -> Any:
        optim = dict(self.hparams.optim or {})
        name = optim.get("name", "adam")
        params = [p for p in self.parameters() if p.requires_grad]
        lr, wd = float(optim.get("lr", 1e-3)), float(optim.get("weight_decay", 0.0))
        if name == "adam":
            opt = torch.optim.Adam(params, lr=lr, weight_decay=wd)
        elif name == "adamw":
            opt = torch.optim.AdamW(params, lr=lr, weight_decay=wd)
        elif name == "sgd":
            opt = torch.optim.SGD(params, lr=lr, weight_decay=wd, momentum=float(optim.get("momentum", 0.9)))
        else:
            raise ValueError(f"optim.name: unknown optimiser '{name}'; valid: adam, adamw, sgd")
        scheduler = optim.get("scheduler", "none")
        if scheduler in (None, "none"):
            return opt
        if scheduler == "cosine":
            max_epochs = max(int(self.trainer.max_epochs or 1), 1) if self._trainer else 1
            sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max_epochs)
        elif scheduler == "step":
            sched = torch.optim.lr_scheduler.StepLR(
                opt, step_size=int(optim.get("step_size", 1000)), gamma=float(optim.get("gamma", 0.1))
            )
        else:
            raise ValueError(f"optim.scheduler: unknown scheduler '{scheduler}'; valid: none, cosine, step")
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}
