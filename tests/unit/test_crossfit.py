"""Cross-fitted conformal calibration (issue 14): the blocked folds, the config checks, and a run that
calibrates on out-of-fold plus calib frames (held out of val)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from forcevision.config.keys import CompositionError
from forcevision.data.windows import WindowSpec
from forcevision.runner import pipeline
from forcevision.runner.composition import check_intervals as check_config
from forcevision.runner.composition import interval_settings as settings
from forcevision.runner.crossfit import (
    OUT_OF_FOLD_CSV,
    blocked_folds,
    calibration_split,
    fold_gap,
)
from forcevision.runner.report import event_lines
from tests.conftest import fuzz


def _check_folds(train, k, gap):
    """The fold invariants: contiguous held-out blocks, disjoint from their fold's training frames, no
    training frame within ``gap`` of its fold's block, and every training frame held out exactly once."""
    folds = blocked_folds(train, k, gap)
    assert len(folds) == k
    frames = {rec: np.sort(idx) for rec, idx in train}
    held_count = {rec: np.zeros(len(idx), int) for rec, idx in frames.items()}
    for fold in folds:
        trained = dict(fold.train)
        for rec, block in fold.held_out:
            position = np.searchsorted(frames[rec], block)
            assert np.array_equal(frames[rec][position], block)  # only training frames
            assert np.array_equal(position, np.arange(position[0], position[0] + len(block)))  # contiguous
            held_count[rec][position] += 1
            kept = trained.get(rec, np.zeros(0, np.int64))
            assert not np.isin(kept, block).any()  # disjoint
            assert not ((kept >= block[0] - gap) & (kept <= block[-1] + gap)).any()  # the gap is kept
            # everything else of the recording is trained on
            outside = frames[rec][(frames[rec] < block[0] - gap) | (frames[rec] > block[-1] + gap)]
            assert np.array_equal(kept, outside)
        for rec in trained.keys() - {rec for rec, _ in fold.held_out}:
            assert np.array_equal(trained[rec], frames[rec])  # no block held out there: all of it trains
        assert fold.n_held_out == sum(len(b) for _, b in fold.held_out)
    for rec, count in held_count.items():
        assert (count == 1).all(), f"recording {rec}: frames held out {set(count.tolist())} times"
    return folds


def test_folds_are_contiguous_disjoint_gapped_and_hold_out_every_training_frame_once():
    train = [
        (0, np.arange(7, 107)),  # 100 consecutive targets
        (2, np.concatenate([np.arange(20, 50), np.arange(60, 90)])),  # a hole (on_nan=skip dropped windows)
        (3, np.arange(10, 13)),  # fewer targets than folds: some folds hold out nothing of it
    ]
    folds = _check_folds(train, 5, 14)
    first = dict(folds[0].held_out)
    assert np.array_equal(first[0], np.arange(7, 27))  # block 1 of 5 of recording 0
    assert dict(folds[0].train)[0][0] == 27 + 14  # the first frame trained on is 14 frames past it
    assert 3 not in dict(folds[4].held_out)  # 3 targets over 5 blocks: the last blocks are empty
    assert np.array_equal(dict(folds[4].train)[3], np.arange(10, 13))
    assert sum(f.n_held_out for f in folds) == sum(len(i) for _, i in train)
    with pytest.raises(ValueError, match="folds"):
        blocked_folds(train, 1, 14)


@fuzz(40)
@given(
    st.lists(st.integers(0, 80), min_size=1, max_size=4),
    st.integers(2, 6),
    st.integers(0, 20),
)
def test_fold_invariants_hold_for_any_recordings(lengths, k, gap):
    train = [(i, np.arange(5, 5 + n)) for i, n in enumerate(lengths) if n]
    _check_folds(train, k, gap)


def test_the_gap_covers_the_window_and_the_configured_gap():
    spec = WindowSpec(lookbehind=7, lookahead=7)  # 15 frames: windows 15 apart share none
    assert fold_gap(spec) == 14
    assert fold_gap(spec, margin=10) == 20
    assert fold_gap(spec, split_gap=30) == 30
    assert fold_gap(WindowSpec(lookbehind=0, lookahead=0)) == 0  # a single-frame head needs none


def test_bad_settings_are_config_errors_naming_the_key():
    assert settings({}) == ("val", 5)
    assert settings({"calibrate_on": "crossfit", "folds": 3}) == ("crossfit", 3)
    with pytest.raises(CompositionError, match="intervals.calibrate_on"):
        settings({"calibrate_on": "train"})
    for bad in (1, 2.5, True, "5"):
        with pytest.raises(CompositionError, match="intervals.folds"):
            settings({"folds": bad})
    crossfit = {"intervals": {"calibrate_on": "crossfit"}}
    with pytest.raises(CompositionError, match="train_mode=staged"):
        check_config({**crossfit, "train_mode": "end_to_end"})
    with pytest.raises(CompositionError, match="finetune.slots"):
        check_config({**crossfit, "train_mode": "staged", "finetune": {"slots": ["points"]}})
    unheld = {
        "intervals": {"coverage": 0.9, "calibrate_on": "calib"},
        "data": {"split": {"calibration": 0.0}},
    }
    with pytest.raises(CompositionError, match=r"calibrate_on=calib: data\.split\.calibration is 0"):
        check_config(unheld)
    no_intervals = {**unheld, "intervals": {"coverage": None, "calibrate_on": "calib"}}
    assert check_config(no_intervals) == ("calib", 5)


def test_the_calibrating_split_follows_calibrate_on_and_a_missing_calib_split_is_a_config_error():
    class Held:  # a data module's splits, with and without a calib split held out of val
        def __init__(self, calib: list) -> None:
            self.splits = {"train": [(0, np.arange(9))], "val": [(0, np.arange(9, 12))], "calib": calib}

    held, none = Held([(0, np.arange(12, 15))]), Held([])
    assert [calibration_split(how, held) for how in ("calib", "val", "crossfit")] == ["calib", "val", "calib"]
    assert calibration_split("crossfit", none) == calibration_split("val", none) == "val"
    with pytest.raises(CompositionError, match=r"calibrate_on=calib: data\.split\.calibration is 0"):
        calibration_split("calib", none)


@pytest.mark.slow  # three trainings (main + 2 folds): 12–30 s; the default suite is at its 10-minute budget
def test_a_crossfit_run_calibrates_on_out_of_fold_and_calib_frames(compose):
    cfg = compose(
        [
            "model=state_tcn",
            "debug=fast",
            "trainer.fast_dev_run=false",
            "trainer.max_epochs=1",
            "data.synthetic.frames=200",
            "intervals.calibrate_on=crossfit",
            "intervals.folds=2",
            "data.split.calibration=0.5",  # pooled with the calib split held out of val
        ]
    )
    metrics = pipeline.run(cfg)
    intervals = metrics["intervals"]
    n_train, n_val = metrics["split"]["train"], metrics["calib"]["n"]  # the calib split held out of val
    assert intervals["calibrate_on"] == "crossfit" and intervals["folds"] == 2
    assert intervals["gap"] == 14  # the TCN's 15-frame window
    assert intervals["n_out_of_fold"] == n_train  # every training frame predicted once, out of its fold
    assert intervals["calibration_split"] == "calib" and intervals["n_calib"] == n_val
    assert intervals["n_calibration"] == n_train + n_val
    assert set(intervals) >= {"val", "calib", "test"} and 0.0 <= intervals["test"]["coverage"] <= 1.0
    summary = event_lines(metrics)[0]  # the printed summary says what the interval was calibrated on
    assert f"calibrated on {n_train + n_val} calib + out-of-fold frames" in summary
    with open(pipeline.run_output_dir(cfg) / OUT_OF_FOLD_CSV) as f:
        out_of_fold = list(csv.DictReader(f))
    assert len(out_of_fold) == n_train and {r["split"] for r in out_of_fold} == {"fold1", "fold2"}
    assert len({(r["recording"], r["frame"]) for r in out_of_fold}) == n_train  # each frame once
    written = json.loads((pipeline.run_output_dir(cfg) / "metrics.json").read_text())["intervals"]
    assert written["n_calibration"] == n_train + n_val and written["calibrate_on"] == "crossfit"
