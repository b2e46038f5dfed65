"""Training-time image augmentation (forcevision.data.augment): colour jitter and small shifts that keep the
geometry the force depends on, applied to an image slot's training frames only."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from forcevision.data.augment import ImageAugment

JITTER = ImageAugment(brightness=0.3, contrast=0.3, saturation=0.3, shift_px=3)


def _images(seed: int, n: int = 2, channels: int = 3, size: int = 12) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, channels, size, size), dtype=torch.uint8, generator=g)


def test_all_zero_is_the_identity_and_the_output_keeps_shape_and_dtype():
    x = _images(0)
    assert torch.equal(ImageAugment()(x), x) and not ImageAugment().enabled
    out = JITTER(x, torch.Generator().manual_seed(1))
    assert out.shape == x.shape and out.dtype == torch.uint8 and not torch.equal(out, x)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), shift=st.integers(0, 4))
def test_a_frame_equal_to_its_rest_image_stays_equal_after_augmentation(seed, shift):
    """rgb_change: one jitter and one shift for both halves, so no change appears where the scene did not."""
    frame = _images(seed)
    both = torch.cat([frame, frame], dim=1)
    out = ImageAugment(0.3, 0.3, 0.3, shift)(both, torch.Generator().manual_seed(seed))
    assert torch.equal(out[:, :3], out[:, 3:])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), shift=st.integers(1, 4), y=st.integers(5, 10), x=st.integers(5, 10))
def test_a_shift_moves_the_content_by_at_most_shift_px_and_keeps_its_shape(seed, shift, y, x):
    img = torch.zeros(1, 3, 16, 16, dtype=torch.uint8)
    img[0, :, y, x] = 255
    out = ImageAugment(shift_px=shift)(img, torch.Generator().manual_seed(seed))
    ys, xs = torch.nonzero(out[0, 0], as_tuple=True)
    assert len(ys) == 1  # one bright pixel still: moved, not scaled or blurred
    assert abs(int(ys[0]) - y) <= shift and abs(int(xs[0]) - x) <= shift


def test_grey_stays_grey_under_saturation_and_mid_grey_under_contrast():
    grey = torch.full((1, 3, 4, 4), 127, dtype=torch.uint8)
    for aug in (ImageAugment(contrast=0.5), ImageAugment(saturation=0.5)):
        out = aug(grey, torch.Generator().manual_seed(0))
        assert (out.int() - 127).abs().max() <= 1


def test_bad_settings_and_inputs_name_the_key():
    with pytest.raises(ValueError, match=r"finetune.augment.brightness"):
        ImageAugment.from_config({"brightness": 1.5})
    with pytest.raises(ValueError, match=r"finetune.augment.blur: unknown key"):
        ImageAugment.from_config({"blur": 1})
    with pytest.raises(ValueError, match="shift_px"):
        ImageAugment(shift_px=-1)
    with pytest.raises(ValueError, match="uint8 images"):
        JITTER(torch.zeros(1, 4, 8, 8, dtype=torch.uint8))
    assert ImageAugment.from_config(None) == ImageAugment()


def test_fine_tuning_augments_an_image_slots_training_batches_only():
    from forcevision.models.encoders.pointnet import PointNetEncoder
    from forcevision.runner.finetune import FrameRegression

    points = FrameRegression(PointNetEncoder(out_dim=4), 1e-3, 0.0, 0.0, 1.0, JITTER)
    assert points.augment is None  # clouds are never augmented

    class Images(torch.nn.Module):
        input_key, out_dim = "rgb", 1

        def __init__(self) -> None:
            super().__init__()
            self.seen: list[torch.Tensor] = []
            self.w = torch.nn.Parameter(torch.ones(()))

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            self.seen.append(x.clone())
            return x.float().mean(dim=(1, 2, 3))[:, None] * self.w

    encoder = Images()
    module = FrameRegression(encoder, 1e-3, 0.0, 0.0, 1.0, JITTER)
    module.log = lambda *args, **kwargs: None  # no trainer to log to here
    batch = {"rgb": _images(3), "force": torch.zeros(2)}
    torch.manual_seed(0)
    module.training_step(batch, 0)
    module.validation_step(batch, 0)
    assert not torch.equal(encoder.seen[0], batch["rgb"]) and torch.equal(encoder.seen[1], batch["rgb"])
