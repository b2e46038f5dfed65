"""The example plugin's encoder: shape, and a property (a uniform image has zero std)."""

import fv_colour_stats  # noqa: F401  (registers the encoder)
import torch

from forcevision.registry import ENCODERS


def test_colour_stats_shape_and_uniform_image():
    enc = ENCODERS.build({"name": "colour_stats", "grid": 2}, config_key="model.encoders.rgb")
    x = torch.full((3, 3, 32, 32), 128, dtype=torch.uint8)
    out = enc(x)
    assert out.shape == (3, enc.out_dim) == (3, 24)
    assert torch.allclose(out[:, 12:], torch.zeros(3, 12), atol=1e-3)
    assert torch.allclose(out[:, :12], torch.full((3, 12), 128 / 255), atol=1e-6)
