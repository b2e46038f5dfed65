"""Tool indentation from the rest depth, the kinematics and the hand-eye calibration."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from forcevision.data.contact import ANNULUS, SURFACE_BAND, indentation_inputs, surface_height
from forcevision.data.deformation import fit_rest_depths
from forcevision.data.recording import Intrinsics, Recording
from forcevision.registry import ENCODERS

K = Intrinsics(300.0, 300.0, 40.0, 40.0)


def plane_recording(height: float, tilt: float, tips: np.ndarray, size: int = 81) -> Recording:
    """A camera over a plane at robot height ``height``, its axes tilted by ``tilt`` rad about x."""
    c, s = np.cos(tilt), np.sin(tilt)
    axes = np.array([[1.0, 0.0, 0.0], [0.0, -c, -s], [0.0, s, -c]])  # rows: robot x, y, z in camera coords
    origin = np.array([0.0, 0.0, 0.8])
    u, v = np.meshgrid(np.arange(size), np.arange(size))
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, float)], -1)
    # robot height of t·ray is ((t·ray − origin) @ axesᵀ)_z = height → t
    t = (height + (origin @ axes.T)[2]) / (rays @ axes.T)[..., 2]
    depth_mm = np.round(t * rays[..., 2] * 1000).astype(np.uint16)
    n = len(tips)
    return Recording(
        name="plane",
        rgb=np.zeros((n, 4, 4, 3), np.uint8),
        depth=np.repeat(depth_mm[None], n, axis=0),
        force=np.zeros((n, 3), np.float32),
        t=np.arange(n, dtype=np.int64),
        intrinsics=K,
        state=np.concatenate([tips, np.zeros_like(tips)], axis=1).astype(np.float32),
        meta={
            "camera_from_specimen": {"origin": origin.tolist(), "axes": axes.tolist()},
            "state_fields": ["x0", "y0", "z0", "vx0", "vy0", "vz0"],
        },
    )


@settings(max_examples=25, deadline=None)
@given(
    height=st.floats(0.0, 0.05),
    tilt=st.floats(-0.4, 0.4),
    x=st.floats(-0.02, 0.02),
    y=st.floats(-0.02, 0.02),
    above=st.floats(-0.015, 0.03),
)
def test_indentation_of_a_tip_over_a_plane_is_its_depth_below_the_plane(height, tilt, x, y, above):
    tips = np.array([[x, y, height - above]], np.float32)  # `above` < 0: the tip is above the plane
    rec = plane_recording(height, tilt, tips)
    fit_rest_depths([rec], {0: np.arange(len(rec))})
    got = indentation_inputs(rec, np.array([0]))
    assert got.shape == (1, 1)
    # depth is quantised to 1 mm along the ray; the plane's height therefore to about a millimetre
    assert got[0, 0] == pytest.approx(above, abs=1.5e-3)


@settings(max_examples=50, deadline=None)
@given(
    tissue=st.floats(-0.05, 0.05),
    spread=st.floats(0.0, 0.008),
    tool_share=st.floats(0.0, 0.65),
    seed=st.integers(0, 2**16),
)
def test_surface_height_is_the_tissue_under_a_tool_baked_into_the_rest_depth(
    tissue, spread, tool_share, seed
):
    rng = np.random.default_rng(seed)
    n = 300
    n_tool = int(round(tool_share * n))
    ring = tissue + rng.uniform(-spread / 2, spread / 2, n - n_tool)  # a tilted or curved tissue ring
    tool = tissue + rng.uniform(0.015, 0.09, n_tool)  # a hovering tool's shaft, 15-90 mm above it
    heights = rng.permutation(np.concatenate([ring, tool]))
    assert surface_height(heights) == pytest.approx(np.median(ring), abs=1e-3)
    if n_tool == 0:  # a clean ring: its plain median, to the bit
        assert surface_height(heights) == np.median(heights)


def test_surface_height_errors_and_its_band():
    with pytest.raises(ValueError, match="no heights"):
        surface_height(np.array([]))
    h = np.array([0.0, 0.001, 0.002, 0.05, 0.06])
    assert surface_height(h) == pytest.approx(0.001)  # the tissue band, not the median 0.002
    assert surface_height(h, band=1.0) == np.median(h)
    # the feature-cache key covers how the input was measured, so old features are never reused
    enc = ENCODERS.build({"name": "indentation"}, config_key="x")
    assert enc.input_spec["band_m"] == SURFACE_BAND and enc.input_spec["surface"] == "densest_band"


def test_a_tool_hovering_over_the_spot_in_most_training_frames_does_not_fake_an_indentation():
    """The per-pixel median rest depth holds the tool where it hovered in most frames; the ring's tissue band
    still gives the surface (a plain median over the ring reads the tool's shaft as the surface)."""
    height, above = 0.02, 0.004  # the tip 4 mm into the plane
    rec = plane_recording(height, 0.0, np.tile([[0.0, 0.0, height - above]], (10, 1)).astype(np.float32))
    # an inclined shaft over the image's right side (60 % of the ring), rising 15 mm above the tissue at the
    # tip's column and 8 mm more per pixel (2.6 mm) away from it, in 8 of the 10 frames
    columns = np.arange(39, rec.depth.shape[2])
    shaft_height = height + 0.015 + 0.008 * (columns - 39)
    shaft_mm = np.round((0.8 - shaft_height) * 1000).astype(np.uint16)  # nearer the camera than the tissue
    rec.depth[:8, :, 39:] = shaft_mm
    fit_rest_depths([rec], {0: np.arange(len(rec))})
    assert (rec.rest_depth[:, 39:] == shaft_mm).all()  # the tool is baked into the rest depth
    got = indentation_inputs(rec, np.array([0]))[0, 0]
    assert got == pytest.approx(above, abs=1.5e-3)
    # what the plain median over the ring read
    surface = rec._rest_surface
    d2 = (surface.xy**2).sum(1)
    ring = (d2 >= ANNULUS[0] ** 2) & (d2 <= ANNULUS[1] ** 2)
    assert np.median(surface.height[ring]) - (height - above) > above + 0.01


def test_indentation_is_positive_exactly_in_contact_on_the_synthetic_benchmark():
    from forcevision.synth.generate import generate_recordings

    rec = generate_recordings("liver", n_recordings=2, frames=240, seed=3, rgb_size=32)[1]
    fit_rest_depths([rec], {0: np.arange(len(rec))})
    delta = indentation_inputs(rec, np.arange(len(rec)))[:, 0]
    rest = np.median(rec.target[: int(rec.meta["rest_frames"])])
    contact = np.abs(rec.target - rest) > 1.0  # newtons above the sensor's rest level
    assert contact.any() and (~contact).any()
    agree = np.mean((delta > 0) == contact)
    assert agree > 0.9, agree
    # deeper → more force, within contact (rank correlation over the contact frames)
    ranks = lambda a: np.argsort(np.argsort(a))  # noqa: E731
    assert np.corrcoef(ranks(delta[contact]), ranks(-rec.target[contact]))[0, 1] > 0.6


def test_indentation_needs_calibration_state_and_rest_depth():
    rec = plane_recording(0.02, 0.0, np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match="recording 'plane' has no rest depth"):
        indentation_inputs(rec, np.array([0]))
    fit_rest_depths([rec], {0: np.arange(2)})
    rec.meta = {}
    rec._rest_surface = None
    with pytest.raises(ValueError, match="meta.camera_from_specimen"):
        indentation_inputs(rec, np.array([0]))
    rec.state = None
    with pytest.raises(ValueError, match="no robot state"):
        indentation_inputs(rec, np.array([0]))


def test_indentation_encoder_gives_hertz_like_features():
    enc = ENCODERS.build({"name": "indentation"}, config_key="x")
    out = enc(torch.tensor([[-0.002], [0.004]]))
    assert enc.out_dim == 3 and out.shape == (2, 3)
    torch.testing.assert_close(out, torch.tensor([[-2.0, 0.0, 0.0], [4.0, 4.0, 8.0]]))
    with pytest.raises(ValueError, match=r"expected \[N, 1\]"):
        enc(torch.zeros(2, 2))
