"""Vision-only instrument tips (data/shaft_tips.py) and the tissue read around them (data/local_deformation.py,
data/view_registration.py): a drawn shaft over a plane, the synthetic benchmark without its state, a deeper
dimple reading deeper, and the refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from forcevision.data.local_deformation import (
    LOCAL_FEATURES,
    frame_view,
    image_change,
    local_measures,
    tissue_mask,
)
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.shaft_tips import locate_shaft_tips, pressing_tool, rest_depth_tissue
from forcevision.data.tool_tip import synthetic_tip_truth
from forcevision.data.view_registration import depth_to_rgb
from forcevision.synth.generate import generate_recordings

SIZE = 96
PLANE_M = 0.7
FOCAL = 580.0
INTRINSICS = Intrinsics(FOCAL, FOCAL, SIZE / 2, SIZE / 2)


def _shaft(
    depth_m: np.ndarray, start: tuple[float, float], tip: tuple[float, float], heights: tuple[float, float]
):
    """Draw a 3-pixel-wide straight shaft from ``start`` to ``tip`` (pixels), its height above the plane
    going linearly from ``heights[0]`` to ``heights[1]`` (metres)."""
    length = float(np.hypot(tip[0] - start[0], tip[1] - start[1]))
    for t in np.linspace(0.0, 1.0, int(4 * length)):
        u = start[0] + t * (tip[0] - start[0])
        v = start[1] + t * (tip[1] - start[1])
        height = heights[0] + t * (heights[1] - heights[0])
        for du in (-1, 0, 1):
            for dv in (-1, 0, 1):
                uu, vv = int(round(u)) + du, int(round(v)) + dv
                if 0 <= uu < SIZE and 0 <= vv < SIZE:
                    depth_m[vv, uu] = min(depth_m[vv, uu], PLANE_M - height)


def _dimple(depth_m: np.ndarray, centre: tuple[float, float], depth: float, sigma_px: float = 6.0) -> None:
    """Push the plane away from the camera by a Gaussian dimple of ``depth`` metres about ``centre``."""
    vs, us = np.mgrid[0:SIZE, 0:SIZE]
    depth_m += depth * np.exp(-((us - centre[0]) ** 2 + (vs - centre[1]) ** 2) / (2 * sigma_px**2))


def _recording(tips: list[tuple[float, float] | None], name: str = "drawn") -> Recording:
    """A recording of a plane and one shaft from the top border to each frame's tip (None: no tool); the
    shaft enters 20 pixels left of the tip's column, so that it moves with the tip (a tool that never leaves
    a pixel is part of the rest surface there)."""
    frames = []
    for tip in tips:
        depth = np.full((SIZE, SIZE), PLANE_M)
        if tip is not None:
            _dimple(depth, tip, 0.003)
            _shaft(depth, (tip[0] - 20.0, 0.0), tip, (0.08, 0.01))
        frames.append(np.round(depth * 1000.0).astype(np.uint16))
    n = len(tips)
    return Recording(
        name=name,
        rgb=np.zeros((n, SIZE, SIZE, 3), np.uint8),
        depth=np.stack(frames),
        force=np.zeros((n, 3), np.float32),
        t=np.arange(n, dtype=np.int64) * 33_000_000,
        intrinsics=INTRINSICS,
    )


def test_a_drawn_shaft_tip_is_found_and_tracked():
    truth = [(40.0 + i, 50.0 + 0.5 * i) for i in range(12)]
    tips = locate_shaft_tips(_recording(truth), n_tools=1)
    err = np.hypot(*(tips.pixels[:, 0] - np.array(truth)).T)
    assert tips.measured.all()
    assert err.max() < 2.0  # pixels; the α-β filter lags a steadily moving tip by less than that
    assert (tips.confidence > 0.8).all()
    assert np.all(tips.height[:, 0] * 1000 < 20.0)  # the shaft's end is near the tissue
    np.testing.assert_allclose(tips.direction[0, 0], np.array([-20.0, -50.0]) / np.hypot(20, 50), atol=0.05)


def test_a_missed_frame_is_coasted_at_lower_confidence():
    truth: list[tuple[float, float] | None] = [(40.0 + i, 55.0) for i in range(10)]
    truth[5] = None  # the tool vanishes for one frame
    tips = locate_shaft_tips(_recording(truth), n_tools=1)
    assert not tips.measured[5, 0] and tips.located[5, 0]
    assert 0 < tips.confidence[5, 0] < tips.confidence[4, 0]
    assert np.hypot(*(tips.pixels[5, 0] - [45.0, 55.0])) < 2.0
    assert tips.frames_located == 10


def test_the_synthetic_tip_is_found_without_state():
    """Vision only: the state and meta are dropped. The end found is the tool's far end, one tip radius
    past the sphere's centre along the shaft, so the error is about the radius (4.5–6 mm here)."""
    (rec,) = generate_recordings(preset="liver", n_recordings=1, frames=100, seed=0, progress=lambda n: None)
    radius_mm = 1000.0 * rec.meta["tool_radius"]
    _, front = synthetic_tip_truth(rec)
    tips = locate_shaft_tips(dataclasses.replace(rec, state=None, meta={}))
    k = rec.intrinsics
    u, v = front[:, 0, 0] / front[:, 0, 2] * k.fx + k.cx, front[:, 0, 1] / front[:, 0, 2] * k.fy + k.cy
    err_mm = np.hypot(tips.pixels[:, 0, 0] - u, tips.pixels[:, 0, 1] - v) * front[:, 0, 2] / k.fx * 1000.0
    assert tips.frames_located == len(rec)
    assert np.percentile(err_mm, 90) < radius_mm + 2.0


def test_the_tissue_rest_keeps_neither_a_hovering_tool_nor_a_long_press():
    depth = np.full((20, 4, 4), 700.0)
    depth[:12, 0, 0] = 650.0  # a tool over this pixel in most frames: the median would hold it
    depth[:4, 1, 1] = 710.0  # pressed in a fifth of the frames: a high quantile would hold the press
    rest = rest_depth_tissue(depth, band=15.0)
    assert rest[0, 0] == 700.0 and rest[1, 1] == 700.0 and rest[2, 2] == 700.0


def test_the_pressing_tool_is_the_lowest_shaft_end():
    truth = [(40.0 + i, 55.0) for i in range(8)]
    rec = _recording(truth)
    depth = rec.depth.astype(np.float64) / 1000.0
    for i, frame in enumerate(depth):  # a second tool from the right border, hovering 4 cm up
        _shaft(frame, (95.0, 25.0 + i), (70.0, 35.0 + i), (0.06, 0.04))
    rec = dataclasses.replace(rec, depth=np.round(depth * 1000.0).astype(np.uint16))
    tips = locate_shaft_tips(rec, n_tools=2)
    assert tips.located.all()
    lowest = pressing_tool(tips)
    assert np.all(np.hypot(*(tips.pixels[np.arange(8), lowest] - np.array(truth)).T) < 2.0)


@pytest.mark.parametrize("seed", range(5))
def test_a_deeper_dimple_reads_deeper(seed):
    """Property: with the tool drawn over it and the plane as the rest, every local measure of
    displacement grows with the dimple's depth, wherever the tip and whatever the dimple's width."""
    rng = np.random.default_rng(seed)
    tip = (float(rng.uniform(35, 60)), float(rng.uniform(40, 60)))
    sigma = float(rng.uniform(4.0, 9.0))
    rest = np.full((SIZE, SIZE), PLANE_M, np.float32)
    readings = []
    for depth_mm in sorted(rng.uniform(0.5, 8.0, size=4)):
        depth = np.full((SIZE, SIZE), PLANE_M)
        _dimple(depth, tip, depth_mm / 1000.0, sigma)
        _shaft(depth, (20.0, 0.0), tip, (0.08, 0.006))
        view = frame_view(depth.astype(np.float32), rest, rest, FOCAL)
        readings.append(dict(zip(LOCAL_FEATURES, local_measures(view, tip), strict=True)))
    for key in ("ring_5_10_mm", "annulus_mm", "p90_mm", "volume_cm3"):
        values = [r[key] for r in readings]
        assert all(b > a for a, b in zip(values, values[1:], strict=False)), (key, values)


def test_the_tool_and_a_tool_held_in_the_rest_are_not_tissue():
    surface = np.full((10, 10), 0.7, np.float32)
    rest = surface.copy()
    rest[0, 0] = 0.65  # the rest depth holds a tool here
    depth = surface.copy()
    depth[5, 5] = 0.66  # the tool now
    depth[9, 9] = 0.0  # invalid
    mask = tissue_mask(depth, rest, surface, grow_px=1)
    assert not mask[0, 0] and not mask[9, 9]
    assert not mask[4:7, 4:7].any()  # the tool and its grown rim
    assert mask[2, 2] and mask.sum() == 100 - 1 - 1 - 9


def test_image_change_reads_the_disc():
    rgb = np.zeros((20, 20, 3), np.uint8)
    rgb[8:12, 8:12] = 90
    assert image_change(rgb, np.zeros_like(rgb), np.array([10.0, 10.0]), 1.5) == pytest.approx(90.0)
    assert image_change(rgb, np.zeros_like(rgb), np.array([2.0, 2.0]), 1.5) == 0.0


def test_depth_to_rgb_from_intrinsics_and_given():
    (rec,) = generate_recordings(preset="liver", n_recordings=1, frames=8, seed=0, progress=lambda n: None)
    fx, _, cx, cy = rec.meta["rgb_intrinsics"]
    k = rec.intrinsics
    to_rgb = depth_to_rgb(rec)
    point = np.array([0.01, -0.02, 0.7])  # the same ray in both images
    uv_depth = point[:2] / point[2] * k.fx + [k.cx, k.cy]
    np.testing.assert_allclose(to_rgb(uv_depth), point[:2] / point[2] * fx + [cx, cy], atol=0.05)
    assert depth_to_rgb(rec, [2.0, 1.0, -1.0])(np.array([1.0, 1.0])).tolist() == [3.0, 1.0]


def test_bad_inputs_name_the_recording():
    rec = _recording([(45.0, 55.0)] * 3, name="bad-one")
    with pytest.raises(ValueError, match="bad-one.*n_tools"):
        locate_shaft_tips(rec, n_tools=0)
    with pytest.raises(ValueError, match="bad-one.*min_height"):
        locate_shaft_tips(rec, min_height=0.3)
    tiny = dataclasses.replace(rec, depth=np.zeros((3, 4, 4), np.uint16))
    with pytest.raises(ValueError, match="bad-one.*8×8"):
        locate_shaft_tips(tiny)
    with pytest.raises(ValueError, match="bad-one.*rgb_intrinsics"):
        depth_to_rgb(rec)
    with pytest.raises(ValueError, match="bad-one.*scale > 0"):
        depth_to_rgb(rec, [0.0, 1.0, 2.0])
