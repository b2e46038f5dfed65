"""data.split.train_presses: a training block of the last N presses, for a learning curve (issue 28)."""

from __future__ import annotations

import numpy as np
import pytest

from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.splits import keep_last_presses, press_spans, split_recordings
from forcevision.data.windows import WindowSpec


def _force(n: int, presses: list[tuple[int, int]], peak: float = 10.0) -> np.ndarray:
    f = np.zeros((n, 3))
    for a, b in presses:
        f[a : b + 1, 2] = peak
    return f


def test_press_spans_are_the_stretches_above_contact():
    assert press_spans(np.array([0, 5, 5, 0, 0, 4, 0, 9])) == [(1, 2), (5, 5), (7, 7)]
    assert press_spans(np.array([0, 2.9, 3.0, 0])) == []  # strictly above the contact force


def test_the_last_n_presses_are_kept_with_the_rest_frames_between_them():
    force = _force(100, [(10, 19), (30, 39), (50, 59), (70, 79)])
    targets = np.arange(5, 90)
    kept = keep_last_presses(targets, force, 2, 3.0, "rec")
    assert kept[0] == 40 and kept[-1] == 89  # from just after the third-last press to the block's end
    assert press_spans(np.linalg.norm(force[kept], axis=1)) == [(10, 19), (30, 39)]
    assert np.array_equal(keep_last_presses(targets, force, 4, 3.0, "rec"), targets)  # all four: everything
    with pytest.raises(ValueError, match=r"train_presses=5: recording 'rec' has 4 press\(es\)"):
        keep_last_presses(targets, force, 5, 3.0, "rec")
    # a press the block's end cuts short is kept but not counted: the last press counted is the one before
    cut_short = keep_last_presses(np.arange(5, 76), force, 1, 3.0, "rec")
    assert cut_short[0] == 40 and cut_short[-1] == 75
    with pytest.raises(ValueError, match="has 3 press"):
        keep_last_presses(np.arange(5, 76), force, 4, 3.0, "rec")
    for bad in (0, 1.5, "two", True):
        with pytest.raises(ValueError, match="expected a number of presses >= 1"):
            keep_last_presses(targets, force, bad)


def test_a_gap_in_the_targets_ends_a_press():
    force = _force(60, [(10, 30)])
    targets = np.r_[np.arange(0, 20), np.arange(25, 50)]  # frames 20-24 are not targets
    assert len(press_spans(np.linalg.norm(force[targets], axis=1))) == 1
    kept = keep_last_presses(targets, force, 1)
    assert kept[0] == 25  # the press after the jump is the last one: kept from there


def test_the_split_trains_on_fewer_presses_and_leaves_val_and_test_alone():
    n = 400
    force = _force(n, [(20 + 40 * k, 34 + 40 * k) for k in range(9)])
    rec = Recording(
        name="r",
        t=np.arange(n, dtype=np.int64) * 33_000_000,
        rgb=np.zeros((n, 2, 2, 3), np.uint8),
        depth=np.zeros((n, 2, 2), np.uint16),
        force=force,
        intrinsics=Intrinsics(1.0, 1.0, 1.0, 1.0),
    )
    spec = WindowSpec(7, 7)
    full = split_recordings([rec], spec)
    fewer = split_recordings([rec], spec, train_presses=2)
    for split in ("val", "test"):
        assert np.array_equal(full[split][0][1], fewer[split][0][1])
    train = fewer["train"][0][1]
    assert set(train) < set(full["train"][0][1]) and train[-1] == full["train"][0][1][-1]
    assert len(press_spans(np.linalg.norm(force[train], axis=1))) == 2
    with pytest.raises(ValueError, match="train_presses is only used by method 'blocked'"):
        split_recordings([rec], spec, method="random", train_presses=2)
