"""data.split.held_out: the blocked split with whole recordings added to test (issue 28: a test split that
can carry a headline holds presses no training recording made)."""

from __future__ import annotations

import numpy as np
import pytest

from forcevision.data.splits import held_out_recordings, split_recordings
from forcevision.data.windows import WindowSpec
from tests.conftest import tiny_recording

SPEC = WindowSpec(7, 7)


def _recs(n: int = 5, frames: int = 120):
    return [tiny_recording(frames, name=f"r{i}") for i in range(n)]


def test_the_last_n_recordings_are_test_whole_and_the_rest_split_in_blocks():
    recs = _recs()
    plain = split_recordings(recs, SPEC, "blocked")
    split = split_recordings(recs, SPEC, "blocked", held_out=2)
    by_rec = {k: dict(v) for k, v in split.items()}
    for i in (3, 4):  # whole recordings: every target is test, none trains or selects
        np.testing.assert_array_equal(by_rec["test"][i], SPEC.targets(len(recs[i])))
        assert i not in by_rec["train"] and i not in by_rec["val"]
    for i in (0, 1, 2):  # the others exactly as the plain blocked split cuts them
        for k in ("train", "val", "test"):
            np.testing.assert_array_equal(by_rec[k][i], dict(plain[k])[i])


def test_names_pick_the_held_out_recordings():
    recs = _recs()
    assert held_out_recordings(recs, ["r0", "r2"]) == {0, 2}
    assert held_out_recordings(recs, None) == set()
    assert held_out_recordings(recs, 0) == set()


@pytest.mark.parametrize(
    ("held_out", "pattern"),
    [
        (5, r"5 recordings held out of 5; keep at least one"),
        (["r0", "r1", "r2", "r3", "r4"], r"every recording is held out"),
        (["r9"], r"no recording named \['r9'\]; the recordings are \['r0'"),
    ],
)
def test_bad_held_out_is_named(held_out, pattern):
    with pytest.raises(ValueError, match=pattern):
        held_out_recordings(_recs(), held_out)


def test_held_out_belongs_to_the_blocked_split():
    with pytest.raises(ValueError, match=r"held_out is only used by method 'blocked', not 'random'"):
        split_recordings(_recs(), SPEC, "random", held_out=1)


# -- data.synthetic.held_out: recordings generated to be held out whole (the main job's test split) -----------
SMALL = {"n_recordings": 2, "frames": 16, "rgb_size": 32, "depth_size": 24}


def test_held_out_recordings_follow_the_benchmark_unchanged():
    from forcevision.synth.generate import generate_recordings

    plain = generate_recordings(**{**SMALL, "n_recordings": 3}, progress=lambda n: None)
    more = generate_recordings(**SMALL, held_out=1, progress=lambda n: None)
    assert [r.name for r in more] == [r.name for r in plain]
    for a, b in zip(more, plain, strict=True):
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.force, b.force)
    with pytest.raises(ValueError, match=r"held_out must be >= 0"):
        generate_recordings(**SMALL, held_out=-1, progress=lambda n: None)


def test_synthetic_held_out_holds_the_generated_ones_out_and_leaves_a_users_store_alone():
    from forcevision.data.loading import synthetic_held_out

    syn = {"synthetic": {**SMALL, "held_out": 2}}
    assert synthetic_held_out({"root": None, **syn}) == 2
    assert synthetic_held_out({"root": "/data/lab", **syn}) is None  # a lab's store: data.split decides
    assert synthetic_held_out({"root": "/x", "format": "synthetic", **syn}) == 2
    assert synthetic_held_out({"root": None, "synthetic": SMALL}) is None


def test_the_data_module_tests_the_held_out_recordings_whole(tmp_path):
    from forcevision.lit.datamodule import ForceDataModule
    from forcevision.runner.assemble import quick_check_data
    from tests.conftest import compose_train

    cfg = compose_train(
        [
            "data.synthetic.n_recordings=2",
            "data.synthetic.frames=120",
            "data.synthetic.held_out=1",
            "data.synthetic.rgb_size=32",
            "data.synthetic.depth_size=24",
        ],  # fmt: skip
        tmp_path,
    )
    dm = ForceDataModule(cfg.data, 7, 7, ["depth"])
    dm.setup()
    by_rec = {k: dict(v) for k, v in dm.splits.items()}
    assert len(dm.recordings) == 3
    assert 2 in by_rec["test"] and 2 not in by_rec["train"] and 2 not in by_rec["val"]
    assert {0, 1} <= set(by_rec["train"])
    quick = quick_check_data(cfg.data)  # a quick check generates the first recording alone
    assert quick["synthetic"]["n_recordings"] == 1 and quick["synthetic"]["held_out"] == 0
