"""Unit tests of forcevision.evaluation.metrics against hand computations in numpy, plus property tests."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from forcevision.evaluation.metrics import (
    BIN_COLUMNS,
    BIN_KEYS,
    SUMMARY_KEYS,
    ForceBinStats,
    ForceMetrics,
    default_bin_edges,
    evaluate_arrays,
    inverse_bin_weights,
    summarise,
)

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
            assert a["bias"] == pytest.approx(b["bias"], rel=1e-9, abs=1e-9)
            assert a["mean_abs_force"] == pytest.approx(b["mean_abs_force"], rel=1e-9, abs=1e-9)
            if b["relative_bias"] is None:
                assert a["relative_bias"] is None
            else:
                assert a["relative_bias"] == pytest.approx(b["relative_bias"], rel=1e-9, abs=1e-9)


def test_per_bin_signed_bias_of_an_under_reached_press() -> None:
    """Presses are negative: −50 N predicted as −40 N is bias +10 N but relative bias −0.2 (under-reach)."""
    out = evaluate_arrays(np.array([-50.0, -10.0]), np.array([-40.0, -10.0]), max_abs_force=65.0)
    assert [tuple(b) for b in out["per_bin"]] == [BIN_KEYS] * 4  # key order of every entry
    low, mid, big, top = out["per_bin"]
    assert (big["lo"], big["hi"], big["n"]) == (40.0, 60.0, 1)
    assert big["bias"] == pytest.approx(10.0)
    assert big["mean_abs_force"] == pytest.approx(50.0)
    assert big["relative_bias"] == pytest.approx(-0.2)
    assert big["mae"] == pytest.approx(10.0)
    assert low["bias"] == 0.0 and low["mean_abs_force"] == pytest.approx(10.0) and low["relative_bias"] == 0.0
    for empty in (mid, top):
        assert empty["n"] == 0
        assert all(empty[k] is None for k in ("mae", "std", "bias", "mean_abs_force", "relative_bias"))
    json.dumps(out)


def test_per_bin_bias_on_the_mixed_example() -> None:
    out = evaluate_arrays(REF, PRED, max_abs_force=70.0)
    b0, b1, b2, b3 = out["per_bin"]
    # [0,20): ref 0, 5, -12 → pred 1, 2, -10; signed +1, -3, +2; along the force: 0, -3, -2
    assert b0["bias"] == pytest.approx(0.0)
    assert b0["mean_abs_force"] == pytest.approx(17.0 / 3)
    assert b0["relative_bias"] == pytest.approx((-5.0 / 3) / (17.0 / 3))
    # [20,40): ref 25, -33 → pred 30, -30; signed +5, +3; along the force +5, -3
    assert b1["bias"] == pytest.approx(4.0)
    assert b1["mean_abs_force"] == pytest.approx(29.0)
    assert b1["relative_bias"] == pytest.approx(1.0 / 29.0)
    assert b2["bias"] is None and b2["relative_bias"] is None
    # [60,80): ref 60, 70 → pred 45, 80; signed -15, +10
    assert b3["bias"] == pytest.approx(-2.5)
    assert b3["mean_abs_force"] == pytest.approx(65.0)
    assert b3["relative_bias"] == pytest.approx(-2.5 / 65.0)


def test_relative_bias_is_none_when_every_reference_is_zero() -> None:
    out = evaluate_arrays(np.zeros(3), np.array([1.0, -2.0, 4.0]), max_abs_force=10.0)
    b0 = out["per_bin"][0]
    assert b0["n"] == 3 and b0["bias"] == pytest.approx(1.0) and b0["mean_abs_force"] == 0.0
    assert b0["relative_bias"] is None


def test_bin_stats_compute_columns_and_sum_states() -> None:
    stats = ForceBinStats([0.0, 20.0, 40.0, 60.0]).set_dtype(torch.float64)
    stats.update(torch.tensor([-40.0, 12.0]), torch.tensor([-50.0, 10.0]))
    rows = stats.compute()
    assert rows.shape == (5, len(BIN_COLUMNS))
    n, mae, std, bias, mean_abs, rel = rows[3].tolist()  # the [40, 60) slot
    assert (n, mae, std, bias, mean_abs, rel) == pytest.approx((1, 10, 0, 10, 50, -0.2))
    for name in ("count", "sum_abs", "sum_sq", "sum_signed", "sum_directed", "sum_abs_ref"):
        assert stats._reductions[name] is not None  # summed across DDP processes
        assert name in stats._defaults


def test_per_bin_error_plot_shows_bias(tmp_path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from forcevision.evaluation import plots

    out = evaluate_arrays(REF, PRED, max_abs_force=70.0)
    fig = plots.per_bin_error(out["per_bin"], title="test split")
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    heights = [p.get_height() for p in ax.patches]
    assert len(heights) == 6  # 3 non-empty bins × (MAE, bias)
    assert heights[3:] == pytest.approx([0.0, 4.0, -2.5])  # the bias bars, signed
    assert any("bias" in t.get_text() for t in ax.get_legend().get_texts())
    assert plots.save(fig, tmp_path / "per_bin_error.png").stat().st_size > 0
    # entries without bias (an older metrics.json) still plot, MAE only
    old = [{k: b[k] for k in ("lo", "hi", "n", "mae", "std")} for b in out["per_bin"]]
    fig_old = plots.per_bin_error(old)
    assert len(fig_old.axes[0].patches) == 3
    # an underflow bin (lo = None) is labelled, not a formatting error
    under = evaluate_arrays(REF, PRED, max_abs_force=70.0, bin_edges=[10.0, 30.0, 50.0])
    labels = [t.get_text() for t in plots.per_bin_error(under["per_bin"]).axes[0].get_xticklabels()]
    assert labels[0].startswith("−∞–10") and labels[-1].startswith("50–∞")
    import matplotlib.pyplot as plt

    plt.close("all")


def test_inverse_bin_weights_favour_rare_bins_with_mean_one() -> None:
    forces = np.r_[np.full(90, -5.0), np.full(9, -30.0), [-62.0]]  # bins 0, 1, (2 empty), 3
    w = inverse_bin_weights(forces, bin_width=20.0, max_weight=10.0)
    assert len(w) == 4  # floor(62 / 20) + 1 bins, the last holds the largest force
    per_sample = np.array(w)[(np.abs(forces) // 20).astype(int)]
    assert per_sample.mean() == pytest.approx(1.0)
    assert w[0] < w[1] < w[3]
    assert max(w) <= 10.0 + 1e-12
    # equal total weight per bin until the cap binds: c / count with sum_b min(c, 10·count_b) = 100
    assert w == pytest.approx([0.5, 5.0, 10.0, 10.0])
    uncapped = inverse_bin_weights(forces, bin_width=20.0, max_weight=1e6)
    assert uncapped[0] * 90 == pytest.approx(uncapped[1] * 9) == pytest.approx(uncapped[3] * 1)
    assert np.array(uncapped)[(np.abs(forces) // 20).astype(int)].mean() == pytest.approx(1.0)
    assert inverse_bin_weights(forces, 20.0, max_weight=1.0)[:2] == pytest.approx([1.0, 1.0])
    assert inverse_bin_weights(np.full(4, 3.0), 20.0) == [1.0]


def test_inverse_bin_weights_errors() -> None:
    with pytest.raises(ValueError, match="at least one"):
        inverse_bin_weights(np.array([]), 20.0)
    with pytest.raises(ValueError, match="bin_width"):
        inverse_bin_weights(np.ones(3), 0.0)
    with pytest.raises(ValueError, match="max_weight"):
        inverse_bin_weights(np.ones(3), 20.0, max_weight=0.5)
    with pytest.raises(ValueError, match="NaN"):
        inverse_bin_weights(np.array([1.0, np.nan]), 20.0)


@settings(max_examples=40, deadline=None)
@given(ref=forces, noise=st.floats(-30, 30), seed=st.integers(0, 2**16))
def test_bias_properties(ref: np.ndarray, noise: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    pred = ref + noise + rng.standard_normal(ref.shape)
    out = evaluate_arrays(ref, pred, max_abs_force=float(max(np.abs(ref).max(), 1.0)))
    idx = np.floor(np.abs(ref) / 20.0).astype(int)
    for i, b in enumerate(out["per_bin"]):
        sel = idx == i
        assert b["n"] == int(sel.sum())
        if not b["n"]:
            continue
        err = pred[sel] - ref[sel]
        assert b["bias"] == pytest.approx(err.mean(), abs=1e-9)
        assert b["mean_abs_force"] == pytest.approx(np.abs(ref[sel]).mean(), abs=1e-9)
        if b["mean_abs_force"] > 0:
            along = (np.sign(ref[sel]) * err).mean() / np.abs(ref[sel]).mean()
            assert b["relative_bias"] == pytest.approx(along, rel=1e-9, abs=1e-9)
    total_signed = sum(b["bias"] * b["n"] for b in out["per_bin"] if b["n"])
    assert total_signed / ref.size == pytest.approx((pred - ref).mean(), abs=1e-9)
