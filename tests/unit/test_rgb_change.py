"""The image slot against the rest state: a label-free rest image per recording, each frame beside it
(``rgb_change``), and the timm encoder that reads their difference, in training, caching and streaming."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from forcevision.data.deformation import (
    estimate_rest_image,
    fit_rest_depths,
    rest_fingerprint,
    rgb_change_inputs,
)
from forcevision.data.features import FeatureCache, uses_rest_depth
from forcevision.data.frames import PointCloudSpec, frame_inputs
from forcevision.data.recording import Recording
from forcevision.inference.backends import FrameConverter, TorchBackend
from forcevision.inference.stream import StreamingPredictor, recording_frame
from forcevision.lit.module import ForceLitModule
from forcevision.registry import ENCODERS
from forcevision.synth.generate import generate_recordings
from tests.conftest import tiny_recording, window_module_forces

pytest.importorskip("timm", reason="timm is a dependency: pip install -e .[dev]")

#: a random-weight Lite0 at 32² (fast); the change path does not depend on the weights
CHANGE = {"name": "efficientnet_lite0", "pretrained": False, "input": "rgb_change", "input_size": 32}


def recording(rgb: np.ndarray) -> Recording:
    """A zero-force recording with these RGB frames."""
    rec = tiny_recording(len(rgb))
    rec.rgb = rgb
    return rec


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(3, 25),
    seed=st.integers(0, 1000),
    tool=st.integers(0, 255),
)
def test_rest_image_is_the_scene_when_tools_cover_each_pixel_a_minority_of_frames(n, seed, tool):
    """A static textured scene with a tool patch moving over it: the per-pixel median is the scene."""
    rng = np.random.default_rng(seed)
    scene = rng.integers(0, 256, (6, 8, 3), dtype=np.uint8)
    rgb = np.repeat(scene[None], n, axis=0)
    k = (n - 1) // 2  # strictly fewer than half of the frames cover any one pixel
    for i in rng.choice(n, size=k, replace=False):
        rgb[i, :3, :4] = tool
    assert np.array_equal(estimate_rest_image(rgb), scene)


def test_rest_image_reads_only_the_frames_it_is_given_and_names_bad_input():
    rgb = np.zeros((10, 2, 2, 3), np.uint8)
    rgb[5:] = 200
    assert (estimate_rest_image(rgb, np.arange(5)) == 0).all()
    assert (estimate_rest_image(rgb, np.arange(5, 10)) == 200).all()
    with pytest.raises(ValueError, match=r"rest image: expected RGB frames \[T, H, W, 3\]"):
        estimate_rest_image(rgb[..., 0])
    with pytest.raises(ValueError, match="no frames"):
        estimate_rest_image(rgb, np.arange(0))


def test_rgb_change_inputs_stack_the_frame_and_the_rest_image():
    rgb = np.random.default_rng(0).integers(0, 256, (4, 5, 6, 3), dtype=np.uint8)
    rec = recording(rgb)
    with pytest.raises(ValueError, match="'r' has no rest image.*rgb_change"):
        rgb_change_inputs(rec, np.arange(2))
    fit_rest_depths([rec], {0: np.arange(3)}, images=True)
    x = rgb_change_inputs(rec, np.array([1, 3]))
    assert x.dtype == np.uint8 and x.shape == (2, 6, 5, 6)
    assert np.array_equal(x[:, :3], rgb[[1, 3]].transpose(0, 3, 1, 2))
    assert np.array_equal(x[0, 3:], rec.rest_rgb.transpose(2, 0, 1))
    assert np.array_equal(
        frame_inputs(rec, np.array([1, 3]), ["rgb_change"], PointCloudSpec())["rgb_change"], x
    )


def test_rest_depths_alone_leave_the_image_and_the_depth_only_fingerprint_as_they_were():
    rec = recording(np.zeros((4, 2, 2, 3), np.uint8))
    fit_rest_depths([rec], {0: np.arange(4)})
    assert rec.rest_rgb is None
    depth_only = rest_fingerprint(rec)
    rec.rest_rgb = np.zeros((2, 2, 3), np.uint8)
    with_image = rest_fingerprint(rec)
    rec.rest_rgb = np.ones((2, 2, 3), np.uint8)
    assert len({depth_only, with_image, rest_fingerprint(rec)}) == 3  # a new rest image is a new cache key
    assert uses_rest_depth("rgb_change", PointCloudSpec()) and not uses_rest_depth("rgb", PointCloudSpec())


def test_the_change_encoder_sees_mid_grey_where_nothing_changed():
    enc = ENCODERS.build(dict(CHANGE), config_key="model.encoders.rgb")
    assert enc.input_key == "rgb_change" and enc.out_dim == 1280
    assert enc.input_spec["input"].startswith("0.5 + (frame − rest image)")
    g = torch.Generator().manual_seed(0)
    frame = torch.randint(0, 256, (2, 3, 32, 32), dtype=torch.uint8, generator=g)
    same = enc.input(torch.cat([frame, frame], 1))
    assert torch.allclose(same, torch.zeros_like(same))  # Lite0's mean = std = 0.5: mid-grey is 0
    brighter = enc.input(torch.cat([(frame.int() + 20).clamp(max=255).byte(), frame], 1))
    changed = frame < 235
    expected = torch.full_like(same, 2 * 20 / 255)
    assert torch.allclose(
        brighter[changed.expand_as(brighter)], expected[changed.expand_as(brighter)], atol=1e-6
    )
    # the difference, not the texture: two scenes with the same change give the same features
    other = torch.randint(0, 236, (2, 3, 32, 32), dtype=torch.uint8, generator=g)
    base = torch.randint(0, 236, (2, 3, 32, 32), dtype=torch.uint8, generator=g)
    enc.eval()
    with torch.no_grad():
        a = enc(torch.cat([other + 20, other], 1))
        b = enc(torch.cat([base + 20, base], 1))
    torch.testing.assert_close(a, b, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match=r"frame and rest image \[N, 6, H, W\] \(rgb_change\)"):
        enc(frame)


def test_the_image_input_is_named_when_it_is_unknown():
    with pytest.raises(ValueError, match="input must be one of rgb, rgb_change, got 'depth'"):
        ENCODERS.build({**CHANGE, "input": "depth"}, config_key="model.encoders.rgb")


def test_the_data_module_fits_the_rest_image_from_the_training_frames_only():
    from forcevision.lit.datamodule import ForceDataModule

    recs = generate_recordings(n_recordings=1, frames=60, rgb_size=32, depth_size=24)
    cfg = {"split": {"method": "blocked", "fractions": [0.5, 0.25, 0.25]}}
    dm = ForceDataModule(cfg, 7, 7, ("rgb_change",), seed=0, recordings=recs)
    dm.setup()
    rec = dm.recordings[0]
    train = dm.training_frames()[0]
    assert train.max() < 40  # the first half (and its windows' context)
    assert np.array_equal(rec.rest_rgb, estimate_rest_image(rec.rgb, train))
    assert dm.rest_sources == {rec.name: "train"}


def test_cached_change_features_are_keyed_by_the_rest_image(tmp_path):
    enc = ENCODERS.build(dict(CHANGE), config_key="model.encoders.rgb")
    cache = FeatureCache(tmp_path)
    key = cache.encoder_key(dict(CHANGE), enc, PointCloudSpec(), "32")
    rec = recording(np.zeros((4, 2, 2, 3), np.uint8))
    fit_rest_depths([rec], {0: np.arange(4)}, images=True)
    first = cache.path(key, rec, uses_rest_depth(enc.input_key, PointCloudSpec()))
    rec.rest_rgb = rec.rest_rgb + 1
    assert cache.path(key, rec, True) != first
    other = ENCODERS.build({k: v for k, v in CHANGE.items() if k != "input"}, config_key="x")
    assert (
        cache.encoder_key({k: v for k, v in CHANGE.items() if k != "input"}, other, PointCloudSpec(), "32")
        != key
    )


def test_a_frame_converter_needs_the_rest_image_and_matches_the_training_inputs():
    rec = generate_recordings(n_recordings=1, frames=20, rgb_size=32, depth_size=24)[0]
    fit_rest_depths([rec], {0: np.arange(20)}, images=True)
    with pytest.raises(ValueError, match=r"rest_rgb: the checkpoint's encoders read \['rgb_change'\]"):
        FrameConverter(["rgb_change"])
    with pytest.raises(ValueError, match=r"rest_rgb: expected uint8 \[H, W, 3\]"):
        FrameConverter(["rgb_change"], rest_rgb=rec.rest_rgb[..., 0])
    converter = FrameConverter(["rgb_change"], rest_rgb=rec.rest_rgb)
    got = converter(recording_frame(rec, 5))["rgb_change"]
    assert torch.equal(got, torch.from_numpy(rgb_change_inputs(rec, np.array([5]))))
    with pytest.raises(ValueError, match=r"frame\['rgb'\]: shape \(16, 16, 3\) differs from rest_rgb's"):
        converter({"rgb": np.zeros((16, 16, 3), np.uint8)})


def test_the_change_slot_streams_like_the_window_module():
    """Frame by frame, with the rest image handed to the predictor, equals the per-window module."""
    torch.set_num_threads(1)
    rec = copy.copy(generate_recordings(n_recordings=1, frames=20, rgb_size=32, depth_size=24)[0])
    fit_rest_depths([rec], {0: np.arange(20)}, images=True)
    torch.manual_seed(0)
    tcn = {"name": "tcn", "window": 15, "proj_dim": 8, "channels": [8, 8], "kernels": [7, 3], "hidden": 8}
    module = ForceLitModule(
        model={"encoders": {"rgb": dict(CHANGE)}, "fusion": {"name": "concat"}, "temporal": tcn},
        targets={"mean": 1.5, "std": 4.0, "max_abs_force": 60.0},
    ).eval()
    backend = TorchBackend(module)
    assert backend.slots == {"rgb": "rgb_change"}
    predictor = StreamingPredictor(backend, rest_rgb=rec.rest_rgb)
    streamed = [predictor.push(recording_frame(rec, i)) for i in range(len(rec))]
    forces = torch.tensor([p.force for p in streamed[14:]])
    windows = window_module_forces(module, rec)
    assert len(forces) == len(windows) == 6
    torch.testing.assert_close(forces, windows, rtol=0, atol=1e-5)
