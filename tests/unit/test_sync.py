"""Frame ↔ force synchronisation on hand-made stamps: nearest, linear, drops, stamp errors, re-bias."""

from __future__ import annotations

import numpy as np
import pytest

from forcevision.data.sync import SyncError, synchronise

MS = 1_000_000


def forces(n: int) -> np.ndarray:
    return np.stack([np.arange(n), 10 * np.arange(n), 100 * np.arange(n)], axis=1).astype(np.float32)


def test_nearest_within_tolerance_and_drops() -> None:
    frames = np.array([0, 33, 66, 100, 200], dtype=np.int64) * MS
    st = np.array([2, 30, 70, 115], dtype=np.int64) * MS  # 100 → 115 is 15 ms; 200 has nothing
    res = synchronise(frames, st, forces(4), method="nearest", tolerance_ms=10)
    assert res.indices.tolist() == [0, 1, 2]
    np.testing.assert_array_equal(res.force[:, 0], [0, 1, 2])
    r = res.report
    assert (r.frames_in, r.frames_kept, r.dropped_no_force) == (5, 3, 2)
    assert r.error_ms_max == pytest.approx(4.0) and r.error_ms_p50 == pytest.approx(3.0)
    assert res.force.dtype == np.float32


def test_nearest_tie_takes_earlier() -> None:
    res = synchronise(np.array([5 * MS]), np.array([0, 10 * MS]), forces(2), tolerance_ms=10)
    assert res.force[0, 0] == 0


def test_linear_interpolates_inside_range_only() -> None:
    st = np.array([0, 20, 40, 100], dtype=np.int64) * MS
    frames = np.array([-5, 0, 5, 30, 70, 100, 120], dtype=np.int64) * MS
    res = synchronise(frames, st, forces(4), method="linear", tolerance_ms=10)
    # -5 outside; 0 exact; 5 → 0.25; 30 → 1.5; 70 neighbours 30 ms away (> 2×10) dropped; 100 exact; 120 outside
    assert res.indices.tolist() == [1, 2, 3, 5]
    np.testing.assert_allclose(res.force[:, 0], [0, 0.25, 1.5, 3])
    np.testing.assert_allclose(res.force[:, 2], [0, 25, 150, 300])
    assert res.report.dropped_no_force == 3
    assert res.report.error_ms_max == pytest.approx(10.0)


def test_duplicate_and_non_monotonic_force_stamps() -> None:
    frames = np.array([0, 10, 20], dtype=np.int64) * MS
    st = np.array([0, 10, 10, 20], dtype=np.int64) * MS
    with pytest.raises(SyncError, match=r"duplicate force stamp at force.csv line 4"):
        synchronise(frames, st, forces(4), force_label="force.csv", force_lines=[2, 3, 4, 5])
    res = synchronise(frames, st, forces(4), on_error="skip")
    assert res.report.duplicates == 1 and res.force[:, 0].tolist() == [0, 1, 3]
    st = np.array([0, 20, 10], dtype=np.int64) * MS
    with pytest.raises(SyncError, match=r"non-monotonic force stamp at force index 2"):
        synchronise(frames, st, forces(3))
    res = synchronise(frames, st, forces(3), on_error="skip")
    assert res.report.non_monotonic == 1 and res.force[:, 0].tolist() == [0, 2, 1]


def test_bad_frame_stamps() -> None:
    st = np.arange(5, dtype=np.int64) * 10 * MS
    frames = np.array([0, 10, 10, 5, 30], dtype=np.int64) * MS
    with pytest.raises(SyncError, match=r"duplicate frame stamp at frames.csv line 4"):
        synchronise(frames, st, forces(5), frame_label="frames.csv", frame_lines=[2, 3, 4, 5, 6])
    res = synchronise(frames, st, forces(5), on_error="skip")
    assert res.indices.tolist() == [0, 1, 4]
    r = res.report
    assert (r.duplicates, r.non_monotonic, r.dropped_bad_stamp, r.frames_kept) == (1, 1, 2, 3)


def test_rebias() -> None:
    st = np.arange(6, dtype=np.int64) * 10 * MS
    f = forces(6) + np.float32(5)
    res = synchronise(st, st, f, rebias={"rest_frames": 2})
    np.testing.assert_allclose(res.force[0], [-0.5, -5, -50])
    assert res.report.rebias == pytest.approx([5.5, 10, 55])
    res = synchronise(st, st, f, rebias={"value": [5, 5, 5]})
    np.testing.assert_allclose(res.force[:, 0], np.arange(6))
    with pytest.raises(ValueError, match="rest_frames=99"):
        synchronise(st, st, f, rebias={"rest_frames": 99})
    with pytest.raises(ValueError, match="exactly one"):
        synchronise(st, st, f, rebias={"rest_frames": 1, "value": [0, 0, 0]})


def test_no_overlap_and_bad_args() -> None:
    with pytest.raises(SyncError, match="no frame has a force sample within 10"):
        synchronise(np.array([0, MS]), np.array([10**12]), forces(1))
    with pytest.raises(ValueError, match="unknown method"):
        synchronise(np.array([0]), np.array([0]), forces(1), method="cubic")
    with pytest.raises(SyncError, match="non-finite force value at force index 1"):
        synchronise(np.array([0]), np.array([0, 1]), np.array([[0, 0, 0], [np.nan, 0, 0]]))
