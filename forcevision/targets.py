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

from forcevision.metrics import inverse_bin_weights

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

    def __post_init__(self) -> None:
        if not np.isfinite(self.max_abs_force) or self.max_abs_force <= 0:
            raise ValueError(
                f"targets.max_abs_force must be a positive number of newtons, got {self.max_abs_force}"
            )
        if self.bin_weights is not None:
            object.__setattr__(self, "bin_weights", tuple(float(w) for w in self.bin_weights))

    @classmethod
    def of(
        cls, forces: np.ndarray, bin_width: float, normalise: bool = True, inverse_bin: bool = False
    ) -> TargetStatistics:
        """Statistics of the training targets ``forces`` (N)."""
        forces = np.asarray(forces)
        if len(forces) == 0:
            raise ValueError("data.split: the training split has no target frames")
        return cls(
            mean=float(forces.mean()) if normalise else 0.0,
            std=float(forces.std()) if normalise else 1.0,
            median=float(np.median(forces)),
            max_abs_force=float(np.abs(forces).max()),
            bin_width=float(bin_width),
            bin_weights=tuple(inverse_bin_weights(forces, bin_width)) if inverse_bin else None,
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
        out["bin_weights"] = list(self.bin_weights) if self.bin_weights is not None else None
        return out
