"""The procedural stand-in: deterministic, right shapes, and force cues that a model could learn."""

from __future__ import annotations

import numpy as np
import pytest

from forcevision.synth.standin import FPS, PRESETS, generate_standin, qlv_force


@pytest.fixture(scope="module")
def liver():
    return generate_standin("liver", n_recordings=2, frames=300, seed=0)


def test_determinism_and_seed() -> None:
    a = generate_standin("phantom", n_recordings=1, frames=60, seed=5)[0]
    b = generate_standin("phantom", n_recordings=1, frames=60, seed=5)[0]
    c = generate_standin("phantom", n_recordings=1, frames=60, seed=6)[0]
    for key in ("rgb", "depth", "force", "t", "state"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert not np.array_equal(a.rgb, c.rgb)
    assert not np.array_equal(a.force, c.force)


def test_shapes_dtypes_meta(liver) -> None:
    r = liver[0]
    assert len(liver) == 2 and liver[0].name != liver[1].name
    assert r.rgb.shape == (300, 224, 224, 3) and r.rgb.dtype == np.uint8
    assert r.depth.shape == (300, 151, 151) and r.depth.dtype == np.uint16
    assert r.force.shape == (300, 3) and r.force.dtype == np.float32
    assert r.state.shape == (300, 6) and r.state.dtype == np.float32
    assert r.t.dtype == np.int64 and np.all(np.diff(r.t) > 0)
    assert np.median(np.diff(r.t)) == pytest.approx(1e9 / FPS, rel=0.05)
    assert r.depth.min() > 0 and 700 < np.median(r.depth) < 850  # camera ~0.78 m above the tissue
    assert {"preset", "view", "stiffness", "seed"} <= set(r.meta)
    assert r.meta["preset"] == "liver" and r.meta["view"] == 0
    small = generate_standin("liver", n_recordings=1, frames=20, rgb_size=64, depth_size=32)[0]
    assert small.rgb.shape == (20, 64, 64, 3) and small.depth.shape == (20, 32, 32)


def test_rest_period_and_pressing(liver) -> None:
    for r in liver:
        z = r.target
        n_rest = r.meta["rest_frames"]
        assert n_rest == 75
        bias = r.meta["rest_bias"][2]
        assert abs(z[:n_rest].mean() - bias) < 0.01
        assert z[:n_rest].std() < 0.03
        assert z[n_rest:].min() < bias - 20.0  # pressing is negative-going
        assert z.max() < bias + 0.1


def test_force_ranges_per_preset(liver) -> None:
    lv = min(r.target.min() for r in liver)
    ph = min(r.target.min() for r in generate_standin("phantom", n_recordings=2, frames=300))
    assert -75 < lv < -35 and -120 < ph < -60
    doubled = generate_standin("liver", n_recordings=1, frames=120, force_scale=2.0)[0]
    base = generate_standin("liver", n_recordings=1, frames=120)[0]
    ratio = (doubled.target.min() - doubled.meta["rest_bias"][2]) / (
        base.target.min() - base.meta["rest_bias"][2]
    )
    assert ratio == pytest.approx(2.0, rel=0.02)


def _loop(preset: str) -> tuple[np.ndarray, np.ndarray]:
    """Loading and unloading force at the same indentations for a symmetric triangular press."""
    p = PRESETS[preset]
    ramp = np.linspace(0, 0.01, 31)
    delta = np.concatenate([ramp, ramp[::-1][1:]])
    f = qlv_force(delta, 1 / FPS, p.k, p.g1, p.tau)
    return f[:31], f[30:][::-1]


def test_hysteresis_liver_vs_phantom() -> None:
    load, unload = _loop("liver")
    assert np.all(load[5:-1] > unload[5:-1])  # loading is stiffer than unloading at equal indentation
    lv_area = np.mean(load - unload) / load.max()
    load_p, unload_p = _loop("phantom")
    ph_area = np.mean(load_p - unload_p) / load_p.max()
    assert lv_area > 0.15
    assert 0 <= ph_area < 0.25 * lv_area
    # relaxation at constant indentation (liver) toward the elastic share
    p = PRESETS["liver"]
    hold = qlv_force(np.r_[np.linspace(0, 0.01, 10), np.full(150, 0.01)], 1 / FPS, p.k, p.g1, p.tau)
    assert hold[-1] == pytest.approx((1 - p.g1) * p.k * 0.01**1.5, rel=0.01)
    assert hold[9] > 1.5 * hold[-1]


def test_dimple_deeper_with_larger_force(liver) -> None:
    r = liver[0]
    intr = r.intrinsics
    bias = r.meta["rest_bias"][2]
    press = bias - r.target
    tip = r.state[:, :3].astype(np.float64)
    az = r.meta["shaft_azimuth"]
    # a point on the tissue next to the tip, on the side away from the shaft
    off = (r.meta["tool_radius"] + 0.003) * np.array([-np.cos(az), -np.sin(az)])
    pu = np.rint(intr.fx * (tip[:, 0] + off[0]) / tip[:, 2] + intr.cx).astype(int)
    pv = np.rint(intr.fy * (tip[:, 1] + off[1]) / tip[:, 2] + intr.cy).astype(int)
    n_rest = r.meta["rest_frames"]
    frames = np.flatnonzero((press > 3.0) & (pu >= 0) & (pu < 151) & (pv >= 0) & (pv < 151))
    assert len(frames) > 20
    dimple = []
    for i in frames:
        # undeformed depth at that pixel: the rest frames (no contact), leaving out those where the
        # hovering tool hides the pixel (the tool is nearer the camera than the tissue)
        rest = r.depth[:n_rest, pv[i], pu[i]].astype(float)
        ref = np.median(rest[rest >= rest.max() - 3.0])
        dimple.append(r.depth[i, pv[i], pu[i]] - ref)
    dimple = np.asarray(dimple)
    order = np.argsort(press[frames])
    third = len(order) // 3
    low, high = dimple[order[:third]].mean(), dimple[order[-third:]].mean()
    assert high > low + 2.0  # mm
    assert np.corrcoef(press[frames], dimple)[0, 1] > 0.6
    assert dimple.max() > 5.0


def test_rgb_responds_to_press(liver) -> None:
    r = liver[0]
    press = r.meta["rest_bias"][2] - r.target
    i = int(np.argmax(press))
    tip = r.state[i, :3]
    intr = r.intrinsics
    s = 224 / 151
    cu = int((intr.fx * tip[0] / tip[2] + intr.cx) * s)
    cv = int((intr.fy * tip[1] / tip[2] + intr.cy) * s)
    box = (slice(max(cv - 25, 0), cv + 25), slice(max(cu - 25, 0), cu + 25))
    rest = r.rgb[0][box].astype(float)
    pressed = r.rgb[i][box].astype(float)
    assert np.abs(pressed - rest).mean() > 5.0


def test_unknown_preset() -> None:
    with pytest.raises(ValueError, match="preset"):
        generate_standin("kidney")
