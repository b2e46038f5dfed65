"""The products fusion: concatenation plus cross-slot products, so a linear layer can read a load × direction."""

from __future__ import annotations

import pytest
import torch

from forcevision.models.fusion.products import Products


def test_products_are_the_concatenation_then_each_cross_slot_outer_product():
    fusion = Products({"a": 2, "b": 3})
    assert fusion.out_dim == 2 + 3 + 6
    a = torch.tensor([[[1.0, 2.0]]])
    b = torch.tensor([[[3.0, 4.0, 5.0]]])
    out = fusion({"b": b, "a": a})  # the dict's order does not matter; in_dims' order does
    assert out.tolist() == [[[1.0, 2.0, 3.0, 4.0, 5.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0]]]


def test_a_linear_layer_on_products_fits_a_load_times_direction_exactly():
    """Friction-like target y = load · direction: linear in the products, not in the concatenation."""
    torch.manual_seed(0)
    load, direction = torch.rand(512, 1, 1) * 50, torch.randn(512, 1, 1)
    y = (load * direction).reshape(-1)
    fused = Products({"load": 1, "direction": 1})({"load": load, "direction": direction}).reshape(512, -1)
    for features, fits in ((fused, True), (fused[:, :2], False)):
        design = torch.cat([features, torch.ones(512, 1)], dim=1)
        w = torch.linalg.lstsq(design, y[:, None]).solution
        residual = float((design @ w - y[:, None]).abs().mean())
        assert (residual < 1e-3) is fits


def test_products_refuse_one_slot_and_image_sized_slots():
    with pytest.raises(ValueError, match="at least two encoder slots"):
        Products({"a": 4})
    with pytest.raises(ValueError, match="meant for small slots"):
        Products({"rgb": 1280, "points": 512})
