"""Product fusion: the slots' features concatenated, plus every product of two features from different slots.

Some forces are products of what different encoders see: friction and drag are the normal load (from the
indentation) times the sliding direction and speed (from the kinematics), and an oblique press's shear is the
load times the shaft's tilt. A TCN over concatenated features must build each product from ReLUs; here they
are inputs, so a linear layer can read them (``tests/unit/test_fusion_products.py``). For small slots (a few
kinematic or contact features): the width grows as the product of the slot sizes.
"""

from __future__ import annotations

from itertools import combinations

import torch
from torch import Tensor

from forcevision.models.base import Fusion
from forcevision.models.fusion.concat import check_features, check_in_dims
from forcevision.registry import FUSIONS

__all__ = ["Products"]

#: the most product features a fusion may make (a guard against pairing image-sized slots by mistake)
MAX_PRODUCTS = 4096


@FUSIONS.register("products")
class Products(Fusion):
    """``[f_1 | … | f_k | f_i ⊗ f_j for i < j]``: the concatenation, then each cross-slot pair's outer product
    (flattened, slot order as ``in_dims``). ``out_dim = Σ d_i + Σ_{i<j} d_i d_j``."""

    def __init__(self, in_dims: dict[str, int]) -> None:
        super().__init__()
        self.in_dims = check_in_dims(in_dims, "products")
        if len(self.in_dims) < 2:
            raise ValueError(
                f"products: needs at least two encoder slots to multiply, got {list(self.in_dims)}; use concat"
            )
        pairs = sum(a * b for a, b in combinations(self.in_dims.values(), 2))
        if pairs > MAX_PRODUCTS:
            raise ValueError(
                f"products: the slots {dict(self.in_dims)} give {pairs} product features (more than "
                f"{MAX_PRODUCTS}); it is meant for small slots (contact, kinematics): use concat or attention"
            )
        self.out_dim = sum(self.in_dims.values()) + pairs

    def forward(self, features: dict[str, Tensor]) -> Tensor:
        """``{slot: [B, T, D_slot]} → [B, T, out_dim]``."""
        parts = check_features(features, self.in_dims, "products")
        products = [(a[..., :, None] * b[..., None, :]).flatten(-2) for a, b in combinations(parts, 2)]
        return torch.cat([*parts, *products], dim=-1)
