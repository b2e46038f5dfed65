"""Physics of the synthetic benchmark: bias at rest, monotone loading, hysteresis, and the visible dimple."""

from __future__ import annotations

import numpy as np
import pytest

from forcevision.synth.generate import _Scene
from forcevision.synth.physics import (
    bonded_correction,
    hertz_force,
    hertz_surface_displacement,
    hertz_surface_slope,
    prony_relaxation,
    qlv_response,
    sensor_reading,
)
from forcevision.synth.presets import PRESETS, TOOLS, get_preset

DT = 1 / 30
R = TOOLS["probe"].tip_radius


def _force(preset: str, delta: np.ndarray, elastic: bool = False) -> np.ndarray:
    p = PRESETS[preset]
    fe = hertz_force(delta, R, p.youngs, p.poisson, p.thickness)
    return qlv_response(fe, DT, () if elastic else p.prony_g, () if elastic else p.prony_tau)


def loop_area(preset: str, elastic: bool = False) -> float:
    """Area (N*mm) of the force-indentation loop of a 1 s press to 8 mm and a 1 s release."""
    ramp = np.linspace(0.0, 0.008, 31)
    delta = np.concatenate([ramp, ramp[::-1][1:]])
    f = _force(preset, delta, elastic)
    load, unload = f[:31], f[30:]
    return float(np.trapezoid(load, ramp) - np.trapezoid(unload[::-1], ramp)) * 1000


def test_no_contact_reads_the_bias() -> None:
    delta = -np.linspace(0.001, 0.02, 50)  # hovering above the surface
    for preset in PRESETS:
        f = _force(preset, delta)
        assert np.all(f == 0)
        z = sensor_reading(f, bias=1.9625, rng=None)
        assert np.all(z == pytest.approx(1.9625))


def test_slow_ramp_is_monotone_in_indentation() -> None:
    delta = np.linspace(0.0, 0.012, 600)  # 20 s ramp
    for preset in PRESETS:
        f = _force(preset, delta)
        assert np.all(np.diff(f) >= 0) and f[-1] > 10


def test_hysteresis_liver_vs_elastic() -> None:
    liver, elastic = loop_area("liver"), loop_area("liver", elastic=True)
    assert liver > 50.0  # N*mm
    assert abs(elastic) < 1e-9 * liver
    assert loop_area("phantom") < 0.2 * liver  # nearly elastic


def test_relaxation_and_hertz_limits() -> None:
    p = PRESETS["liver"]
    hold = np.r_[np.linspace(0, 0.008, 6), np.full(600, 0.008)]
    f = _force("liver", hold)
    fe = hertz_force(0.008, R, p.youngs, p.poisson, p.thickness)
    assert f[5] > 0.8 * fe and f[-1] == pytest.approx((1 - sum(p.prony_g)) * fe, rel=0.01)
    assert prony_relaxation(np.array([0.0]), p.prony_g, p.prony_tau)[0] == pytest.approx(1.0)
    # thin layers are stiffer; the correction vanishes for a thick layer
    assert (
        bonded_correction(np.array([0.0]), 0.49)[0] == 1.0
        and bonded_correction(np.array([0.5]), 0.49)[0] > 1.5
    )
    # Hertz's 3/2 power, and the calibration: f_max at depth_max with the reference tool
    f1, f2 = hertz_force(np.array([0.001, 0.004]), R, 1e5, 0.49)
    assert f2 / f1 == pytest.approx(8.0)
    assert hertz_force(p.depth_max, R, p.youngs, p.poisson, p.thickness) == pytest.approx(p.f_max)
    assert get_preset("liver", 2.0).youngs == pytest.approx(2 * p.youngs)


def test_surface_displacement_field() -> None:
    delta, a = 0.006, np.sqrt(R * 0.006)
    r = np.linspace(0, 6 * a, 2001)
    w = hertz_surface_displacement(r, delta, R)
    assert w[0] == pytest.approx(delta)
    assert hertz_surface_displacement(np.array([a]), delta, R)[0] == pytest.approx(delta / 2, rel=1e-3)
    assert np.all(np.diff(w) <= 1e-12)  # decreasing, continuous at r = a
    slope = hertz_surface_slope(r, delta, R, taper=0.015)
    wt = hertz_surface_displacement(r, delta, R, taper=0.015)
    smooth = np.abs(r - a) > 3 * (r[1] - r[0])  # the slope is continuous at r = a, its derivative is not
    smooth[[0, -1]] = False
    np.testing.assert_allclose(slope[smooth], np.gradient(wt, r)[smooth], atol=2e-3)
    assert slope[np.searchsorted(r, a) - 1] == pytest.approx(-delta / a, rel=2e-3)


@pytest.mark.parametrize("preset", ["liver", "phantom"])
def test_depth_dimple_equals_indentation(preset: str) -> None:
    scene = _Scene(np.random.default_rng(3), PRESETS[preset], 0, 64, 151)
    cam = scene.cam_d
    xy = np.array([0.004, -0.006])
    for delta in (0.002, 0.0055, 0.009):
        contact = [(xy, 0.0, R, 0.015)], [(xy, delta, R, 0.015)]
        _, depth = scene.render(contact, [[], []], sensor=None)
        p = scene.pose.to_camera(np.array([*xy, scene.surface_height(xy[None])[0]]))
        u, v = (int(round(c)) for c in cam.project(p))
        dimple_mm = float(depth[1, v, u]) - float(depth[0, v, u])
        assert abs(dimple_mm - delta * 1000) <= 1.0
