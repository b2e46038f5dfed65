"""Windows stay inside recordings; blocked splits share no frame between sets; random splits are seeded."""

from __future__ import annotations

import numpy as np
import pytest

from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.splits import blocked_split, random_split, split_recordings
from forcevision.data.windows import WindowSpec, target_indices, window_indices


def _rec(n: int, name: str = "r") -> Recording:
    return Recording(
        name=name,
        rgb=np.zeros((n, 2, 2, 3), np.uint8),
        depth=np.zeros((n, 2, 2), np.uint16),
        force=np.zeros((n, 3), np.float32),
        t=np.arange(n, dtype=np.int64),
        intrinsics=Intrinsics(1.0, 1.0, 0.0, 0.0),
    )


@pytest.mark.parametrize(("lb", "la", "margin"), [(14, 0, 0), (7, 7, 0), (3, 2, 7), (0, 0, 0), (14, 0, 20)])
def test_windows_never_cross_ends(lb: int, la: int, margin: int) -> None:
    n = 50
    t = target_indices(n, lb, la, margin)
    w = window_indices(t, lb, la)
    assert w.shape == (len(t), lb + la + 1)
    assert w.min() >= 0 and w.max() <= n - 1
    assert t[0] == max(lb, margin) and t[-1] == n - 1 - max(la, margin)
    assert np.all(np.diff(t) == 1)


def test_margin_aligns_heads() -> None:
    a = target_indices(100, 14, 0, margin=14)
    b = target_indices(100, 7, 7, margin=14)
    np.testing.assert_array_equal(a, b)


def test_window_indices_single_and_spec() -> None:
    np.testing.assert_array_equal(window_indices(10, 2, 1), [8, 9, 10, 11])
    spec = WindowSpec(14, 0)
    assert spec.length == 15
    with pytest.raises(AttributeError):
        spec.lookbehind = 3  # type: ignore[misc]
    assert len(target_indices(10, 14, 0)) == 0


@pytest.mark.parametrize(("lb", "la"), [(14, 0), (7, 7), (2, 5)])
def test_blocked_windows_share_no_frame(lb: int, la: int) -> None:
    spec = WindowSpec(lb, la)
    targets = target_indices(300, lb, la)
    parts = blocked_split(targets, (0.7, 0.1, 0.2), gap=spec.length - 1)
    frames = {k: set(window_indices(v, lb, la).ravel().tolist()) for k, v in parts.items()}
    assert not frames["train"] & frames["val"]
    assert not frames["train"] & frames["test"]
    assert not frames["val"] & frames["test"]
    # time order train < val < test, test is the last block
    assert parts["train"].max() < parts["val"].min() < parts["val"].max() < parts["test"].min()
    assert parts["test"][-1] == targets[-1]
    total = sum(len(v) for v in parts.values())
    assert total == len(targets) - 2 * (spec.length - 1)
    # a smaller gap makes windows overlap: the gap is what prevents it
    tight = blocked_split(targets, (0.7, 0.1, 0.2), gap=spec.length - 2)
    if spec.length > 1:
        tw = set(window_indices(tight["train"], lb, la).ravel().tolist())
        vw = set(window_indices(tight["val"], lb, la).ravel().tolist())
        assert tw & vw


def test_blocked_empty_set_error_names_set() -> None:
    with pytest.raises(ValueError, match=r"blocked split of recording 'short': val is empty \(5 targets"):
        blocked_split(np.arange(5), (0.7, 0.1, 0.2), gap=0, name="short")
    with pytest.raises(ValueError, match="'tiny': .* is empty"):
        blocked_split(np.arange(20), (0.7, 0.1, 0.2), gap=14, name="tiny")


def test_zero_fraction_allows_empty_set() -> None:
    parts = blocked_split(np.arange(100), (0.8, 0.0, 0.2), gap=5)
    assert len(parts["val"]) == 0
    assert len(parts["train"]) + len(parts["test"]) == 95


def test_random_split_sizes_and_seed() -> None:
    targets = np.arange(14, 1000)
    a = random_split(targets, (0.8, 0.05, 0.15), seed=3)
    b = random_split(targets, (0.8, 0.05, 0.15), seed=3)
    c = random_split(targets, (0.8, 0.05, 0.15), seed=4)
    n = len(targets)
    assert len(a["train"]) == round(0.8 * n) and len(a["val"]) == round(0.05 * n)
    assert sum(len(v) for v in a.values()) == n
    assert len(np.unique(np.concatenate(list(a.values())))) == n
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["test"], c["test"])
    with pytest.raises(ValueError, match="random split of recording 'x': val is empty"):
        random_split(np.arange(4), seed=0, name="x")


def test_split_recordings() -> None:
    recs = [_rec(300, "a"), _rec(200, "b")]
    spec = WindowSpec(14, 0)
    out = split_recordings(recs, spec, "blocked", margin=7, fractions=(0.7, 0.1, 0.2), seed=0)
    assert set(out) == {"train", "val", "test"}
    assert [r for r, _ in out["test"]] == [0, 1]
    for split, pairs in out.items():
        for r, idx in pairs:
            assert idx.min() >= 14 and idx.max() <= len(recs[r]) - 8, split
    rnd = split_recordings(recs, spec, "random", seed=1)
    rnd2 = split_recordings(recs, spec, "random", seed=1)
    for k in rnd:
        for (r1, i1), (r2, i2) in zip(rnd[k], rnd2[k], strict=True):
            assert r1 == r2
            np.testing.assert_array_equal(i1, i2)
    with pytest.raises(ValueError, match="recording 'c'"):
        split_recordings([_rec(20, "c")], spec, "blocked")
    with pytest.raises(ValueError, match="split method"):
        split_recordings(recs, spec, "bogus")
