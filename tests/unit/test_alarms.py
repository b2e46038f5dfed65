"""The excess-force episode matcher on hand-made sequences (issue 14): early, late, split, spikes, misses."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from forcevision.evaluation.alarms import (
    AlarmSpec,
    Episode,
    alarm_report,
    episodes,
    match_episodes,
    resolve_threshold,
)
from tests.conftest import fuzz

SPEC = AlarmSpec(threshold=20.0, min_frames=2, merge_gap=2)


def seq(n: int, *runs: tuple[int, int], value: float = -30.0) -> np.ndarray:
    """n frames at 1 N with |F| = 30 N on each [start, stop) run (pressing is negative, as on the sensor)."""
    out = np.ones(n)
    for a, b in runs:
        out[a:b] = value
    return out


def test_episodes_merge_short_gaps_and_drop_short_runs():
    over = np.zeros(30, bool)
    over[2:6] = over[7:10] = True  # gap of 1 frame: merged
    over[20] = True  # a one-frame spike: dropped with min_frames=2
    assert episodes(over, min_frames=2, merge_gap=2) == [Episode(2, 10)]
    assert episodes(over) == [Episode(2, 6), Episode(7, 10), Episode(20, 21)]


def test_late_alarm_is_detected_with_its_delay():
    match = match_episodes(seq(50, (10, 30)), seq(50, (14, 31)), SPEC)
    assert match.detected == ((Episode(10, 30), 14),) and not match.missed and not match.false_alarms


def test_early_alarm_gives_a_negative_delay():
    match = match_episodes(seq(50, (10, 30)), seq(50, (7, 25)), SPEC)
    assert match.detected == ((Episode(10, 30), 7),)


def test_split_prediction_counts_once_and_raises_no_false_alarm():
    match = match_episodes(seq(60, (10, 40)), seq(60, (12, 18), (30, 38)), SPEC)
    assert len(match.predicted) == 2 and len(match.detected) == 1
    assert match.detected[0][1] == 12 and not match.false_alarms


def test_a_short_predicted_spike_is_debounced_and_a_long_one_is_a_false_alarm():
    ref = seq(60)
    assert match_episodes(ref, seq(60, (20, 21)), SPEC).false_alarms == ()
    assert match_episodes(ref, seq(60, (20, 25)), SPEC).false_alarms == (Episode(20, 25),)


def test_a_short_true_spike_still_has_to_be_caught():
    match = match_episodes(seq(40, (20, 21)), seq(40), SPEC)
    assert match.missed == (Episode(20, 21),)


def test_tolerance_lets_an_alarm_just_before_the_episode_count():
    ref, pred = seq(50, (20, 30)), seq(50, (15, 18))
    assert match_episodes(ref, pred, SPEC).false_alarms == (Episode(15, 18),)
    tolerant = AlarmSpec(threshold=20.0, min_frames=2, merge_gap=2, tolerance=3)
    assert match_episodes(ref, pred, tolerant).detected == ((Episode(20, 30), 15),)


def test_report_in_milliseconds_per_minute_and_with_the_lookahead_wait():
    n, period_ns = 1800, 33_333_333  # one minute at 30 fps
    ref, pred = seq(n, (100, 200), (900, 1000)), seq(n, (106, 190), (1500, 1520))
    rows = [
        {
            "split": "test",
            "recording": "r",
            "frame": i,
            "t": i * period_ns,
            "reference": ref[i],
            "prediction": pred[i],
        }
        for i in range(n)
    ]
    report = alarm_report(rows, SPEC, lookahead=7)["test"]
    assert (report["episodes"], report["detected"], report["missed"], report["false_alarms"]) == (2, 1, 1, 1)
    assert report["onset_latency_ms"]["median"] == pytest.approx(6 * 33.333333, abs=1e-3)
    assert report["decision_latency_ms"]["median"] == pytest.approx(13 * 33.333333, abs=1e-3)
    assert report["false_alarms_per_min"] == pytest.approx(1.0, rel=1e-3)


def test_report_never_joins_episodes_across_a_gap_in_the_frames():
    """A random split leaves gaps: frames 0..9 and 20..29 are two sequences, not one."""
    frames = [*range(10), *range(20, 30)]
    rows = [
        {
            "split": "val",
            "recording": "r",
            "frame": f,
            "t": f * 33_000_000,
            "reference": -30.0 if f in (8, 9, 20, 21) else 1.0,
            "prediction": 1.0,
        }
        for f in frames
    ]
    assert alarm_report(rows, SPEC)["val"]["missed"] == 2


def test_threshold_as_fraction_of_the_training_max():
    assert resolve_threshold("0.25max", 80.0) == 20.0
    assert resolve_threshold(15, 80.0) == 15.0
    with pytest.raises(ValueError, match="alarm.threshold"):
        resolve_threshold("lots", 80.0)
    with pytest.raises(ValueError, match="positive"):
        AlarmSpec(threshold=0.0)


@fuzz(60)
@given(
    st.lists(st.floats(-60, 60), min_size=1, max_size=80),
    st.lists(st.floats(-60, 60), min_size=1, max_size=80),
)
def test_every_true_episode_is_detected_or_missed_and_perfect_prediction_is_perfect(a, b):
    n = min(len(a), len(b))
    ref, pred = np.array(a[:n]), np.array(b[:n])
    match = match_episodes(ref, pred, SPEC)
    assert len(match.detected) + len(match.missed) == len(match.true)
    perfect = match_episodes(ref, ref, AlarmSpec(threshold=20.0, min_frames=1, merge_gap=0))
    assert not perfect.missed and not perfect.false_alarms
    assert all(onset == e.start for e, onset in perfect.detected)
