"""Windows stay inside recordings; blocked splits share no frame; random splits are seeded; held-out recordings."""

from __future__ import annotations

import numpy as np
import pytest
from omegaconf import OmegaConf

from forcevision.data.recording import Recording
from forcevision.data.splits import blocked_split, random_split, split_recordings
from forcevision.data.windows import WindowSpec
from forcevision.lit.datamodule import ForceDataModule
from forcevision.synth.generate import generate_recordings
from tests.conftest import tiny_recording


@pytest.mark.parametrize(("lb", "la", "margin"), [(14, 0, 0), (7, 7, 0), (3, 2, 7), (0, 0, 0), (14, 0, 20)])
def test_windows_never_cross_ends(lb: int, la: int, margin: int) -> None:
    n = 50
    spec = WindowSpec(lb, la)
    t = spec.targets(n, margin)
    w = spec.indices(t)
    assert w.shape == (len(t), lb + la + 1)
    assert w.min() >= 0 and w.max() <= n - 1
    assert t[0] == max(lb, margin) and t[-1] == n - 1 - max(la, margin)
    assert np.all(np.diff(t) == 1)


def test_margin_aligns_heads() -> None:
    a = WindowSpec(14, 0).targets(100, margin=14)
    b = WindowSpec(7, 7).targets(100, margin=14)
    np.testing.assert_array_equal(a, b)


def test_window_indices_single_and_spec() -> None:
    np.testing.assert_array_equal(WindowSpec(2, 1).indices(10), [8, 9, 10, 11])
    spec = WindowSpec(14, 0)
    assert spec.length == 15
    with pytest.raises(AttributeError):
        spec.lookbehind = 3  # type: ignore[misc]
    assert len(spec.targets(10)) == 0


@pytest.mark.parametrize(("lb", "la"), [(14, 0), (7, 7), (2, 5)])
def test_blocked_windows_share_no_frame(lb: int, la: int) -> None:
    spec = WindowSpec(lb, la)
    targets = spec.targets(300)
    parts = blocked_split(targets, (0.7, 0.1, 0.2), gap=spec.length - 1)
    frames = {k: set(spec.indices(v).ravel().tolist()) for k, v in parts.items()}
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
        tw = set(spec.indices(tight["train"]).ravel().tolist())
        vw = set(spec.indices(tight["val"]).ravel().tolist())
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
    recs = [tiny_recording(300, "a"), tiny_recording(200, "b")]
    spec = WindowSpec(14, 0)
    out = split_recordings(recs, spec, "blocked", margin=7, fractions=(0.7, 0.1, 0.2), seed=0)
    assert set(out) == {"train", "val", "calib", "test"}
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
        split_recordings([tiny_recording(20, "c")], spec, "blocked")
    with pytest.raises(ValueError, match="split method"):
        split_recordings(recs, spec, "bogus")


def _recs4() -> list[Recording]:
    views = [0, 1, 2, 1]
    return [tiny_recording(120 + 20 * i, f"r{i}", view=views[i], specimen=f"s{i % 2}") for i in range(4)]


def _index(out: dict[str, list[tuple[int, np.ndarray]]]) -> dict[str, list[int]]:
    return {k: [r for r, _ in v] for k, v in out.items()}


def test_by_recording_names() -> None:
    recs = _recs4()
    spec = WindowSpec(14, 0)
    out = split_recordings(recs, spec, "by_recording", margin=7, test=["r3"], val=["r1"])
    assert _index(out) == {"train": [0, 2], "val": [1], "calib": [], "test": [3]}
    for split, pairs in out.items():
        for r, idx in pairs:
            np.testing.assert_array_equal(idx, spec.targets(len(recs[r]), 7), err_msg=split)
    with pytest.raises(ValueError, match=r"data\.split\.test: unknown recording name\(s\) \['nope'\].*r0"):
        split_recordings(recs, spec, "by_recording", test=["nope"])
    with pytest.raises(ValueError, match="both test and val"):
        split_recordings(recs, spec, "by_recording", test=["r1"], val=["r1"])
    with pytest.raises(ValueError, match="only used by method 'by_recording'"):
        split_recordings(recs, spec, "blocked", test=["r1"])


@pytest.mark.parametrize("leave_out", [2, "r2"])
def test_leave_one_recording_out(leave_out: int | str) -> None:
    recs = _recs4()
    spec = WindowSpec(14, 0)
    out = split_recordings(recs, spec, "by_recording", margin=7, leave_out=leave_out)
    idx = _index(out)
    assert idx["test"] == [2]
    assert idx["train"] == idx["val"] == [0, 1, 3]  # val is a block of each training recording
    train = dict(out["train"])
    for r, v in out["val"]:
        # the last block, after a gap of one window, so train and val windows share no frame
        assert v[-1] == spec.targets(len(recs[r]), 7)[-1]
        tw = set(spec.indices(train[r]).ravel().tolist())
        assert not tw & set(spec.indices(v).ravel().tolist())
        assert len(v) == pytest.approx(0.125 * (len(train[r]) + len(v)), abs=1)  # 0.1 / (0.7 + 0.1)
    with pytest.raises(ValueError, match="index 9 out of range for 4 recordings"):
        split_recordings(recs, spec, "by_recording", leave_out=9)
    with pytest.raises(ValueError, match="either test"):
        split_recordings(recs, spec, "by_recording", leave_out=1, test=["r2"])


def test_by_meta_holds_out_a_view() -> None:
    recs = _recs4()
    spec = WindowSpec(7, 7)
    out = split_recordings(recs, spec, "by_meta", key="view", test_values=[1])
    assert _index(out)["test"] == [1, 3]
    assert _index(out)["train"] == _index(out)["val"] == [0, 2]
    named = split_recordings(recs, spec, "by_meta", key="view", test_values=["2"], val_values=[0])
    # "2" matches 2 (CLI overrides)
    assert _index(named) == {"train": [1, 3], "val": [0], "calib": [], "test": [2]}
    with pytest.raises(
        ValueError, match=r"unknown value\(s\) \[7\] of meta key 'view'; available values: \['0', '1', '2'\]"
    ):
        split_recordings(recs, spec, "by_meta", key="view", test_values=[7])
    with pytest.raises(
        ValueError, match="no meta key 'camera'; keys all recordings have: \\['specimen', 'view'\\]"
    ):
        split_recordings(recs, spec, "by_meta", key="camera", test_values=[0])


def test_held_out_empty_sets_are_errors() -> None:
    recs = _recs4()
    spec = WindowSpec(14, 0)
    with pytest.raises(
        ValueError, match=r"by_meta split: train is empty because every one of the 4 recordings"
    ):
        split_recordings(recs, spec, "by_meta", key="specimen", test_values="s1", val_values=["s0"])
    with pytest.raises(ValueError, match="by_recording split: train is empty"):
        split_recordings(recs[:1], spec, "by_recording", leave_out=0)
    with pytest.raises(ValueError, match="by_recording split: test is empty because neither"):
        split_recordings(recs, spec, "by_recording")
    with pytest.raises(
        ValueError, match="by_meta split: test is empty because data.split.test_values is empty"
    ):
        split_recordings(recs, spec, "by_meta", key="view", test_values=[])
    short = [*recs[:2], tiny_recording(10, "short", view=5)]
    with pytest.raises(
        ValueError, match=r"test is empty because its recordings \['short'\] have no target frame"
    ):
        split_recordings(short, spec, "by_recording", test=["short"])
    # a training recording too short for its val block: the blocked error names it
    with pytest.raises(ValueError, match="recording 'short'"):
        split_recordings(short, spec, "by_recording", test=["r0"])


def _dm_cfg(**split: object) -> dict:
    return {"split": split, "margin": 7, "batch_size": 4}


def test_datamodule_passes_split_config() -> None:
    recs = generate_recordings(n_recordings=3, frames=80, rgb_size=32, depth_size=24)
    assert [r.meta["view"] for r in recs] == [0, 1, 2]
    cfg = OmegaConf.create(
        _dm_cfg(method="by_meta", fractions=None, seed=0, gap=None, key="view", test_values=[2])
    )
    dm = ForceDataModule(cfg, lookbehind=14, lookahead=0, keys=["rgb"], recordings=recs)
    dm.setup()
    assert [r for r, _ in dm.splits["test"]] == [2]
    assert [r for r, _ in dm.splits["train"]] == [r for r, _ in dm.splits["val"]] == [0, 1]
    loo = ForceDataModule(
        _dm_cfg(method="by_recording", leave_out=recs[0].name), 14, 0, ["rgb"], recordings=recs
    )
    loo.setup()
    assert [r for r, _ in loo.splits["test"]] == [0]
    frames_test = loo.frames_needed(("test",))
    assert set(frames_test) == {0} and 0 not in loo.frames_needed(("train", "val"))
    bad = ForceDataModule(_dm_cfg(method="by_meta", test_value=[2]), 14, 0, ["rgb"], recordings=recs)
    with pytest.raises(ValueError, match=r"unknown key data\.split\.test_value; valid keys: .*test_values"):
        bad.setup()


def test_every_head_gets_the_same_blocked_split_with_the_default_margin():
    from forcevision.synth.generate import generate_recordings

    recs = generate_recordings(n_recordings=2, frames=120, rgb_size=32, depth_size=24)
    single = split_recordings(
        recs, WindowSpec(0, 0), method="blocked", margin=7, fractions=(0.7, 0.1, 0.2), seed=0
    )
    tcn = split_recordings(
        recs, WindowSpec(7, 7), method="blocked", margin=7, fractions=(0.7, 0.1, 0.2), seed=0
    )
    for s in ("train", "val", "test"):
        assert [t.tolist() for _, t in single[s]] == [t.tolist() for _, t in tcn[s]]


def test_evenly_spaced_keeps_the_ends_and_at_most_the_count():
    from forcevision.data.windows import evenly_spaced

    idx = np.arange(10, 110)
    picked = evenly_spaced(idx, 5)
    assert picked.tolist() == [10, 35, 60, 84, 109]
    assert evenly_spaced(idx[:3], 5).tolist() == [10, 11, 12]


@pytest.mark.parametrize("method", ["blocked", "random"])
def test_the_calib_split_is_the_end_of_every_val_part_and_disjoint_from_the_rest(method) -> None:
    recs = _recs4()
    spec = WindowSpec(7, 7)
    plain = split_recordings(recs, spec, method)
    held = split_recordings(recs, spec, method, calibration=0.5)
    for split in ("train", "test"):
        assert [(r, i.tolist()) for r, i in held[split]] == [(r, i.tolist()) for r, i in plain[split]]
    assert plain["calib"] == [] and len(held["calib"]) == len(plain["val"])
    for (rec, val), (r_v, kept), (r_c, calib) in zip(plain["val"], held["val"], held["calib"], strict=True):
        assert rec == r_v == r_c
        np.testing.assert_array_equal(np.concatenate([kept, calib]), val)  # the val part, cut in two
        assert len(calib) == round(0.5 * len(val)) and kept.max() < calib.min()  # the later frames


def test_a_val_part_too_short_to_cut_and_a_bad_share_are_errors_naming_them() -> None:
    recs = _recs4()
    spec = WindowSpec(7, 7)
    with pytest.raises(ValueError, match=r"data\.split\.calibration must be in \[0, 1\)"):
        split_recordings(recs, spec, calibration=1.0)
    with pytest.raises(ValueError, match=r"val block of recording 'r0' has \d+ target frames"):
        split_recordings(recs, spec, calibration=0.001)
