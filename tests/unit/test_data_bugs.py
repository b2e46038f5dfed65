"""Data-layer bugs of issue 10: every target's window checked, the force column read once, training max."""

from __future__ import annotations

import gc
import tracemalloc

import numpy as np
import pytest

from forcevision.data.clips import ClipDataset
from forcevision.data.datasets import WindowDataset
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.windows import WindowSpec
from forcevision.lit.datamodule import ForceDataModule


def _rec(n: int, name: str = "r", force: np.ndarray | None = None) -> Recording:
    return Recording(
        name=name,
        rgb=np.zeros((n, 2, 2, 3), np.uint8),
        depth=np.zeros((n, 2, 2), np.uint16),
        force=np.zeros((n, 3), np.float32) if force is None else force,
        t=np.arange(n, dtype=np.int64),
        intrinsics=Intrinsics(1.0, 1.0, 0.0, 0.0),
    )


# -- bug 7: a middle target whose window starts before frame 0 -------------------------------------------
def test_window_dataset_checks_every_target_at_construction() -> None:
    lb, la = 7, 0
    recs = [_rec(50, "first"), _rec(50, "short-start")]
    targets = [(0, np.arange(lb, 20)), (1, np.array([lb + 5, 2, lb + 6]))]
    with pytest.raises(ValueError, match=r"recording 'short-start'.*target frame 2\b"):
        WindowDataset(recs, targets, WindowSpec(lb, la))


def test_window_dataset_checks_the_end_of_every_target() -> None:
    recs = [_rec(30, "end")]
    with pytest.raises(ValueError, match=r"recording 'end'.*target frame 28\b"):
        WindowDataset(recs, [(0, np.array([10, 28, 11]))], WindowSpec(2, 3))


def test_clip_dataset_checks_every_target_at_construction() -> None:
    recs = [_rec(50, "clip")]
    with pytest.raises(ValueError, match=r"recording 'clip'.*target frame 2\b"):
        ClipDataset(recs, [(0, np.array([12, 2, 13]))], WindowSpec(7, 0), centres=4, keys=())


# -- bug 6: Recording.target copied the whole force column on every item -----------------------------------
N_LONG = 100_000


def test_recording_target_is_computed_once_and_read_only() -> None:
    rng = np.random.default_rng(0)
    rec = _rec(N_LONG, force=rng.normal(size=(N_LONG, 3)).astype(np.float32))
    a, b = rec.target, rec.target
    assert a is b and np.shares_memory(a, b)
    assert a.dtype == np.float32 and a.shape == (N_LONG,)
    np.testing.assert_array_equal(a, rec.force[:, 2])
    assert not a.flags.writeable
    with pytest.raises(ValueError):
        a[0] = 1.0


def test_recording_target_follows_replaced_forces() -> None:
    rec = _rec(10)
    before = rec.target
    rec.force = np.ones((10, 3), np.float32) * np.array([1, 2, 3], np.float32)
    np.testing.assert_array_equal(rec.target, np.full(10, 3.0, np.float32))
    assert rec.target is not before
    rec.force_axis = 0
    np.testing.assert_array_equal(rec.target, np.full(10, 1.0, np.float32))


def test_recording_target_cache_keeps_clones_and_goes_with_its_recording() -> None:
    from forcevision.data import recording as recording_mod

    rec = _rec(10)
    rec.force[:, 2] = np.arange(10)
    _ = rec.target
    clone = Recording(**{**rec.__dict__, "name": "clone"})  # the cache is not an attribute
    np.testing.assert_array_equal(clone.target, rec.target)
    key = id(rec)
    del rec
    gc.collect()
    assert key not in recording_mod._TARGETS


def _peak_bytes(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_item_access_does_not_copy_the_force_column() -> None:
    """A column copy is 400 kB for 100k frames; reading 20 items must allocate far less than one copy."""
    rng = np.random.default_rng(1)
    rec = _rec(N_LONG, force=rng.normal(size=(N_LONG, 3)).astype(np.float32))
    feats = [{"x": np.zeros((N_LONG, 4), np.float32)}]
    windows = WindowDataset([rec], [(0, np.arange(7, 1000))], WindowSpec(7, 7), features=feats)
    clips = ClipDataset([rec], [(0, np.arange(7, 1000))], WindowSpec(7, 7), centres=4, keys=())
    windows[0], clips[0]  # noqa: B018 - warm up (the cached target column is built here, once)
    column = N_LONG * 4
    assert _peak_bytes(lambda: [windows[i] for i in range(20)]) < column // 4
    assert _peak_bytes(lambda: [clips[i] for i in range(20)]) < column // 4


# -- bug 3: percent-of-max divisor from the training split only --------------------------------------------
def _two_recordings_peak_in_test() -> list[Recording]:
    rng = np.random.default_rng(2)
    recs = []
    for i, n in enumerate((200, 160)):
        force = rng.uniform(-20, 20, size=(n, 3)).astype(np.float32)
        force[:, 2] = rng.uniform(-30, 30, size=n)
        if i == 1:
            force[n - 10, 2] = -500.0  # the largest |force| of all, in the test block (last 20 %)
        recs.append(_rec(n, f"r{i}", force=force))
    return recs


def _dm(recs: list[Recording], **kwargs: object) -> ForceDataModule:
    cfg = {"split": {"method": "blocked", "fractions": [0.7, 0.1, 0.2]}, "batch_size": 4}
    return ForceDataModule(cfg, 7, 7, ["rgb"], recordings=recs, **kwargs)


def test_max_abs_force_comes_from_training_targets_only() -> None:
    recs = _two_recordings_peak_in_test()
    dm = _dm(recs)
    dm.setup()
    train = np.concatenate([recs[r].target[idx] for r, idx in dm.splits["train"]])
    assert dm.max_abs_force == pytest.approx(float(np.abs(train).max()))
    assert dm.max_abs_force < 30.0 < 500.0


def test_max_abs_force_without_training_frames_needs_the_checkpoint_value() -> None:
    recs = _two_recordings_peak_in_test()
    cfg = {"split": "all", "batch_size": 4}
    dm = ForceDataModule(cfg, 7, 7, ["rgb"], recordings=recs)
    with pytest.raises(ValueError, match=r"no training frames.*data\.split=all.*max_abs_force"):
        _ = dm.max_abs_force
    given = ForceDataModule(cfg, 7, 7, ["rgb"], recordings=recs, max_abs_force=42.5)
    assert given.max_abs_force == 42.5
