"""Split-conformal intervals (issue 14): the finite-sample rule, coverage on exchangeable data, each kind."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from forcevision.evaluation.intervals import Conformal, conformal_quantile, interval_metrics
from tests.conftest import fuzz


def test_conformal_quantile_is_the_ceil_rank_score():
    scores = np.arange(1.0, 20.0)  # n = 19: rank ceil(20 * 0.9) = 18
    assert conformal_quantile(scores, 0.1) == 18.0
    assert conformal_quantile(np.arange(5.0), 0.1) == float("inf")  # too few scores for 90 %
    with pytest.raises(ValueError, match="alpha"):
        conformal_quantile(scores, 1.5)
    with pytest.raises(ValueError, match="NaN"):
        conformal_quantile(np.array([1.0, np.nan]), 0.1)


@pytest.mark.parametrize("kind", ["absolute", "scaled", "quantile"])
def test_exchangeable_data_reach_the_nominal_coverage(kind):
    """Over many random calibration/test draws the mean coverage is within 1 % of 90 % (the guarantee:
    at least 90 %, at most 90 % + 1/(n+1) on average)."""
    rng = np.random.default_rng(0)
    covered = []
    for _ in range(200):
        x = rng.uniform(0, 1, 1000)
        sigma = 0.5 + 2 * x  # heteroscedastic noise
        y = 10 * x + rng.normal(0, sigma)
        yhat = 10 * x
        heads = {
            "absolute": {},
            "scaled": {"scale": sigma},
            "quantile": {"lower": yhat - sigma, "upper": yhat + sigma},
        }[kind]
        cal = {k: v[:500] for k, v in heads.items()}
        test = {k: v[500:] for k, v in heads.items()}
        fitted = Conformal.fit(y[:500], yhat[:500], 0.9, **cal)
        assert fitted.kind == kind
        lo, hi = fitted.interval(yhat[500:], **test)
        covered.append(interval_metrics(y[500:], lo, hi)["coverage"])
    assert 0.895 <= float(np.mean(covered)) <= 0.905


def test_scaled_intervals_are_narrower_where_the_head_is_sure():
    rng = np.random.default_rng(1)
    sigma = np.where(np.arange(2000) % 2 == 0, 0.2, 4.0)
    y = rng.normal(0, sigma)
    fitted = Conformal.fit(y[:1000], np.zeros(1000), 0.9, scale=sigma[:1000])
    lo, hi = fitted.interval(np.zeros(1000), scale=sigma[1000:])
    assert (hi - lo)[0] < (hi - lo)[1] / 10


def test_round_trip_and_missing_head_outputs_are_errors():
    fitted = Conformal.fit(np.ones(50), np.zeros(50), 0.9, scale=np.ones(50))
    assert Conformal.from_dict(fitted.to_dict()) == fitted
    with pytest.raises(ValueError, match="needs the head's scale"):
        fitted.interval(np.zeros(3))
    with pytest.raises(ValueError, match="unknown calibration kind"):
        Conformal.from_dict({**fitted.to_dict(), "kind": "magic"})


@fuzz(50)
@given(st.lists(st.floats(-100, 100), min_size=10, max_size=200), st.floats(0.05, 0.5))
def test_calibration_set_itself_is_covered_at_least_nominally(values, alpha):
    y = np.array(values)
    fitted = Conformal.fit(y, np.zeros_like(y), 1 - alpha)
    lo, hi = fitted.interval(np.zeros_like(y))
    assert interval_metrics(y, lo, hi)["coverage"] >= 1 - alpha - 1e-12


def test_magnitude_intervals_widen_with_the_force_and_round_trip():
    rng = np.random.default_rng(2)
    yhat = rng.uniform(0, 100, 4000)
    y = yhat + rng.normal(0, 1 + yhat / 20)  # errors grow with the force
    fitted = Conformal.fit(y[:2000], yhat[:2000], 0.9, magnitude_n=20.0)
    assert fitted.kind == "magnitude" and Conformal.from_dict(fitted.to_dict()) == fitted
    lo, hi = fitted.interval(yhat[2000:])
    assert 0.88 <= interval_metrics(y[2000:], lo, hi)["coverage"] <= 0.92
    width = hi - lo
    assert width[np.argmax(yhat[2000:])] > 4 * width[np.argmin(yhat[2000:])]
    with pytest.raises(ValueError, match="magnitude_n"):
        Conformal.fit(y, yhat, 0.9, magnitude_n=0.0)


def test_per_bin_coverage_shows_what_the_marginal_hides():
    """Frames at rest inside, frames in contact half outside: the marginal 0.75 is 1.0 and 0.5 per bin."""
    y = np.array([0.5, 1.0, 1.5, 2.0, 30.0, 35.0, -32.0, 38.0])
    lo, hi = y - 1.0, y + 1.0
    hi[[5, 7]] = y[[5, 7]] - 0.5  # two contact frames missed
    got = interval_metrics(y, lo, hi, bin_width=20.0)
    assert got["coverage"] == 0.75 and "per_bin" not in interval_metrics(y, lo, hi)
    assert [(b["lo"], b["hi"], b["n"], b["coverage"]) for b in got["per_bin"]] == [
        (0.0, 20.0, 4, 1.0),
        (20.0, 40.0, 4, 0.5),  # |F| bins: -32 N is in contact too
    ]
    assert got["per_bin"][1]["mean_width"] == pytest.approx((2 + 0.5 + 2 + 0.5) / 4)
    with pytest.raises(ValueError, match="bin_width must be a positive force"):
        interval_metrics(y, lo, hi, bin_width=0.0)


def test_the_summary_line_gives_the_coverage_below_and_above_the_first_force_bin():
    from forcevision.runner.report import event_lines

    bins = [
        {"lo": 0.0, "hi": 20.0, "n": 8, "coverage": 1.0, "mean_width": 4.0},
        {"lo": 20.0, "hi": 40.0, "n": 3, "coverage": 2 / 3, "mean_width": 9.0},
        {"lo": 60.0, "hi": 80.0, "n": 1, "coverage": 0.0, "mean_width": 9.0},
    ]
    test = {"coverage": 10 / 12, "mean_width": 5.5, "per_bin": bins}
    metrics = {
        "intervals": {
            "coverage": 0.9,
            "kind": "magnitude",
            "n_calibration": 40,
            "calibrate_on": "val",
            "test": test,
        }
    }
    [line] = event_lines(metrics)
    assert line.endswith(
        "calibrated on 40 val frames): coverage 83.3%, mean width 5.50 N; below 20 N 100.0% (n = 8), "
        "at or above it 50.0% (n = 4)"
    )
    metrics["intervals"]["test"] = {k: v for k, v in test.items() if k != "per_bin"}  # an older metrics.json
    assert event_lines(metrics)[0].endswith("mean width 5.50 N")
