"""Unit tests of forcevision.metrics against hand computations in numpy, plus property tests."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from forcevision.metrics import SUMMARY_KEYS, ForceMetrics, default_bin_edges, evaluate_arrays, summarise

REF = np.array([0.0, 5.0, -12.0, 25.0, -33.0, 60.0, 70.0])
PRED = np.array([1.0, 2.0, -10.0, 30.0, -30.0, 45.0, 80.0])


def test_hand_made_example() -> None:
    out = evaluate_arrays(REF, PRED, max_abs_force=70.0)
    err = np.abs(PRED - REF)  # [1, 3, 2, 5, 3, 15, 10]
    assert set(out) == set(SUMMARY_KEYS)
    assert out["n"] == 7
    assert out["mae"] == pytest.approx(err.mean())
    assert out["rmse"] == pytest.approx(np.sqrt((err**2).mean()))
    assert out["percent_of_max"] == pytest.approx(err.mean() / 70.0 * 100)
    assert out["pearson_r"] == pytest.approx(np.corrcoef(REF, PRED)[0, 1])
    # |ref| bins of 20 N up to the bin holding 70 N: [0,20) [20,40) [40,60) [60,80)
    assert [(b["lo"], b["hi"], b["n"]) for b in out["per_bin"]] == [
        (0.0, 20.0, 3),
        (20.0, 40.0, 2),
        (40.0, 60.0, 0),
        (60.0, 80.0, 2),
    ]
    b0, b1, b2, b3 = out["per_bin"]
    assert b0["mae"] == pytest.approx(2.0) and b0["std"] == pytest.approx(np.std([1, 3, 2]))
    assert b1["mae"] == pytest.approx(4.0) and b1["std"] == pytest.approx(1.0)
    assert b2["mae"] is None and b2["std"] is None
    assert b3["mae"] == pytest.approx(12.5) and b3["std"] == pytest.approx(2.5)
    json.dumps(out)  # plain Python values only
    assert all(isinstance(out[k], float) for k in ("mae", "rmse", "percent_of_max", "pearson_r"))
    assert isinstance(out["n"], int)


def test_explicit_edges_with_under_and_overflow() -> None:
    out = evaluate_arrays(REF, PRED, max_abs_force=70.0, bin_edges=[10.0, 30.0, 50.0])
    bins = [(b["lo"], b["hi"], b["n"]) for b in out["per_bin"]]
    assert bins == [(None, 10.0, 2), (10.0, 30.0, 2), (30.0, 50.0, 1), (50.0, None, 2)]
    assert out["per_bin"][-1]["mae"] == pytest.approx(12.5)


def test_default_bin_edges() -> None:
    assert default_bin_edges(40.0) == [0.0, 20.0, 40.0, 60.0]  # 40 N itself falls in [40, 60)
    assert default_bin_edges(39.0, bin_width=10.0) == [0.0, 10.0, 20.0, 30.0, 40.0]
    with pytest.raises(ValueError, match="max_abs_force must be a positive"):
        ForceMetrics(0.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        ForceMetrics(10.0, bin_edges=[0.0, 5.0, 5.0])


def test_zero_variance_pearson_is_none_not_a_crash() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning escapes either
        out = evaluate_arrays(np.full(5, 3.0), np.arange(5.0), max_abs_force=10.0)
    assert out["pearson_r"] is None
    assert out["mae"] == pytest.approx(np.abs(np.arange(5.0) - 3.0).mean())
    one = evaluate_arrays(np.array([1.0]), np.array([2.0]), max_abs_force=10.0)
    assert one["pearson_r"] is None and one["mae"] == pytest.approx(1.0)


def test_empty_input_gives_none() -> None:
    out = evaluate_arrays(np.array([]), np.array([]), max_abs_force=10.0)
    assert out["n"] == 0 and out["mae"] is None and out["pearson_r"] is None
    assert all(b["n"] == 0 for b in out["per_bin"])


def test_torch_metrics_in_batches_with_prefix_and_reset() -> None:
    metrics = ForceMetrics(70.0, prefix="val/")
    for lo in range(0, 7, 3):
        p = torch.tensor(PRED[lo : lo + 3], dtype=torch.float32).unsqueeze(-1)  # [B, 1] like a head's output
        t = torch.tensor(REF[lo : lo + 3], dtype=torch.float32)
        metrics.update(p, t)
    scalars = metrics.compute_scalars()
    assert set(scalars) == {"val/mae", "val/rmse", "val/percent_of_max", "val/pearson_r"}
    summary = metrics.compute_dict()
    expected = evaluate_arrays(REF, PRED, max_abs_force=70.0)
    for key in ("mae", "rmse", "percent_of_max", "pearson_r"):
        assert summary[key] == pytest.approx(expected[key], rel=1e-5)
    assert [b["n"] for b in summary["per_bin"]] == [b["n"] for b in expected["per_bin"]]
    assert summarise(metrics)["n"] == 7
    metrics.reset()
    assert metrics.n == 0 and metrics.compute_dict()["mae"] is None


def test_mismatched_sizes_error() -> None:
    with pytest.raises(ValueError, match="reference has 3 values but prediction has 2"):
        evaluate_arrays(np.zeros(3), np.zeros(2), max_abs_force=1.0)


forces = arrays(np.float64, st.integers(1, 40), elements=st.floats(-150, 150, allow_nan=False, width=32))


@settings(max_examples=40, deadline=None)
@given(ref=forces, noise=st.floats(-30, 30), seed=st.integers(0, 2**16), split=st.integers(1, 39))
def test_properties(ref: np.ndarray, noise: float, seed: int, split: int) -> None:
    rng = np.random.default_rng(seed)
    pred = ref + noise * rng.standard_normal(ref.shape)
    max_abs = float(max(np.abs(ref).max(), 1.0))
    out = evaluate_arrays(ref, pred, max_abs_force=max_abs)
    assert out["n"] == ref.size
    assert sum(b["n"] for b in out["per_bin"]) == ref.size
    assert out["mae"] <= out["rmse"] + 1e-9
    assert out["mae"] == pytest.approx(np.abs(pred - ref).mean(), abs=1e-9)
    assert out["percent_of_max"] == pytest.approx(out["mae"] / max_abs * 100, abs=1e-9)

    perfect = evaluate_arrays(ref, ref, max_abs_force=max_abs)
    assert perfect["mae"] == 0.0 and perfect["rmse"] == 0.0

    # accumulating over batches equals one pass over the concatenated arrays
    k = min(split, ref.size)
    batched = ForceMetrics(max_abs).set_dtype(torch.float64)
    for sl in (slice(0, k), slice(k, None)):
        if ref[sl].size:
            batched.update(torch.from_numpy(pred[sl]), torch.from_numpy(ref[sl]))
    acc = batched.compute_dict()
    for key in ("mae", "rmse", "percent_of_max"):
        assert acc[key] == pytest.approx(out[key], rel=1e-9, abs=1e-12)
    if out["pearson_r"] is None:
        assert acc["pearson_r"] is None or ref.size < 2
    else:
        assert acc["pearson_r"] == pytest.approx(out["pearson_r"], rel=1e-6, abs=1e-9)
    for a, b in zip(acc["per_bin"], out["per_bin"], strict=True):
        assert a["n"] == b["n"]
        if b["n"]:
            assert a["mae"] == pytest.approx(b["mae"], rel=1e-9, abs=1e-12)
            assert a["std"] == pytest.approx(b["std"], rel=1e-6, abs=1e-6)
