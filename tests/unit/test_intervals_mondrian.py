"""Mondrian (per-bin) split-conformal intervals (issue 14): the training forces' rest / contact edge, coverage
in each bin when the calibration and test mixes of the bins differ, and the saved calibration."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from forcevision.evaluation.intervals import (
    Conformal,
    calibrate_rows,
    interval_metrics,
    otsu_edge,
    rest_contact_edges,
)
from forcevision.runner.events import interval_bins


def _regimes(rng: np.random.Generator, n: int, rest_share: float) -> tuple[np.ndarray, np.ndarray]:
    """Exchangeable frames of two regimes: rest (ŷ ≈ 2 N, errors ~0.5 N) and presses (ŷ 20–60 N, errors
    ~6 N); ``rest_share`` of them at rest."""
    rest = rng.random(n) < rest_share
    yhat = np.where(rest, rng.normal(2.0, 0.3, n), rng.uniform(20.0, 60.0, n))
    y = yhat + rng.normal(0.0, np.where(rest, 0.5, 6.0))
    return y, yhat


def test_otsu_edge_splits_rest_from_contact_forces():
    rng = np.random.default_rng(0)
    forces = np.concatenate([rng.normal(2.0, 0.2, 700), -rng.uniform(15.0, 80.0, 300)])
    edge = otsu_edge(forces)
    assert 3.0 < edge < 15.0  # between the rest forces (about 2 N) and the presses (15 N and more)
    assert otsu_edge(np.array([1.0, 1.0, 50.0])) == pytest.approx(np.expm1(0.5 * (np.log(2) + np.log(51))))
    with pytest.raises(ValueError, match="two distinct"):
        otsu_edge(np.full(10, 2.0))


def test_per_bin_thresholds_cover_each_regime_where_the_pooled_one_does_not():
    """Calibrated on 30 % rest frames, tested on 65 % (the val block holds the presses): in each bin the
    Mondrian interval covers about 90 %, and so overall; the pooled one over-covers rest and under-covers
    the presses, so its overall coverage moves with the mix."""
    rng = np.random.default_rng(1)
    mondrian, pooled = [], []
    for _ in range(100):
        yc, pc = _regimes(rng, 400, 0.30)
        yt, pt = _regimes(rng, 2000, 0.65)
        rest = np.abs(pt) < 10.0
        for fitted, out in (
            (Conformal.fit(yc, pc, 0.9, bin_edges=[10.0]), mondrian),
            (Conformal.fit(yc, pc, 0.9), pooled),
        ):
            lo, hi = fitted.interval(pt)
            inside = (yt >= lo) & (yt <= hi)
            out.append((inside[rest].mean(), inside[~rest].mean(), inside.mean()))
    m_rest, m_contact, m_all = np.mean(mondrian, axis=0)
    p_rest, p_contact, p_all = np.mean(pooled, axis=0)
    assert 0.88 <= m_rest <= 0.93 and 0.88 <= m_contact <= 0.93 and 0.88 <= m_all <= 0.93
    assert p_rest > 0.99 and p_contact < 0.88
    assert p_all > 0.93  # the test block's extra rest frames lift the pooled coverage off nominal


def test_a_bin_with_too_few_frames_takes_the_pooled_threshold():
    rng = np.random.default_rng(2)
    yhat = np.concatenate([np.full(200, 2.0), np.full(3, 40.0)])  # 3 frames: too few for a 90 % rank
    y = yhat + rng.normal(0.0, 1.0, len(yhat))
    fitted = Conformal.fit(y, yhat, 0.9, bin_edges=[10.0])
    assert fitted.bin_n == (200, 3)
    assert fitted.bin_q[1] == fitted.q and np.isfinite(fitted.q)
    lo, hi = fitted.interval(np.array([2.0, -40.0]))  # the bin is of |ŷ|: a -40 N press is a press
    assert hi[0] - lo[0] == pytest.approx(2 * fitted.bin_q[0])
    assert hi[1] - lo[1] == pytest.approx(2 * fitted.q)


def test_mondrian_calibration_round_trips_through_plain_values():
    rng = np.random.default_rng(3)
    y, yhat = _regimes(rng, 500, 0.5)
    fitted = Conformal.fit(y, yhat, 0.9, bin_edges=[5.0, 30.0])
    assert fitted.kind == "mondrian" and len(fitted.bin_q) == 3 and sum(fitted.bin_n) == 500
    values = json.loads(json.dumps(fitted.to_dict()))  # metrics.json and the checkpoint hold plain values
    restored = Conformal.from_dict(values)
    assert restored == fitted
    np.testing.assert_array_equal(restored.interval(yhat)[0], fitted.interval(yhat)[0])
    with pytest.raises(ValueError, match="bin_edges"):
        Conformal.from_dict({**values, "bin_q": values["bin_q"][:2]})
    for bad in ([30.0, 5.0], [float("nan")]):  # [] is one bin (below)
        with pytest.raises(ValueError, match="intervals.bins"):
            Conformal.fit(y, yhat, 0.9, bin_edges=bad)


def test_calibrate_rows_writes_per_bin_intervals_and_bins_come_from_the_training_forces():
    rng = np.random.default_rng(4)
    rows = []
    for split, share in (("val", 0.3), ("test", 0.7)):
        y, yhat = _regimes(rng, 300, share)
        rows += [{"split": split, "reference": a, "prediction": b} for a, b in zip(y, yhat, strict=True)]
    fitted, report = calibrate_rows(rows, 0.9, bin_edges=[10.0])
    assert fitted.kind == "mondrian" and set(report) == {"val", "test"}
    row = rows[-1]
    width = float(row["upper"]) - float(row["lower"])
    assert width == pytest.approx(2 * fitted.bin_q[int(abs(row["prediction"]) >= 10.0)], abs=1e-5)
    test = [r for r in rows if r["split"] == "test"]
    got = interval_metrics(
        np.array([r["reference"] for r in test]),
        np.array([float(r["lower"]) for r in test]),
        np.array([float(r["upper"]) for r in test]),
    )
    assert got["coverage"] == pytest.approx(report["test"]["coverage"])

    train = np.concatenate([np.full(70, 2.0), np.full(30, -45.0)])
    dm = SimpleNamespace(targets=lambda split: {"train": train}[split])  # only the training forces are read
    assert interval_bins(None, dm) == [pytest.approx(otsu_edge(train))]
    assert interval_bins([5, 20.5], dm) == [5.0, 20.5]
    for bad in ("otsu", []):  # a list of edges, or null for the training forces' split
        with pytest.raises(ValueError, match="intervals.bins"):
            interval_bins(bad, dm)


def test_training_forces_without_a_rest_contact_split_give_one_bin_with_a_warning():
    """A quick check's few training frames (or a recording without contact) can hold one force value only:
    the default Mondrian interval then has one bin, the pooled threshold, and says so."""
    assert rest_contact_edges(np.full(10, 2.0)) == [] and rest_contact_edges(np.array([2.0, -2.0])) == []
    assert rest_contact_edges(np.array([1.0, 1.0, 50.0])) == [otsu_edge(np.array([1.0, 1.0, 50.0]))]
    with pytest.raises(ValueError, match="otsu_edge"):  # a NaN force is an error, not one bin
        rest_contact_edges(np.array([np.nan, 2.0, 2.0]))
    dm = SimpleNamespace(targets=lambda split: {"train": np.zeros(12)}[split])
    with pytest.warns(UserWarning, match="no rest / contact split"):
        assert interval_bins(None, dm) == []
    rng = np.random.default_rng(3)
    y, yhat = rng.normal(0, 5, 200), rng.normal(0, 5, 200)
    one_bin = Conformal.fit(y, yhat, 0.9, bin_edges=[])
    plain = Conformal.fit(y, yhat, 0.9)
    assert one_bin.kind == "mondrian" and one_bin.bin_q == (plain.q,) == (one_bin.q,)
    assert np.allclose(one_bin.interval(yhat), plain.interval(yhat))
    assert Conformal.from_dict(one_bin.to_dict()) == one_bin


def test_a_mondrian_run_saves_its_bins_and_the_stream_uses_them(compose):
    """intervals.scale=mondrian end to end: the edge from the training forces in metrics.json, the same
    calibration in the checkpoint, and the streaming predictor's half-width is its bin's threshold."""
    from forcevision.inference.backends import TorchBackend
    from forcevision.inference.checkpoint import load_checkpoint
    from forcevision.inference.stream import StreamingPredictor, recording_frame
    from forcevision.runner import pipeline

    cfg = compose(
        [
            "model=state_tcn",
            "debug=fast",
            "trainer.fast_dev_run=false",
            "trainer.max_epochs=1",
            "data.synthetic.frames=240",
            "intervals.scale=mondrian",
        ]
    )
    metrics = pipeline.run(cfg)
    intervals = metrics["intervals"]
    parts = pipeline.assemble(cfg)
    assert intervals["kind"] == "mondrian"
    assert intervals["bin_edges"] == [pytest.approx(otsu_edge(parts.datamodule.targets("train")))]
    assert sum(intervals["bin_n"]) == intervals["n_calibration"] == metrics["val"]["n"]
    module = load_checkpoint(pipeline.run_output_dir(cfg) / "checkpoints" / "best.ckpt")
    fitted = Conformal.from_dict(module.calibration)
    assert fitted.to_dict() == {k: intervals[k] for k in fitted.to_dict()}
    stream = StreamingPredictor(TorchBackend(module))
    rec = parts.datamodule.recordings[0]
    outputs = [p for i in range(40) if (p := stream.push(recording_frame(rec, i))) is not None]
    assert outputs
    for p in outputs:
        half = fitted.bin_q[int(abs(p.force) >= fitted.bin_edges[0])]
        assert p.upper - p.lower == pytest.approx(2 * half, rel=1e-5)
