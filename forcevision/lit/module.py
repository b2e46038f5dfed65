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
from torchmetrics import MeanMetric

from forcevision.data.numerics import NumericalFaultError, check_on_nan
from forcevision.evaluation.metrics import ForceMetrics, inverse_bin_weights, summarise
from forcevision.lit.bootstrap import block_bootstrap_counts, check_member_bootstrap
from forcevision.lit.losses import (
    LOSS_WEIGHTINGS,
    LOSSES,
    bounded_log_scale,
    check_loss_config,
    sample_weights,
    uncertainty_loss,
)
from forcevision.lit.optim import build_optimizers
from forcevision.lit.targets import TargetStatistics
from forcevision.models.estimator import ForceEstimator

__all__ = [
    "EVAL_SPLITS",
    "LOSSES",
    "LOSS_WEIGHTINGS",
    "ForceLitModule",
    "inverse_bin_weights",
    "sample_weights",
]

EVAL_SPLITS = ("val", "test")
#: what a checkpoint records about how its model was built and fed (read back by forcevision.cli.eval)
PROVENANCE_DEFAULTS: dict[str, Any] = {
    "points": None,
    "plugins": {},
    "pretrained": {},
    "extract_precision": "32",
    "init_from": None,  # the checkpoint the run started from and what was loaded (forcevision.runner.init_from)
}
PROVENANCE_KEYS = tuple(PROVENANCE_DEFAULTS)


class ForceLitModule(L.LightningModule):
    """Fits the estimator on normalised force; reports metrics in newtons per split.

    ``loss_weighting`` weights each training sample's loss (``sum(w·loss) / sum(w)`` per batch) so
    that large presses are not traded away for many small-force frames: ``none`` (default),
    ``magnitude`` (``w = 1 + |F| / loss_weight_scale``, ``loss_weight_scale`` in newtons) or
    ``inverse_bin`` (``w = targets.bin_weights[floor(|F| / bin_width)]``, last bin open-ended; compute
    them from the training targets with :func:`forcevision.evaluation.metrics.inverse_bin_weights`).
    Weights use the reference force in newtons and apply to every loss in ``LOSSES``. Validation and
    test losses and metrics are unweighted.

    ``targets`` are the training targets' statistics (:class:`forcevision.lit.targets.TargetStatistics` or
    its mapping): normalisation, the percent-of-max divisor and bins, the inverse-bin weights.
    ``provenance`` is only recorded, for evaluation from the checkpoint: the point-cloud spec
    (``points``), the plugins loaded, which slots had pretrained weights, and the staged feature
    extraction's precision (``extract_precision``, ``"32"`` or ``"bf16"``) so that evaluation extracts
    features the same way.

    ``member_bootstrap`` (an ensemble, ``model.members > 1``, only): each member's training loss counts every
    window as often as a Poisson(1) block bootstrap of the training windows says (blocks of that many frames
    of each recording, drawn from ``bootstrap_seed``; :mod:`forcevision.lit.bootstrap`), so the members fit
    different resamples of the data (bagging) rather than the same batches. None: they share the data.

    ``on_nan`` (``stop`` | ``skip``; a training policy, not saved in the checkpoint): a training step whose
    loss is NaN or Inf raises :class:`~forcevision.data.numerics.NumericalFaultError` naming the batch and the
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
        member_bootstrap: int | None = None,
        bootstrap_seed: int = 0,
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
                "member_bootstrap": member_bootstrap,
                "bootstrap_seed": int(bootstrap_seed),
            }
        )
        scale = check_loss_config(loss, loss_weighting, loss_weight_scale, stats.bin_weights)
        bin_weights = stats.bin_weights
        self.targets = stats
        self.estimator = estimator if estimator is not None else ForceEstimator(**model)
        self.loss_fn = LOSSES[loss]()
        self.sample_loss_fn = LOSSES[loss](reduction="none")
        self.loss_weighting = loss_weighting
        self.loss_weight_scale = scale
        self.on_nan = check_on_nan(on_nan)
        self.member_bootstrap = check_member_bootstrap(member_bootstrap, self.estimator.members)
        self.bootstrap_seed = int(bootstrap_seed)
        self.skipped_steps = 0  # training steps skipped for a non-finite loss (on_nan=skip)
        #: the split-conformal interval calibration (forcevision/evaluation/intervals.py), fitted on val after training
        #: and saved with the checkpoint, so predict and stream give the same intervals
        self.calibration: dict[str, Any] | None = None
        self.register_buffer(
            "bin_weights", torch.tensor(bin_weights or [], dtype=torch.float32), persistent=False
        )
        self.register_buffer("target_mean", torch.tensor(float(stats.mean)))
        self.register_buffer("target_std", torch.tensor(max(float(stats.std), 1e-6)))
        if self.estimator.axis_heads:
            if stats.tangential_mean is None or stats.tangential_std is None:
                raise ValueError(
                    "model.target=xyz needs targets.tangential_mean and targets.tangential_std (the x and y "
                    "training forces' statistics: TargetStatistics.of(..., tangential=<[n, 2] forces>))"
                )
            self.register_buffer("tangential_mean", torch.tensor(stats.tangential_mean, dtype=torch.float32))
            self.register_buffer("tangential_std", torch.tensor(stats.tangential_std, dtype=torch.float32))
        self.train_metrics = ForceMetrics(max_abs_force=stats.max_abs_force, bin_width=stats.bin_width)
        self.val_metrics = ForceMetrics(max_abs_force=stats.max_abs_force, bin_width=stats.bin_width)
        self.train_loss, self.val_loss = MeanMetric(), MeanMetric()  # epoch means, weighted by batch size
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
            if self.estimator.uncertainty != "none" or self.estimator.axis_heads:
                raise ValueError(
                    f"model.uncertainty={self.estimator.uncertainty} and model.target={self.estimator.target} "
                    "need window batches (train_mode=staged); end_to_end clips give the z force only"
                )
            return pred, info
        info = {k: batch[k] for k in ("force", "force_xy", "frame", "t", "recording") if k in batch}
        if self.estimator.more_members:  # an ensemble: the members' mean, and each member for its own loss
            info["members"] = self.estimator.member_outputs(batch)  # [B, K]
            return info["members"].mean(dim=-1), info
        if self.estimator.uncertainty == "none" and not self.estimator.axis_heads:
            return self.estimator(batch), info
        outputs = self.estimator.outputs(batch)
        axes = set(self.estimator.axis_heads)
        if self.estimator.uncertainty != "none":
            info["uncertainty"] = {k: v for k, v in outputs.items() if k != "force" and k not in axes}
        if axes:
            info["tangential"] = torch.stack(
                [outputs[k].reshape(outputs["force"].shape) for k in self.estimator.axis_heads], dim=-1
            )
        return outputs["force"], info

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
        """Loss on normalised force (weighted per ``loss_weighting`` when ``weighted``), forces in N.

        An ensemble (``model.members > 1``) is trained with the mean of its members' own losses, and scored by
        the loss of their mean prediction; both use the same forward pass.
        """
        pred_n, info = self._normalised(batch)
        force = info["force"].float()
        target_n = (force - self.target_mean) / self.target_std
        counts = None
        if "members" in info and self.training:
            # every member against the target, not their mean: independent members, not one co-adapted sum
            trained = info["members"].reshape(*target_n.shape, -1)
            target_k = target_n.unsqueeze(-1).expand_as(trained)
            if weighted and self.member_bootstrap is not None:  # the training loss: each member its resample
                counts = self._bootstrap_counts(info, trained.shape[-1]).reshape(trained.shape)
        else:
            trained, target_k = pred_n, target_n
        if (weighted and self.loss_weighting != "none") or counts is not None:
            if trained.shape != target_k.shape and trained.numel() == target_k.numel():
                trained = trained.reshape(target_k.shape)
            per_sample = self.sample_loss_fn(trained, target_k)
            if counts is not None:  # E[count] = 1: the loss keeps its scale, each member its own windows
                per_sample = per_sample * counts.to(per_sample.dtype)
            if per_sample.dim() > force.dim():
                per_sample = per_sample.mean(dim=-1)
            if self.loss_weighting == "none":
                w = torch.ones_like(per_sample)
            else:
                w = sample_weights(
                    force,
                    self.loss_weighting,
                    scale=self.loss_weight_scale,
                    bin_width=self.targets.bin_width,
                    bin_weights=self.bin_weights,
                ).to(per_sample.dtype)
            data_loss = (w * per_sample).sum() / w.sum().clamp(min=torch.finfo(w.dtype).tiny)
        else:
            data_loss = self.loss_fn(trained, target_k)
        loss = data_loss + 1e-3 * self.estimator.extra_loss()
        if "tangential" in info:
            loss = loss + self._tangential_loss(info)
        if "uncertainty" in info:
            loss = loss + self._uncertainty_loss(pred_n.detach(), target_n, info["uncertainty"])
        return loss, pred_n * self.target_std + self.target_mean, info

    def _bootstrap_counts(self, info: Mapping[str, Tensor], members: int) -> Tensor:
        """Each window's Poisson(1) block-bootstrap count for each member, ``[B, members]``."""
        if "frame" not in info or "recording" not in info:
            raise ValueError(
                f"member_bootstrap={self.member_bootstrap}: the batch has no 'frame' or 'recording' to place "
                "its windows in the resample (window batches of the data module carry both)"
            )
        recording = info["recording"].reshape(info["frame"].shape)
        return block_bootstrap_counts(
            self.bootstrap_seed, members, recording, info["frame"], self.member_bootstrap
        )

    def _tangential_loss(self, info: Mapping[str, Tensor]) -> Tensor:
        """The axis heads' loss (model.target=xyz): the same loss on the x and y forces, each normalised by its
        own training statistics, summed over the two axes (so each axis weighs as much as z)."""
        if "force_xy" not in info:
            raise ValueError(
                "model.target=xyz: the batch has no 'force_xy' (the data module must be built with "
                "tangential=True)"
            )
        target = (info["force_xy"].float() - self.tangential_mean) / self.tangential_std
        pred = info["tangential"].reshape(target.shape)
        return 2.0 * self.loss_fn(pred, target)

    def tangential_newtons(self, normalised: Tensor) -> Tensor:
        """The axis heads' normalised outputs ``[..., 2]`` in newtons (x, y)."""
        return normalised.float() * self.tangential_std + self.tangential_mean

    def _uncertainty_loss(self, pred_n: Tensor, target_n: Tensor, extra: Mapping[str, Tensor]) -> Tensor:
        """Gaussian NLL of the target around the (detached) force output with the predicted log σ, or the
        pinball loss of the two quantile outputs; normalised units. The force head's training is unchanged."""
        return uncertainty_loss(self.estimator.uncertainty, self.estimator.quantiles, pred_n, target_n, extra)

    def interval(
        self, force: Tensor, extra: Mapping[str, Tensor] | None = None
    ) -> tuple[Tensor, Tensor] | None:
        """The calibrated interval (N) around ``force`` (N), given the uncertainty outputs in normalised units
        as the estimator gives them; None when the checkpoint carries no calibration."""
        if not self.calibration:
            return None
        from forcevision.evaluation.intervals import Conformal

        newtons = (
            {k: v.float().cpu().numpy() for k, v in self.uncertainty_in_newtons(extra).items()}
            if extra
            else {}
        )
        lower, upper = Conformal.from_dict(self.calibration).interval(
            force.float().cpu().numpy(),
            scale=newtons.get("scale"),
            lower=newtons.get("lower_raw"),
            upper=newtons.get("upper_raw"),
        )
        return torch.as_tensor(lower, dtype=torch.float32), torch.as_tensor(upper, dtype=torch.float32)

    def uncertainty_in_newtons(self, extra: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """The uncertainty outputs in newtons: ``scale`` (σ) or ``lower_raw``/``upper_raw`` (before calibration)."""
        if "log_scale" in extra:
            return {"scale": torch.exp(bounded_log_scale(extra["log_scale"].float())) * self.target_std}
        lower = extra["lower"].float() * self.target_std + self.target_mean
        upper = extra["upper"].float() * self.target_std + self.target_mean
        return {"lower_raw": torch.minimum(lower, upper), "upper_raw": torch.maximum(lower, upper)}

    # -- loops --------------------------------------------------------------------------------
    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor | None:
        loss, pred, info = self._normalised_loss(batch, weighted=True)
        if not bool(torch.isfinite(loss.detach())):  # one scalar read per step
            if self.on_nan == "skip":
                self.skipped_steps += 1
                return None  # Lightning skips backward and the optimiser step
            raise NumericalFaultError(self._loss_fault(loss, pred, info, batch_idx))
        self.train_metrics.update(pred.detach(), info["force"].float())
        self.train_loss.update(loss.detach(), len(pred))
        self.log("train/loss", self.train_loss, prog_bar=True, on_step=False, on_epoch=True)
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
        if self.calibration is not None:
            checkpoint["calibration"] = dict(self.calibration)

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self.skipped_steps = int((checkpoint.get("numerical_faults") or {}).get("skipped_steps", 0))
        calibration = checkpoint.get("calibration")
        self.calibration = dict(calibration) if calibration else None

    # Across DDP ranks every logged value is a torchmetrics object (MAE; the loss as a mean weighted by batch
    # size), which Lightning computes at the epoch's end, torchmetrics syncing its states over every rank's
    # windows, and then resets. (Lightning's own sync_dist mean of a logged tensor averages the ranks' sample
    # counts in an integer tensor: on gloo, counts 3 and 2 give 2, not 2.5, and a val/loss 5/4 too large.)
    def on_train_epoch_start(self) -> None:
        self.train_metrics.reset()

    def on_train_epoch_end(self) -> None:
        self.log("train/mae", self.train_metrics["mae"], prog_bar=False)

    def on_validation_epoch_start(self) -> None:
        self.val_metrics.reset()

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        loss, pred, info = self._normalised_loss(batch)
        self.val_metrics.update(pred, info["force"].float())
        self.val_loss.update(loss, len(pred))
        self.log("val/loss", self.val_loss, on_step=False, on_epoch=True)

    def on_validation_epoch_end(self) -> None:
        self.log("val/mae", self.val_metrics["mae"], prog_bar=True)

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
                **(
                    {
                        k: v.detach().reshape(pred.shape).cpu()
                        for k, v in self.uncertainty_in_newtons(info["uncertainty"]).items()
                    }
                    if "uncertainty" in info
                    else {}
                ),
                # an ensemble's disagreement: the members' standard deviation, N
                **(
                    {
                        "member_std": info["members"].detach().float().std(dim=-1).reshape(pred.shape).cpu()
                        * self.target_std.cpu()
                    }
                    if "members" in info
                    else {}
                ),
                **(
                    {
                        "reference_xy": info["force_xy"].detach().float().reshape(-1, 2).cpu(),
                        "prediction_xy": self.tangential_newtons(info["tangential"])
                        .detach()
                        .reshape(-1, 2)
                        .cpu(),
                    }
                    if "tangential" in info
                    else {}
                ),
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
        """The optimiser (and schedule) of ``optim``: :func:`forcevision.lit.optim.build_optimizers`."""
        max_epochs = max(int(self.trainer.max_epochs or 1), 1) if self._trainer else 1
        params = [p for p in self.parameters() if p.requires_grad]
        return build_optimizers(self.hparams.optim, params, max_epochs=max_epochs)
