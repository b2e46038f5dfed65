"""ForceLitModule: the one LightningModule; trains any ForceEstimator composition and evaluates it.

Its hyper-parameters are plain component configs plus data statistics, so
``ForceLitModule.load_from_checkpoint(path)`` rebuilds the model with nothing but the checkpoint.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from forcevision.metrics import ForceMetrics, inverse_bin_weights, summarise
from forcevision.models.estimator import ForceEstimator
from forcevision.numerics import NumericalFaultError, check_on_nan
from forcevision.targets import TargetStatistics

__all__ = [
    "EVAL_SPLITS",
    "LOSSES",
    "LOSS_WEIGHTINGS",
    "ForceLitModule",
    "inverse_bin_weights",
    "sample_weights",
]

LOSSES = {"mse": nn.MSELoss, "l1": nn.L1Loss, "huber": nn.HuberLoss}
#: values of ``ForceLitModule(loss_weighting=...)``
LOSS_WEIGHTINGS = ("none", "magnitude", "inverse_bin")
EVAL_SPLITS = ("val", "test")
#: what a checkpoint records about how its model was built and fed (read back by forcevision.eval)
PROVENANCE_DEFAULTS: dict[str, Any] = {
    "points": None,
    "plugins": {},
    "pretrained": {},
    "extract_precision": "32",
}
PROVENANCE_KEYS = tuple(PROVENANCE_DEFAULTS)


def sample_weights(
    force: Tensor,
    weighting: str,
    scale: float = 20.0,
    bin_width: float = 20.0,
    bin_weights: Tensor | Sequence[float] | None = None,
) -> Tensor:
    """Per-sample loss weights from the reference force in newtons (any shape; same shape out).

    ``none``: ones; ``magnitude``: ``1 + |F| / scale``; ``inverse_bin``: ``bin_weights[i]`` for the
    ``|F|`` bin ``i = floor(|F| / bin_width)``, the last bin open-ended (see
    :func:`forcevision.metrics.inverse_bin_weights`).
    """
    magnitude = force.detach().abs().float()
    if weighting == "none":
        return torch.ones_like(magnitude)
    if weighting == "magnitude":
        return 1.0 + magnitude / float(scale)
    if weighting == "inverse_bin":
        if bin_weights is None:
            raise ValueError("loss_weighting='inverse_bin' needs bin_weights")
        table = torch.as_tensor(bin_weights, dtype=magnitude.dtype, device=magnitude.device)
        idx = torch.floor(magnitude / float(bin_width)).long().clamp(0, table.numel() - 1)
        return table[idx]
    raise ValueError(f"loss_weighting: unknown value '{weighting}'; valid: {', '.join(LOSS_WEIGHTINGS)}")


class ForceLitModule(L.LightningModule):
    """Fits the estimator on normalised force; reports metrics in newtons per split.

    ``loss_weighting`` weights each training sample's loss (``sum(w·loss) / sum(w)`` per batch) so
    that large presses are not traded away for many small-force frames: ``none`` (default),
    ``magnitude`` (``w = 1 + |F| / loss_weight_scale``, ``loss_weight_scale`` in newtons) or
    ``inverse_bin`` (``w = targets.bin_weights[floor(|F| / bin_width)]``, last bin open-ended; compute
    them from the training targets with :func:`forcevision.metrics.inverse_bin_weights`).
    Weights use the reference force in newtons and apply to every loss in ``LOSSES``. Validation and
    test losses and metrics are unweighted.

    ``targets`` are the training targets' statistics (:class:`forcevision.targets.TargetStatistics` or
    its mapping): normalisation, the percent-of-max divisor and bins, the inverse-bin weights.
    ``provenance`` is only recorded, for evaluation from the checkpoint: the point-cloud spec
    (``points``), the plugins loaded, which slots had pretrained weights, and the staged feature
    extraction's precision (``extract_precision``, ``"32"`` or ``"bf16"``) so that evaluation extracts
    features the same way.

    ``on_nan`` (``stop`` | ``skip``; a training policy, not saved in the checkpoint): a training step whose
    loss is NaN or Inf raises :class:`~forcevision.numerics.NumericalFaultError` naming the batch and the
    global step, or is skipped (no backward, no optimiser step) and counted in ``skipped_steps``.
    """

    def __init__(
        self,
        model: Mapping[str, Any],
        optim: Mapping[str, Any] | None = None,
        loss: str = "mse",
        loss_weighting: str = "none",
        loss_weight_scale: float = 20.0,
        targets: TargetStatistics | Mapping[str, Any] | None = None,
        provenance: Mapping[str, Any] | None = None,
        estimator: ForceEstimator | None = None,
        on_nan: str = "stop",
    ) -> None:
        super().__init__()
        stats = targets if isinstance(targets, TargetStatistics) else TargetStatistics.from_mapping(targets)
        unknown = sorted(set(provenance or {}) - set(PROVENANCE_KEYS))
        if unknown:
            raise ValueError(f"unknown key provenance.{unknown[0]}; valid keys: {', '.join(PROVENANCE_KEYS)}")
        self.save_hyperparameters(
            {
                "model": model,
                "optim": optim,
                "loss": loss,
                "loss_weighting": loss_weighting,
                "loss_weight_scale": loss_weight_scale,
                "targets": stats.to_dict(),
                "provenance": {**PROVENANCE_DEFAULTS, **dict(provenance or {})},
            }
        )
        if loss not in LOSSES:
            raise ValueError(f"loss: unknown loss '{loss}'; valid: {', '.join(LOSSES)}")
        if loss_weighting not in LOSS_WEIGHTINGS:
            raise ValueError(
                f"loss_weighting: unknown value '{loss_weighting}'; valid: {', '.join(LOSS_WEIGHTINGS)}"
            )
        scale = float(loss_weight_scale)
        if loss_weighting == "magnitude" and (not math.isfinite(scale) or scale <= 0):
            raise ValueError(
                f"loss_weight_scale must be a positive number of newtons, got {loss_weight_scale!r}"
            )
        bin_weights = stats.bin_weights
        if loss_weighting == "inverse_bin":
            if not bin_weights:
                raise ValueError(
                    "loss_weighting='inverse_bin' needs targets.bin_weights (one weight per |force| bin of "
                    "width bin_width from 0; compute them with "
                    "forcevision.metrics.inverse_bin_weights(train_forces, bin_width))"
                )
            if any(not math.isfinite(w) or w <= 0 for w in bin_weights):
                raise ValueError(
                    f"targets.bin_weights must be positive finite numbers, got {list(bin_weights)}"
                )
        self.targets = stats
        self.estimator = estimator if estimator is not None else ForceEstimator(**model)
        self.loss_fn = LOSSES[loss]()
        self.sample_loss_fn = LOSSES[loss](reduction="none")
        self.loss_weighting = loss_weighting
        self.loss_weight_scale = scale
        self.on_nan = check_on_nan(on_nan)
        self.skipped_steps = 0  # training steps skipped for a non-finite loss (on_nan=skip)
        self.register_buffer(
            "bin_weights", torch.tensor(bin_weights or [], dtype=torch.float32), persistent=False
        )
        self.register_buffer("target_mean", torch.tensor(float(stats.mean)))
        self.register_buffer("target_std", torch.tensor(max(float(stats.std), 1e-6)))
        self.train_metrics = ForceMetrics(max_abs_force=stats.max_abs_force, bin_width=stats.bin_width)
        self.val_metrics = ForceMetrics(max_abs_force=stats.max_abs_force, bin_width=stats.bin_width)
        self.eval_splits: tuple[str, ...] = EVAL_SPLITS
        self.eval_metrics = nn.ModuleDict()
        self.eval_results: dict[str, dict[str, Any]] = {}
        self.eval_predictions: dict[str, list[dict[str, Tensor]]] = {}

    @property
    def provenance(self) -> dict[str, Any]:
        """How the model was built and fed (points, plugins, pretrained slots, extraction precision)."""
        return dict(self.hparams.provenance)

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

    def absolute_errors(self, batch: Mapping[str, Any]) -> Tensor:
        """|prediction − reference| in newtons for each window (each real clip centre) of the batch."""
        pred_n, info = self._normalised(batch)
        return (pred_n * self.target_std + self.target_mean - info["force"].float()).abs()

    def _normalised_loss(
        self, batch: Mapping[str, Any], weighted: bool = False
    ) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
        """Loss on normalised force (weighted per ``loss_weighting`` when ``weighted``), forces in N."""
        pred_n, info = self._normalised(batch)
        force = info["force"].float()
        target_n = (force - self.target_mean) / self.target_std
        if weighted and self.loss_weighting != "none":
            if pred_n.shape != target_n.shape and pred_n.numel() == target_n.numel():
                pred_n = pred_n.reshape(target_n.shape)
            per_sample = self.sample_loss_fn(pred_n, target_n)
            w = sample_weights(
                force,
                self.loss_weighting,
                scale=self.loss_weight_scale,
                bin_width=self.targets.bin_width,
                bin_weights=self.bin_weights,
            ).to(per_sample.dtype)
            data_loss = (w * per_sample).sum() / w.sum().clamp(min=torch.finfo(w.dtype).tiny)
        else:
            data_loss = self.loss_fn(pred_n, target_n)
        loss = data_loss + 1e-3 * self.estimator.extra_loss()
        return loss, pred_n * self.target_std + self.target_mean, info

    # -- loops --------------------------------------------------------------------------------
    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor | None:
        loss, pred, info = self._normalised_loss(batch, weighted=True)
        if not bool(torch.isfinite(loss.detach())):  # one scalar read per step
            if self.on_nan == "skip":
                self.skipped_steps += 1
                return None  # Lightning skips backward and the optimiser step
            raise NumericalFaultError(self._loss_fault(loss, pred, info, batch_idx))
        self.train_metrics.update(pred.detach(), info["force"].float())
        self.log("train/loss", loss, prog_bar=True, batch_size=len(pred), on_step=False, on_epoch=True)
        return loss

    def _loss_fault(self, loss: Tensor, pred: Tensor, info: Mapping[str, Tensor], batch_idx: int) -> str:
        """What a non-finite training loss message says: where (batch, step, epoch) and what went first."""
        kind = "NaN" if bool(torch.isnan(loss)) else "Inf"
        source = "the predictions" if not bool(torch.isfinite(pred.detach()).all()) else "the loss (overflow)"
        if not bool(torch.isfinite(info["force"].float()).all()):
            source = "the reference forces"
        recs = sorted({int(r) for r in info["recording"].reshape(-1).tolist()}) if "recording" in info else []
        frames = info["frame"].reshape(-1) if "frame" in info else torch.zeros(0)
        span = f", frames {int(frames.min())}..{int(frames.max())}" if frames.numel() else ""
        return (
            f"training loss is {kind} at batch {batch_idx}, global step {self.global_step} (epoch "
            f"{self.current_epoch}; recording index(es) {recs}{span}), from {source}. "
            "Lower the learning rate (optim.lr), check the data, or set on_nan=skip to skip such steps "
            "(counted in metrics.json)"
        )

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["numerical_faults"] = {"skipped_steps": int(self.skipped_steps)}  # a resumed run counts on

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self.skipped_steps = int((checkpoint.get("numerical_faults") or {}).get("skipped_steps", 0))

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
                s: ForceMetrics(
                    max_abs_force=self.targets.max_abs_force, bin_width=self.targets.bin_width
                ).to(self.device)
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
