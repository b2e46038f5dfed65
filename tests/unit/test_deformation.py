"""Depth as deformation: a label-free rest depth per recording, depth − rest as an encoder input."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from forcevision.data.deformation import (
    deformation_inputs,
    estimate_rest_depth,
    fit_rest_depths,
    rest_fingerprint,
)
from forcevision.data.recording import Intrinsics, Recording
from forcevision.registry import ENCODERS


def recording(depth: np.ndarray, name: str = "r") -> Recording:
    n = len(depth)
    return Recording(
        name=name,
        rgb=np.zeros((n, 4, 4, 3), np.uint8),
        depth=depth,
        force=np.zeros((n, 3), np.float32),
        t=np.arange(n, dtype=np.int64),
        intrinsics=Intrinsics(500.0, 500.0, 2.0, 2.0),
    )


@settings(max_examples=30, deadline=None)
@given(
    surface=st.integers(400, 1200),
    dimple=st.integers(1, 40),
    tool=st.integers(1, 300),
    n=st.integers(5, 30),
    seed=st.integers(0, 1000),
)
def test_rest_depth_is_the_surface_when_tools_and_dimples_are_a_minority(surface, dimple, tool, n, seed):
    """Each pixel is pushed in (dimple) or covered (tool) in under half the frames → rest = surface."""
    rng = np.random.default_rng(seed)
    depth = np.full((n, 6, 7), surface, np.uint16)
    k = (n - 1) // 2  # strictly fewer than half of the frames are disturbed at any pixel
    for y in range(6):
        for x in range(7):
            frames = rng.choice(n, size=k, replace=False)
            half = len(frames) // 2
            depth[frames[:half], y, x] = surface + dimple
            depth[frames[half:], y, x] = surface - tool
    np.testing.assert_array_equal(estimate_rest_depth(depth), surface)


def test_rest_depth_ignores_invalid_samples_and_marks_never_valid_pixels_invalid():
    depth = np.array([[[0, 700]], [[650, 0]], [[652, 0]]], np.uint16)  # [3, 1, 2]
    rest = estimate_rest_depth(depth)
    assert rest.dtype == np.uint16
    assert rest.tolist() == [[651, 700]]
    assert estimate_rest_depth(np.zeros((3, 2, 2), np.uint16)).tolist() == [[0, 0], [0, 0]]


def test_rest_depth_uses_only_the_given_frames():
    depth = np.concatenate([np.full((4, 2, 2), 800, np.uint16), np.full((4, 2, 2), 600, np.uint16)])
    assert (estimate_rest_depth(depth, np.arange(4)) == 800).all()
    assert (estimate_rest_depth(depth, np.arange(4, 8)) == 600).all()
    with pytest.raises(ValueError, match="no frames"):
        estimate_rest_depth(depth, np.array([], np.int64))


def test_deformation_is_depth_minus_rest_in_metres_with_a_validity_mask():
    depth = np.array([[[800, 800, 0]], [[803, 790, 800]]], np.uint16)
    rec = recording(depth)
    rec.rest_depth = np.array([[800, 800, 800]], np.uint16)
    out = deformation_inputs(rec, np.array([1, 0]))
    assert out.shape == (2, 2, 1, 3) and out.dtype == np.float32
    np.testing.assert_allclose(out[0, 0, 0], [0.003, -0.010, 0.0], atol=1e-7)  # pushed in > 0, tool < 0
    np.testing.assert_array_equal(out[1, 1, 0], [1, 1, 0])  # invalid depth → masked, reads 0
    assert out[1, 0, 0, 2] == 0


def test_deformation_without_a_rest_depth_names_the_recording():
    with pytest.raises(ValueError, match="recording 'liver-7' has no rest depth"):
        deformation_inputs(recording(np.ones((2, 2, 2), np.uint16), name="liver-7"), np.array([0]))


def test_fit_rest_depths_reads_the_training_frames_or_else_all_frames():
    a = recording(np.concatenate([np.full((5, 2, 2), 900, np.uint16), np.full((5, 2, 2), 500, np.uint16)]))
    b = recording(np.full((4, 2, 2), 700, np.uint16), name="held-out")
    sources = fit_rest_depths([a, b], {0: np.arange(5)})
    assert sources == {"r": "train", "held-out": "all"}
    assert (a.rest_depth == 900).all() and (b.rest_depth == 700).all()


def test_data_module_fits_the_rest_depth_on_training_frames_only(compose):
    """Changing the test frames' depth leaves the rest depth (and so every training input) unchanged."""
    from forcevision.lit.datamodule import ForceDataModule
    from forcevision.runner.assemble import assemble

    cfg = compose(["experiment=explore/deformation_tcn_liver", "debug=fast", "train_mode=end_to_end"])
    dm = assemble(cfg).datamodule
    assert dm.rest_sources and set(dm.rest_sources.values()) == {"train"}
    rec = dm.recordings[0]
    before = rec.rest_depth.copy()
    test_frames = dm.frames_needed(("test",))[0]
    train_frames = dm.training_frames()[0]
    only_test = np.setdiff1d(test_frames, train_frames)
    assert len(only_test) > 0
    changed = rec.depth.copy()
    changed[only_test] = 1  # nonsense depth on frames that only test windows read
    clone = Recording(**{**rec.__dict__, "depth": changed, "rest_depth": None})
    dm2 = ForceDataModule(dm.cfg, dm.spec.lookbehind, dm.spec.lookahead, dm.keys, recordings=[clone])
    dm2.setup()
    np.testing.assert_array_equal(clone.rest_depth, before)


def test_depth_cnn_reads_deformation_when_asked():
    enc = ENCODERS.build(
        {"name": "depth_cnn", "input": "deformation", "pool": "max", "out_dim": 16}, config_key="x"
    )
    assert enc.input_key == "deformation"
    assert ENCODERS.build({"name": "depth_cnn"}, config_key="x").input_key == "depth"
    x = torch.zeros(3, 2, 40, 40)
    x[:, 1] = 1
    assert enc.eval()(x).shape == (3, 16)
    with pytest.raises(ValueError, match=r"expected deformation \[N, 2, h, w\]"):
        enc(torch.zeros(3, 1, 40, 40))
    with pytest.raises(Exception, match="unknown input 'rgb'"):
        ENCODERS.build({"name": "depth_cnn", "input": "rgb"}, config_key="x")


def test_points_carry_their_displacement_from_the_rest_depth():
    from forcevision.data.geometry import depth_frames_to_points

    rng = np.random.default_rng(0)
    depth = rng.integers(600, 900, size=(3, 20, 20)).astype(np.uint16)
    depth[0, 0, :5] = 0  # invalid pixels are never sampled
    rest = np.full((20, 20), 750, np.uint16)
    rest[5] = 0  # an invalid rest row: displacement 0 there
    k = Intrinsics(300.0, 300.0, 10.0, 10.0)
    plain = depth_frames_to_points(depth, 0.001, k, n_points=64)
    with_disp = depth_frames_to_points(depth, 0.001, k, n_points=64, rest_depth_raw=rest)
    assert plain.shape == (3, 64, 3) and with_disp.shape == (3, 64, 4)
    np.testing.assert_array_equal(with_disp[..., :3], plain)  # same points, same normalisation
    # back out each sampled point's depth (z) to check its displacement channel, in cm
    z_m = with_disp[..., 2] * 0.40638 + 0.775189828051  # the reference normalisation undone
    assert np.all(np.abs(with_disp[..., 3]) <= (900 - 600) / 10 + 1e-3)
    expected = (np.round(z_m * 1000) - 750) / 10.0
    valid_rest = with_disp[..., 3] != 0
    np.testing.assert_allclose(with_disp[..., 3][valid_rest], expected[valid_rest], atol=1e-3)


def test_pointnet_with_displacement_reads_four_channels_and_the_data_follow(compose):
    from forcevision.runner.assemble import assemble

    enc = ENCODERS.build({"name": "pointnet", "displacement": True, "out_dim": 32}, config_key="x")
    assert enc.in_channels == 4 and enc.eval()(torch.randn(2, 128, 4)).shape == (2, 32)
    with pytest.raises(ValueError, match=r"expected points \[N, P, 4\] \(x, y, z, displacement\)"):
        enc(torch.randn(2, 128, 3))
    cfg = compose(
        ["model=pc_tcn", "debug=fast", "model/encoder@model.encoders.points=pointnet_displacement"]
    )
    parts = assemble(cfg)
    module, dm = parts.module, parts.datamodule
    assert (
        dm.points.displacement and module.provenance["points"]["displacement"] is True
    )  # derived, not written
    assert set(dm.rest_sources.values()) == {"train"}
    batch = dm.dataset("train")[0]
    assert batch["features"]["points"].shape[-1] == module.estimator.out_dims["points"]


def test_an_rgb_only_recording_gets_its_rest_image_and_no_rest_depth():
    """video_csv stores hold no depth (frames of size 0): an rgb_change model fits the rest image and no rest
    depth, instead of failing (found by tests/slow/test_layout_round_trip.py); its cache key still reads."""
    n = 12
    rgb = np.full((n, 4, 4, 3), 100, np.uint8)
    rgb[8:] = 200  # a press changes the last frames
    rec = Recording(
        name="rgb-only",
        t=np.arange(n, dtype=np.int64),
        rgb=rgb,
        depth=np.zeros((n, 0, 0), np.uint16),
        force=np.zeros((n, 3)),
        intrinsics=Intrinsics(1.0, 1.0, 0.0, 0.0),
    )
    sources = fit_rest_depths([rec], {0: np.arange(8)}, images=True)
    assert sources == {"rgb-only": "train"}
    assert rec.rest_depth is None
    assert (rec.rest_rgb == 100).all()  # the median of the training frames only
    assert rest_fingerprint(rec) and rest_fingerprint(rec) != rest_fingerprint(replace(rec, rest_rgb=rgb[-1]))
