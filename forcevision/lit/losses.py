"""The training losses of ForceLitModule: the loss table, per-sample loss weighting, the uncertainty losses.

Plain functions of tensors, so each can be tested without a LightningModule.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from torch import Tensor, nn

__all__ = [
    "LOSSES",
    "LOSS_WEIGHTINGS",
    "bounded_log_scale",
    "check_loss_config",
    "sample_weights",
    "uncertainty_loss",
]

LOSSES = {"mse": nn.MSELoss, "l1": nn.L1Loss, "huber": nn.HuberLoss}
#: values of ``ForceLitModule(loss_weighting=...)``
LOSS_WEIGHTINGS = ("none", "magnitude", "inverse_bin")


def bounded_log_scale(raw: Tensor, bound: float = 7.0) -> Tensor:
    """log σ (normalised units) from a head's raw output, smoothly within ±``bound``: a hard clamp would stop
    the gradient, and a scale head pushed past it by early large residuals would never come back."""
    return bound * torch.tanh(raw / bound)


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
    :func:`forcevision.evaluation.metrics.inverse_bin_weights`).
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


def check_loss_config(
    loss: str, loss_weighting: str, loss_weight_scale: float, bin_weights: Sequence[float] | None
) -> float:
    """Check a loss, its weighting and what the weighting needs; returns the scale (N) as a float.

    Raises ValueError naming the bad key and the valid values.
    """
    if loss not in LOSSES:
        raise ValueError(f"loss: unknown loss '{loss}'; valid: {', '.join(LOSSES)}")
    if loss_weighting not in LOSS_WEIGHTINGS:
        raise ValueError(
            f"loss_weighting: unknown value '{loss_weighting}'; valid: {', '.join(LOSS_WEIGHTINGS)}"
        )
    scale = float(loss_weight_scale)
    if loss_weighting == "magnitude" and (not math.isfinite(scale) or scale <= 0):
        raise ValueError(f"loss_weight_scale must be a positive number of newtons, got {loss_weight_scale!r}")
    if loss_weighting == "inverse_bin":
        if not bin_weights:
            raise ValueError(
                "loss_weighting='inverse_bin' needs targets.bin_weights (one weight per |force| bin of "
                "width bin_width from 0; compute them with "
                "forcevision.evaluation.metrics.inverse_bin_weights(train_forces, bin_width))"
            )
        if any(not math.isfinite(w) or w <= 0 for w in bin_weights):
            raise ValueError(f"targets.bin_weights must be positive finite numbers, got {list(bin_weights)}")
    return scale


def uncertainty_loss(
    kind: str,
    quantiles: Sequence[float],
    pred_n: Tensor,
    target_n: Tensor,
    extra: Mapping[str, Tensor],
) -> Tensor:
    """Gaussian NLL of the target around the (detached) force output with the predicted log σ (``kind`` =
    ``gaussian``), or the pinball loss of the two quantile outputs; normalised units."""
    if kind == "gaussian":
        log_scale = bounded_log_scale(extra["log_scale"].reshape(target_n.shape))
        z = (target_n - pred_n.reshape(target_n.shape)) * torch.exp(-log_scale)
        return (log_scale + 0.5 * z * z).mean()
    total = target_n.new_zeros(())
    for key, level in zip(("lower", "upper"), quantiles, strict=True):
        diff = target_n - extra[key].reshape(target_n.shape)
        total = total + torch.maximum(level * diff, (level - 1.0) * diff).mean()
    return total
