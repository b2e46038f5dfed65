"""Concatenation fusion: the paper's 4096-d VGG + 512-d PointNet → 4608-d per-frame feature."""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor

from forcevision.models.base import Fusion
from forcevision.registry import FUSIONS

__all__ = ["Concat", "check_features", "check_in_dims"]


def check_in_dims(in_dims: Mapping[str, int], fusion: str) -> dict[str, int]:
    """A copy of ``in_dims`` (order kept) after checking it is non-empty with positive int sizes."""
    if not isinstance(in_dims, Mapping) or not in_dims:
        raise ValueError(
            f"{fusion}: in_dims must be a non-empty mapping slot → feature size, got {in_dims!r}"
        )
    for slot, dim in in_dims.items():
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise ValueError(
                f"{fusion}: feature size of slot '{slot}' must be a positive integer, got {dim!r}"
            )
    return dict(in_dims)


def check_features(features: Mapping[str, Tensor], in_dims: Mapping[str, int], fusion: str) -> list[Tensor]:
    """The feature tensors in ``in_dims`` order, after checking slots, ranks, sizes and ``[B, T]``."""
    missing = [s for s in in_dims if s not in features]
    extra = [s for s in features if s not in in_dims]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing slot(s) {missing}")
        if extra:
            parts.append(f"unexpected slot(s) {extra}")
        raise KeyError(f"{fusion}: {' and '.join(parts)}; expected exactly {list(in_dims)}")
    out = []
    lead: tuple[int, ...] | None = None
    for slot, dim in in_dims.items():
        x = features[slot]
        if x.dim() != 3 or x.shape[-1] != dim:
            raise ValueError(f"{fusion}: slot '{slot}' must be [B, T, {dim}], got shape {tuple(x.shape)}")
        if lead is None:
            lead = tuple(x.shape[:2])
        elif tuple(x.shape[:2]) != lead:
            raise ValueError(
                f"{fusion}: slot '{slot}' has [B, T] = {list(x.shape[:2])}, but the others have {list(lead)}"
            )
        out.append(x)
    return out


@FUSIONS.register("concat")
class Concat(Fusion):
    """Concatenate slot features along the feature axis, in the order of the ``in_dims`` keys.

    The estimator passes ``in_dims`` in config order (``rgb`` before ``points``), so the default
    model's feature is ``[vgg(4096) | pointnet(512)]`` as in the paper. The order of the *features*
    dict at call time does not matter; its keys must equal the ``in_dims`` keys.

    ``slot_dropout`` (modality dropout, ModDrop): while training, each sample's whole window of a slot is
    zeroed with this probability (the standardised features' training mean), never every slot of a sample
    at once, so the head cannot lean on one modality alone; evaluation sees every slot.
    """

    def __init__(self, in_dims: dict[str, int], slot_dropout: float = 0.0) -> None:
        super().__init__()
        self.in_dims = check_in_dims(in_dims, "concat")
        self.out_dim = sum(self.in_dims.values())
        if not 0.0 <= float(slot_dropout) < 1.0:
            raise ValueError(f"concat: slot_dropout must be in [0, 1), got {slot_dropout!r}")
        self.slot_dropout = float(slot_dropout)

    def forward(self, features: dict[str, Tensor]) -> Tensor:
        """``{slot: [B, T, D_slot]} → [B, T, Σ D_slot]``."""
        parts = check_features(features, self.in_dims, "concat")
        if self.training and self.slot_dropout > 0.0 and len(parts) > 1:
            parts = self._drop_slots(parts)
        return torch.cat(parts, dim=-1)

    def _drop_slots(self, parts: list[Tensor]) -> list[Tensor]:
        """Zero whole slots per sample with probability ``slot_dropout``, keeping at least one slot."""
        batch = parts[0].shape[0]
        keep = torch.rand(batch, len(parts), device=parts[0].device) >= self.slot_dropout
        none_kept = ~keep.any(dim=1)
        rescue = torch.randint(len(parts), (batch,), device=parts[0].device)
        keep[none_kept, rescue[none_kept]] = True
        return [x * keep[:, i, None, None].to(x.dtype) for i, x in enumerate(parts)]
