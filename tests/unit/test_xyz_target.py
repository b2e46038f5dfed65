"""The 3-axis target (issue 14): axis heads, per-axis loss, vector metrics, outputs, checkpoint round trip."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import torch

from forcevision.evaluation.vector_metrics import angle_errors_deg, vector_report
from forcevision.inference.checkpoint import load_checkpoint
from forcevision.models.estimator import ForceEstimator
from forcevision.runner import pipeline
from forcevision.synth.physics import lateral_drag


def test_angle_errors_of_known_vectors():
    ref = np.array([[0, 0, -10.0], [0, 0, -10.0], [10.0, 0, 0], [1.0, 1.0, 0]])
    pred = np.array([[0, 0, -20.0], [10.0, 0, -10.0], [-10.0, 0, 0], [0, 0, 5.0]])
    np.testing.assert_allclose(angle_errors_deg(ref, pred), [0.0, 45.0, 180.0, 90.0], atol=1e-9)


def test_vector_report_scores_axes_magnitude_and_angle_above_the_threshold():
    rng = np.random.default_rng(0)
    ref = np.column_stack([rng.normal(0, 2, 200), rng.normal(0, 2, 200), -np.abs(rng.normal(0, 20, 200))])
    pred = ref + np.array([1.0, -2.0, 0.5])  # a constant offset per axis
    got = vector_report(ref, pred, angle_above_n=10.0)
    assert [got["per_axis"][a]["mae"] for a in "xyz"] == pytest.approx([1.0, 2.0, 0.5])
    assert got["per_axis"]["x"]["pearson_r"] == pytest.approx(1.0)
    mag = np.abs(np.linalg.norm(pred, axis=1) - np.linalg.norm(ref, axis=1)).mean()
    assert got["magnitude"]["mae"] == pytest.approx(mag)
    above = np.linalg.norm(ref, axis=1) > 10.0
    assert got["angle"]["n"] == int(above.sum()) > 0
    assert got["angle"]["median_deg"] == pytest.approx(float(np.median(angle_errors_deg(ref, pred)[above])))
    perfect = vector_report(ref, ref)
    assert perfect["magnitude"]["mae"] == 0.0 and perfect["angle"]["p90_deg"] == pytest.approx(0.0, abs=1e-6)
    none_above = vector_report(ref * 0.0 + 1.0, ref * 0.0 + 1.0, angle_above_n=10.0)
    assert none_above["angle"]["n"] == 0 and none_above["angle"]["median_deg"] is None
    with pytest.raises(ValueError, match="angle_above_n"):
        vector_report(ref, pred, angle_above_n=-1.0)


def test_lateral_drag_is_zero_out_of_contact_and_grows_with_load_and_speed():
    v = np.array([[[0.01, 0.0], [0.02, 0.0], [0.02, 0.0], [0.02, -0.02]]])
    load = np.array([[0.0, 10.0, 40.0, 40.0]])
    drag = lateral_drag(load, v)
    assert drag.shape == (1, 4, 2)
    assert np.all(drag[0, 0] == 0.0)  # no contact, no drag
    assert drag[0, 2, 0] == pytest.approx(4.0 * drag[0, 1, 0])  # 4× the load, 4× the drag
    assert drag[0, 3, 1] < 0 < drag[0, 3, 0]  # along the motion
    assert math.isclose(drag[0, 1, 0], 2.0 * 10.0 * 0.02)
    assert np.all(lateral_drag(-load, v) == 0.0)  # a negative (adhesive) load drags nothing


def test_xyz_adds_one_head_per_tangential_axis_and_leaves_the_z_head_alone():
    enc, fus, head = {"s": {"name": "state"}}, {"name": "concat"}, {"name": "tcn"}
    plain = ForceEstimator(enc, fus, head, seed=0)
    xyz = ForceEstimator(enc, fus, head, seed=0, target="xyz")
    assert list(xyz.axis_heads) == ["force_x", "force_y"] and not plain.axis_heads
    assert type(xyz.axis_heads["force_x"]) is type(xyz.temporal)
    features = {"s": torch.randn(3, 15, plain.out_dims["s"])}
    xyz.load_state_dict(plain.state_dict(), strict=False)
    out = xyz.eval().head_outputs(features)
    torch.testing.assert_close(out["force"], plain.eval().head(features))
    assert set(out) == {"force", "force_x", "force_y"} and all(v.shape == (3,) for v in out.values())
    seq = xyz.axis_sequence({"s": torch.randn(1, 40, plain.out_dims["s"])})
    assert set(seq) == {"force_x", "force_y"} and seq["force_x"].shape == (1, 40 - 15 + 1)
    with pytest.raises(ValueError, match="model.target"):
        ForceEstimator(enc, fus, head, target="xy")


def test_an_xyz_run_reports_axes_magnitude_angle_beside_baselines_and_round_trips(compose, capsys):
    cfg = compose(
        [
            "model=state_tcn",
            "debug=fast",
            "trainer.fast_dev_run=false",
            "trainer.max_epochs=3",
            "data.synthetic.frames=240",
            "model.target=xyz",
        ]
    )
    metrics = pipeline.run(cfg)
    test = metrics["test"]
    xyz = test["xyz"]
    assert xyz["per_axis"]["z"]["mae"] == pytest.approx(test["mae"], rel=1e-5)  # z is the force head's
    assert xyz["n"] == test["n"] and xyz["angle"]["above_n"] == 10.0
    for baseline in ("median", "nearest_frame"):
        assert metrics["baselines"][baseline]["test"]["xyz"]["n"] == test["n"]
    out = pipeline.run_output_dir(cfg)
    with open(out / "predictions.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {"reference_x", "reference_y", "prediction_x", "prediction_y"} <= set(rows[0])
    test_rows = [r for r in rows if r["split"] == "test"]
    err_x = np.mean([abs(float(r["prediction_x"]) - float(r["reference_x"])) for r in test_rows])
    assert err_x == pytest.approx(xyz["per_axis"]["x"]["mae"], rel=1e-4)
    assert "test xyz: MAE x/y/z" in capsys.readouterr().out
    module = load_checkpoint(next((out / "checkpoints").glob("best*.ckpt")))
    assert module.estimator.target == "xyz" and module.targets.tangential_std is not None
    torch.testing.assert_close(module.tangential_std, torch.tensor(module.targets.tangential_std))


def test_xyz_needs_staged_training(compose):
    cfg = compose(["model=state_tcn", "debug=fast", "model.target=xyz", "train_mode=end_to_end"])
    with pytest.raises(ValueError, match="model.target=xyz needs train_mode=staged"):
        pipeline.run(cfg)


@pytest.mark.slow  # trains a ResNet18 model, then eval and predict: ~45 s; the default suite is at its budget
def test_eval_and_predict_of_an_xyz_checkpoint_agree_on_the_tangential_forces(tmp_path):
    """A 3-axis checkpoint: forcevision.cli.eval scores x, y, z from it, and predict's sequence pass writes the
    same x and y forces (force_x_n, force_y_n) as eval's per-window predictions, within 1e-5 N."""
    from forcevision.cli import eval as fv_eval
    from forcevision.cli.predict import run as predict_run
    from forcevision.cli.train import run as train_run
    from forcevision.data.store import write_store
    from forcevision.synth.generate import generate_recordings
    from tests.conftest import compose_train

    train = [
        "model=rgb_tcn",
        "model/encoder@model.encoders.rgb=resnet18",
        "debug=fast",
        "trainer.fast_dev_run=false",
        "trainer.max_epochs=1",
        "logger=none",
        "model.target=xyz",
        f"paths.cache_dir={tmp_path / 'cache'}",
    ]
    train_run(compose_train(train, tmp_path / "train"))
    ckpt = tmp_path / "train" / "checkpoints" / "best.ckpt"
    rec = generate_recordings(n_recordings=1, frames=64, rgb_size=64, depth_size=48)[0]
    store = write_store(rec, tmp_path / "store" / rec.name)
    evaluated = fv_eval.run(
        compose_train(
            [f"ckpt_path={ckpt}", f"data.root={store}", "data.split=all"], tmp_path / "eval", "eval"
        )
    )
    assert evaluated["all"]["xyz"]["n"] == evaluated["all"]["n"] == 64 - 14
    predict_run(
        compose_train([f"ckpt_path={ckpt}", f"source={store}", "overlay=false"], tmp_path / "p", "predict")
    )
    with open(tmp_path / "eval" / "predictions.csv") as fh:
        expected = {int(r["frame"]): r for r in csv.DictReader(fh)}
    with open(tmp_path / "p" / "predictions.csv") as fh:
        got = {int(r["frame"]): r for r in csv.DictReader(fh) if r["force_n"]}
    assert set(got) == set(expected)
    for axis in ("x", "y"):
        diff = max(
            abs(float(got[f][f"force_{axis}_n"]) - float(expected[f][f"prediction_{axis}"])) for f in got
        )
        assert diff <= 1e-5
