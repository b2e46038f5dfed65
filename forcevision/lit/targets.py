"""The training targets' statistics: what the training split's forces fix for a run and its checkpoint.

Normalisation (mean, std), the median baseline, the percent-of-max divisor and the per-bin range (max
|force|, bin width) and the optional inverse-bin loss weights all come from training targets only, so that
evaluation on any other data — held-out blocks, a new recording — scores against the same yardstick.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from forcevision.evaluation.metrics import inverse_bin_weights

__all__ = ["TargetStatistics"]


@dataclass(frozen=True)
class TargetStatistics:
    """Statistics of the training targets (newtons); the defaults leave forces unnormalised."""

    mean: float = 0.0
    std: float = 1.0
    median: float | None = None
    max_abs_force: float = 1.0  # the percent-of-max divisor and the per-bin range
    bin_width: float = 20.0
    bin_weights: tuple[float, ...] | None = None  # loss_weighting=inverse_bin only
    #: model.target=xyz only: the normalisation (mean, std) of the x and y training forces, in that order
    tangential_mean: tuple[float, ...] | None = None
    tangential_std: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.max_abs_force) or self.max_abs_force <= 0:
            raise ValueError(
                f"targets.max_abs_force must be a positive number of newtons, got {self.max_abs_force}"
            )
        for key in ("bin_weights", "tangential_mean", "tangential_std"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, tuple(float(w) for w in getattr(self, key)))

    @classmethod
    def of(
        cls,
        forces: np.ndarray,
        bin_width: float,
        normalise: bool = True,
        inverse_bin: bool = False,
        tangential: np.ndarray | None = None,
    ) -> TargetStatistics:
        """Statistics of the training targets ``forces`` (N); ``tangential`` ``[n, 2]``: their x and y forces
        (model.target=xyz), normalised per axis like z."""
        forces = np.asarray(forces)
        if len(forces) == 0:
            raise ValueError("data.split: the training split has no target frames")
        axes: dict[str, Any] = {}
        if tangential is not None:
            xy = np.asarray(tangential, dtype=np.float64).reshape(len(forces), 2)
            axes = {
                "tangential_mean": tuple(xy.mean(0)) if normalise else (0.0, 0.0),
                "tangential_std": tuple(np.maximum(xy.std(0), 1e-6)) if normalise else (1.0, 1.0),
            }
        return cls(
            mean=float(forces.mean()) if normalise else 0.0,
            std=float(forces.std()) if normalise else 1.0,
            median=float(np.median(forces)),
            max_abs_force=float(np.abs(forces).max()),
            bin_width=float(bin_width),
            bin_weights=tuple(inverse_bin_weights(forces, bin_width)) if inverse_bin else None,
            **axes,
        )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None) -> TargetStatistics:
        """From a plain mapping (a checkpoint's hyper-parameters); an unknown key is an error naming it."""
        values = dict(values or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown key targets.{unknown[0]}; valid keys: {', '.join(sorted(known))}")
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """Plain Python values (lists, floats) for hyper-parameters and metrics.json."""
        out = dataclasses.asdict(self)
        for key in ("bin_weights", "tangential_mean", "tangential_std"):
            out[key] = list(getattr(self, key)) if getattr(self, key) is not None else None
        return out
