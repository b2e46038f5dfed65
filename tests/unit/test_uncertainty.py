"""Uncertainty heads, calibrated intervals in a run's outputs and checkpoint, alarms and breakdowns (issue 14)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from forcevision.evaluation.intervals import Conformal
from forcevision.inference.checkpoint import load_checkpoint
from forcevision.models.estimator import ForceEstimator
from forcevision.runner import pipeline


def test_uncertainty_heads_are_copies_of_the_head_and_leave_the_force_alone():
    enc, fus, head = {"s": {"name": "state"}}, {"name": "concat"}, {"name": "tcn"}
    plain = ForceEstimator(enc, fus, head, seed=0)
    gauss = ForceEstimator(enc, fus, head, seed=0, uncertainty="gaussian")
    quant = ForceEstimator(enc, fus, head, seed=0, uncertainty="quantile", quantiles=[0.1, 0.9])
    assert list(gauss.uncertainty_heads) == ["log_scale"] and list(quant.uncertainty_heads) == [
        "lower",
        "upper",
    ]
    assert type(gauss.uncertainty_heads["log_scale"]) is type(gauss.temporal)
    features = {"s": torch.randn(3, 15, plain.out_dims["s"])}
    for est in (gauss, quant):
        est.load_state_dict(plain.state_dict(), strict=False)
        est.eval()
        out = est.head_outputs(features)
        torch.testing.assert_close(out["force"], plain.eval().head(features))
        assert all(v.shape == (3,) for v in out.values())
    with pytest.raises(ValueError, match="model.uncertainty"):
        ForceEstimator(enc, fus, head, uncertainty="bayes")
    with pytest.raises(ValueError, match="model.quantiles"):
        ForceEstimator(enc, fus, head, uncertainty="quantile", quantiles=[0.9, 0.1])


@pytest.mark.parametrize(
    ("uncertainty", "scale", "kind", "extra", "calibrate_on"),
    [
        ("none", None, "mondrian", [], "val"),  # the default score of a point head
        ("none", "magnitude", "magnitude", [], "val"),
        ("gaussian", None, "scaled", ["scale"], "calib"),
    ],
)
def test_a_run_calibrates_on_held_out_frames_writes_intervals_and_keeps_them_in_the_checkpoint(
    compose, uncertainty, scale, kind, extra, calibrate_on
):
    # calib: a calib split of >= 9 frames (a finite 90 % threshold) held out of the end of every val block
    held_out = ["data.split.calibration=0.5", "data.synthetic.frames=300"] if calibrate_on == "calib" else []
    cfg = compose(
        [
            "model=state_tcn",
            "debug=fast",
            "trainer.fast_dev_run=false",
            "trainer.max_epochs=2",
            "data.synthetic.frames=240",
            f"model.uncertainty={uncertainty}",
            f"intervals.calibrate_on={calibrate_on}",
            *held_out,
            *([f"intervals.scale={scale}"] if scale else []),
        ]
    )
    metrics = pipeline.run(cfg)
    out = pipeline.run_output_dir(cfg)
    intervals = metrics["intervals"]
    assert intervals["kind"] == kind and intervals["coverage"] == 0.9
    # val (the default), or the calib split, which selected nothing
    assert intervals["calibrate_on"] == intervals["calibration_split"] == calibrate_on
    assert intervals["n_calibration"] == intervals[f"n_{calibrate_on}"] == metrics[calibrate_on]["n"]
    assert metrics["split"][calibrate_on] == metrics[calibrate_on]["n"] > 0
    assert ("calib" in metrics) == (calibrate_on == "calib")  # no calib split unless one is held out
    assert (
        intervals[calibrate_on]["coverage"] >= 0.9
    )  # conformal: at least nominal on its own calibration set
    test_bins = intervals["test"]["per_bin"]  # coverage per |F| bin, with its frame count
    assert sum(b["n"] for b in test_bins) == metrics["test"]["n"]
    with open(out / "predictions.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[-2 - len(extra) :] == ["lower", "upper", *extra]
    if extra:  # ŷ ± q σ̂ with each frame's own σ̂ (a scale head stuck at its bound would give one σ̂)
        scale = np.array([float(r["scale"]) for r in rows])
        assert np.isfinite(scale).all() and (scale > 0).all() and len(np.unique(scale)) > 1
        lower, upper = Conformal.from_dict(intervals).interval(
            np.array([float(r["prediction"]) for r in rows]), scale=scale
        )
        for column, bound in (("lower", lower), ("upper", upper)):  # written rounded to 1e-6
            np.testing.assert_allclose([float(r[column]) for r in rows], bound, rtol=0, atol=1e-6)
    inside = [
        float(r["lower"]) <= float(r["reference"]) <= float(r["upper"]) for r in rows if r["split"] == "test"
    ]
    assert sum(inside) / len(inside) == pytest.approx(intervals["test"]["coverage"])
    assert json.loads((out / "metrics.json").read_text())["intervals"]["kind"] == kind
    module = load_checkpoint(out / "checkpoints" / "best.ckpt")
    assert Conformal.from_dict(module.calibration) == Conformal.from_dict(intervals)
    assert set(module.calibration) <= set(intervals)  # the fitted calibration, nothing else
    assert set(metrics["alarm"]) == {"val", "test"} | ({"calib"} if calibrate_on == "calib" else set())
    assert metrics["alarm"]["test"]["lookahead_frames"] == 7
    phases = metrics["breakdown"]["test"]["phase"]
    assert sum(v["n"] for v in phases.values()) == metrics["test"]["n"]
    assert (out / "figures" / "alarms.png").is_file()


def test_stream_and_predict_give_the_checkpoints_interval(compose, tmp_path):
    """The calibration saved in the checkpoint reaches the streaming predictor and forcevision.cli.predict."""
    from forcevision.inference.backends import TorchBackend
    from forcevision.inference.predict import window_predictions
    from forcevision.inference.stream import StreamingPredictor, recording_frame

    cfg = compose(
        [
            "model=state_tcn",
            "debug=fast",
            "trainer.fast_dev_run=false",
            "trainer.max_epochs=1",
            "data.synthetic.frames=200",
            "model.uncertainty=gaussian",
        ]
    )
    pipeline.run(cfg)
    module = load_checkpoint(pipeline.run_output_dir(cfg) / "checkpoints" / "best.ckpt")
    assert module.calibration["kind"] == "scaled"
    parts = pipeline.assemble(cfg)
    rec = parts.datamodule.recordings[0]
    stream = StreamingPredictor(TorchBackend(module))
    outputs = [p for i in range(40) if (p := stream.push(recording_frame(rec, i))) is not None]
    assert outputs and all(p.lower < p.force < p.upper for p in outputs)
    widths = {round(p.upper - p.lower, 6) for p in outputs}
    assert len(widths) > 1  # scaled by the head's σ, not a constant ± q
    served = parts.datamodule
    served.splits = {"all": [(0, served.splits["test"][0][1])]}
    windows = window_predictions(module, served, torch.device("cpu"))
    assert windows["lower"].shape == windows["force"].shape
    assert (windows["lower"] < windows["force"]).all() and (windows["force"] < windows["upper"]).all()
