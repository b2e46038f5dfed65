"""Depth back-projection, normalisation and down-sampling: hand-derived cases and properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forcevision.data import geometry
from forcevision.data.geometry import (
    REFERENCE_CENTRE,
    REFERENCE_SCALE,
    depth_frames_to_points,
    depth_to_points,
    farthest_indices,
    farthest_indices_numpy,
    normalise_points,
    sample_points,
    stride_indices,
)
from forcevision.data.recording import GAO2018_INTRINSICS, Intrinsics

K = Intrinsics(*GAO2018_INTRINSICS)


def test_principal_point_maps_to_optical_axis() -> None:
    intr = Intrinsics(500.0, 400.0, 3.0, 2.0)
    depth = np.full((5, 7), 0.8)
    pts = depth_to_points(depth, intr).reshape(5, 7, 3)
    np.testing.assert_allclose(pts[2, 3], [0.0, 0.0, 0.8], atol=1e-12)
    # one column to the right: X = 1 * Z / fx; one row down: Y = 1 * Z / fy
    np.testing.assert_allclose(pts[2, 4], [0.8 / 500.0, 0.0, 0.8], atol=1e-12)
    np.testing.assert_allclose(pts[3, 3], [0.0, 0.8 / 400.0, 0.8], atol=1e-12)


def test_x_scales_linearly_with_depth() -> None:
    a = depth_to_points(np.full((4, 6), 0.5), K)
    b = depth_to_points(np.full((4, 6), 1.5), K)
    np.testing.assert_allclose(b, 3.0 * a, rtol=1e-12)


def test_matches_per_pixel_loop_and_batches() -> None:
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.6, 1.1, size=(2, 9, 13))
    pts = depth_to_points(depth, K)
    assert pts.shape == (2, 9 * 13, 3)
    for t in range(2):
        for v in range(9):
            for u in range(13):
                z = depth[t, v, u]
                expect = [(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z]
                np.testing.assert_allclose(pts[t, v * 13 + u], expect, atol=1e-6)


def test_stride_indices_reference() -> None:
    idx = stride_indices(22801, 2048)
    assert idx.shape == (2048,)
    assert len(np.unique(idx)) == 2048
    assert np.all(np.diff(idx) > 0)
    assert idx[0] == 0
    assert idx[-1] == (2047 * 22801) // 2048
    assert np.diff(idx).min() == 11 and np.diff(idx).max() == 12


def test_invalid_pixels_never_sampled() -> None:
    rng = np.random.default_rng(2)
    depth = rng.uniform(0.6, 1.0, size=(3, 20, 20))
    depth[0, :10] = 0.0
    depth[1, ::2, ::3] = np.nan
    depth[2, 5:, :] = 0.0  # only 100 valid: fewer than n, so some repeat
    pts = depth_to_points(depth, K)
    for method in ("stride", "random"):
        s = sample_points(pts, 150, method=method, rng=3)
        assert s.shape == (3, 150, 3)
        assert np.isfinite(s).all() and (s[..., 2] > 0).all()
    s = sample_points(pts, 150, method="stride")
    # stride over valid points with repetition is deterministic and covers all 100 valid points of frame 2
    assert len(np.unique(s[2], axis=0)) == 100


def test_random_sampling_is_seeded() -> None:
    pts = depth_to_points(np.random.default_rng(0).uniform(0.5, 1, (30, 30)), K)
    a = sample_points(pts, 64, "random", rng=5)
    b = sample_points(pts, 64, "random", rng=5)
    c = sample_points(pts, 64, "random", rng=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert len(np.unique(a, axis=0)) == 64  # without replacement when enough points


def test_normalisation_modes() -> None:
    pts = depth_to_points(np.full((2, 5, 5), 0.775), K)
    ref = normalise_points(pts, "reference")
    np.testing.assert_allclose(ref, (pts - np.asarray(REFERENCE_CENTRE)) / REFERENCE_SCALE)
    per = normalise_points(pts, "per_frame")
    np.testing.assert_allclose(per.mean(axis=-2), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="centring"):
        normalise_points(pts, "bogus")


def test_per_frame_mean_ignores_invalid_points() -> None:
    depth = np.full((4, 4), 0.7)
    depth[0, 0] = 0.0
    pts = depth_to_points(depth, K)
    per = normalise_points(pts, "per_frame")
    np.testing.assert_allclose(per[1:].mean(axis=0), 0.0, atol=1e-12)


def test_depth_frames_to_points_pipeline() -> None:
    raw = np.full((3, 151, 151), 775, np.uint16)
    raw[1, 0, :] = 0
    out = depth_frames_to_points(raw, 0.001, K)
    assert out.shape == (3, 2048, 3) and out.dtype == np.float32
    assert np.abs(out).max() < 1.0  # the reference normalisation fits the crop in the unit sphere
    expect = (depth_to_points(raw[0] * 0.001, K)[stride_indices(22801, 2048)] - REFERENCE_CENTRE) / 0.40638
    np.testing.assert_allclose(out[0], expect, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(
    u=st.integers(0, 150),
    v=st.integers(0, 150),
    z=st.floats(0.2, 3.0),
    fx=st.floats(100.0, 2000.0),
    fy=st.floats(100.0, 2000.0),
    cx=st.floats(-400.0, 400.0),
    cy=st.floats(-400.0, 400.0),
)
def test_reprojection_returns_pixel(
    u: int, v: int, z: float, fx: float, fy: float, cx: float, cy: float
) -> None:
    intr = Intrinsics(fx, fy, cx, cy)
    depth = np.zeros((151, 151))
    depth[v, u] = z
    p = depth_to_points(depth, intr)[v * 151 + u]
    assert p[0] * fx / p[2] + cx == pytest.approx(u, abs=1e-6)
    assert p[1] * fy / p[2] + cy == pytest.approx(v, abs=1e-6)
    assert p[2] == z


def _min_pairwise(p: np.ndarray) -> float:
    d = np.sqrt(((p[:, None] - p[None]) ** 2).sum(-1))
    return float(d[~np.eye(len(p), dtype=bool)].min())


def _covering_radius(cloud: np.ndarray, sample: np.ndarray) -> float:
    return float(np.sqrt(((cloud[:, None] - sample[None]) ** 2).sum(-1)).min(axis=1).max())


def test_farthest_sampling_spreads_points() -> None:
    # a hand-made cloud: a dense cluster (most points) and a sparse ring around it
    rng = np.random.default_rng(4)
    cluster = rng.normal(0.0, 0.01, size=(900, 3)) + [0.0, 0.0, 1.0]
    angle = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    ring = np.stack([0.3 * np.cos(angle), 0.3 * np.sin(angle), np.ones(100)], axis=1)
    cloud = np.concatenate([cluster, ring])
    far = sample_points(cloud, 64, "farthest")
    stride = sample_points(cloud, 64, "stride")
    assert far.shape == (64, 3) and len(np.unique(far, axis=0)) == 64
    assert np.isin(far, cloud).all(axis=1).all()  # chosen from the cloud
    assert _min_pairwise(far) >= _min_pairwise(stride)
    assert _covering_radius(cloud, far) < _covering_radius(cloud, stride)
    # deterministic, first pick = the start-th valid point
    np.testing.assert_array_equal(far, sample_points(cloud, 64, "farthest"))
    assert any((p == cloud[5]).all() for p in sample_points(cloud, 64, "farthest", start=5))


def test_farthest_never_picks_invalid_points() -> None:
    rng = np.random.default_rng(5)
    depth = rng.uniform(0.6, 1.0, size=(2, 20, 20))
    depth[0, :, :10] = 0.0
    depth[1, ::2, ::2] = np.nan
    depth[0, 0, 0] = 0.0  # the first pixel is invalid: the default start is the first *valid* point
    pts = depth_to_points(depth, K)
    s = sample_points(pts, 150, "farthest")
    assert s.shape == (2, 150, 3) and np.isfinite(s).all() and (s[..., 2] > 0).all()
    assert len(np.unique(s[0], axis=0)) == 150
    few = depth.copy()
    few[1, 5:] = 0.0  # fewer valid points than n: all of them are used, some repeated
    sf = sample_points(depth_to_points(few, K), 150, "farthest")
    n_valid = int(np.count_nonzero(np.isfinite(few[1]) & (few[1] > 0)))
    assert len(np.unique(sf[1], axis=0)) == n_valid and (sf[1, :, 2] > 0).all()
    with pytest.raises(ValueError, match="start 500 out of range"):
        sample_points(pts, 10, "farthest", start=500)
    out = depth_frames_to_points((np.nan_to_num(depth) * 1000).astype(np.uint16), 0.001, K, 64, "farthest")
    assert out.shape == (2, 64, 3) and np.isfinite(out).all()


def test_farthest_backends_agree() -> None:
    cloud = np.random.default_rng(6).uniform(-1, 1, size=(500, 3))  # no ties: exact FPS is unique
    ref = farthest_indices_numpy(cloud, 40, start=3)  # in pick order
    assert ref[0] == 3 and len(np.unique(ref)) == 40
    # each pick is the point farthest from those before it
    for i in range(1, 40):
        d = np.sqrt(((cloud[:, None] - cloud[ref[:i]][None]) ** 2).sum(-1)).min(axis=1)
        assert d[ref[i]] == pytest.approx(d.max())
    np.testing.assert_array_equal(farthest_indices(cloud, 40, start=3), np.sort(ref))
    pytest.importorskip("fpsample")
    np.testing.assert_array_equal(farthest_indices(cloud, 40, start=3, backend="fpsample"), np.sort(ref))


def test_farthest_backend_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    cloud = np.random.default_rng(7).uniform(size=(20, 3))
    with pytest.raises(ValueError, match="backend 'bogus'"):
        farthest_indices(cloud, 5, backend="bogus")
    with pytest.raises(ValueError, match="0 < n <= number of points"):
        farthest_indices(cloud, 21)
    monkeypatch.setattr(geometry, "_fpsample", None)
    with pytest.raises(ImportError, match="pip install fpsample"):
        farthest_indices(cloud, 5, backend="fpsample")
    assert len(sample_points(cloud, 5, "farthest")) == 5  # the default backend needs no package
    with pytest.raises(ValueError, match="expected one of stride, random, farthest"):
        sample_points(cloud, 5, "bogus")
