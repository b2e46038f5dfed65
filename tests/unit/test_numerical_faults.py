"""NaN or Inf in frames, targets, cached features or the loss: on_nan=stop names where, skip drops and counts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forcevision.data.numerics import NumericalFaultError, nonfinite_rows
from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule
from tests.conftest import tiny_recording

SPLIT = {"split": {"method": "blocked"}}


def _with(rec, **arrays):
    """``rec`` with some arrays replaced (assigning ``force`` rebuilds the cached target column)."""
    for key, value in arrays.items():
        setattr(rec, key, value)
    return rec


def _nan_target(n: int = 60, frame: int = 23, name: str = "rec-a", value: float = np.nan):
    rec = tiny_recording(n, name=name)
    force = rec.force.copy()
    force[frame, rec.force_axis] = value
    return _with(rec, force=force)


def _targets(dm: ForceDataModule, split: str) -> set[int]:
    return {int(f) for _, idx in dm.splits[split] for f in idx}


def test_nan_target_stops_naming_recording_and_frame():
    dm = ForceDataModule(SPLIT, 2, 2, ["rgb"], recordings=[tiny_recording(60, "ok"), _nan_target()])
    with pytest.raises(NumericalFaultError, match=r"recording 'rec-a' frame 23: data not finite") as err:
        dm.setup()
    assert "target force is NaN at frame 23" in str(err.value) and "on_nan=skip" in str(err.value)


def test_nan_target_skip_drops_its_window_and_counts_it():
    dm = ForceDataModule(SPLIT, 2, 2, ["rgb"], recordings=[_nan_target(value=np.inf)], on_nan="skip")
    dm.setup()
    assert 23 not in _targets(dm, "train") and {22, 24} <= _targets(dm, "train")
    assert dm.numerical_faults == {"skipped_frames": 1, "skipped_windows": 1}
    assert np.isfinite(dm.targets("train")).all()


def test_nan_in_a_depth_frame_drops_every_window_that_reads_it():
    rec = tiny_recording(60, name="deep")
    depth = rec.depth.astype(np.float32)
    depth[30, 1, 0] = np.nan
    rec = _with(rec, depth=depth)
    with pytest.raises(NumericalFaultError, match=r"recording 'deep' frame 30: .*depth is NaN at frame 30"):
        ForceDataModule(SPLIT, 2, 2, ["points"], recordings=[rec]).setup()
    dm = ForceDataModule(SPLIT, 2, 2, ["points"], recordings=[rec], on_nan="skip")
    dm.setup()
    assert not _targets(dm, "train") & {28, 29, 30, 31, 32} and {27, 33} <= _targets(dm, "train")
    assert dm.numerical_faults == {"skipped_frames": 1, "skipped_windows": 5}
    # an encoder that does not read depth is not affected
    untouched = ForceDataModule(SPLIT, 2, 2, ["rgb"], recordings=[rec])
    untouched.setup()
    assert untouched.numerical_faults["skipped_windows"] == 0


def test_nan_state_and_a_non_finite_depth_scale_are_found():
    rec = tiny_recording(40, name="st")
    state = np.zeros((40, 3), np.float32)
    state[5, 2] = np.inf
    rec = _with(rec, state=state)
    with pytest.raises(NumericalFaultError, match=r"recording 'st' frame 5: .*state is Inf at frame 5"):
        ForceDataModule(SPLIT, 2, 0, ["state"], recordings=[rec]).setup()
    rec = _with(tiny_recording(40, name="sc"), depth_scale=float("nan"))
    with pytest.raises(NumericalFaultError, match=r"recording 'sc' frame 0: .*depth_scale not finite"):
        ForceDataModule(SPLIT, 2, 0, ["depth"], recordings=[rec]).setup()


def test_nan_outside_every_window_changes_nothing():
    # frame 0 is never a target of a lookbehind-2 head, so its force is never read
    dm = ForceDataModule(SPLIT, 2, 2, ["rgb"], recordings=[_nan_target(frame=0)])
    dm.setup()
    assert dm.numerical_faults == {"skipped_frames": 0, "skipped_windows": 0}


def test_nan_feature_stops_or_is_skipped():
    def served(on_nan: str) -> ForceDataModule:
        dm = ForceDataModule(SPLIT, 2, 2, ["rgb"], recordings=[tiny_recording(60, "feat")], on_nan=on_nan)
        dm.setup()
        feats = np.full((60, 4), np.nan, np.float32)
        needed = dm.frames_needed()[0]
        feats[needed] = 1.0
        feats[12, 3] = np.nan
        dm.use_features([{"rgb": feats}])
        return dm

    with pytest.raises(
        NumericalFaultError,
        match=r"recording 'feat' frame 12: cached features not finite \(feature 'rgb' is NaN",
    ):
        served("stop")
    dm = served("skip")
    assert not _targets(dm, "train") & {10, 11, 12, 13, 14}
    assert dm.numerical_faults == {"skipped_frames": 1, "skipped_windows": 5}


def test_nonfinite_rows_is_vectorised_and_ignores_integer_arrays():
    assert not nonfinite_rows(np.zeros((5, 2, 2), np.uint16)).any()
    arr = np.zeros((5, 3), np.float32)
    arr[[1, 4], 2] = [np.nan, -np.inf]
    assert nonfinite_rows(arr).tolist() == [False, True, False, False, True]


def test_on_nan_value_is_checked():
    with pytest.raises(ValueError, match="on_nan: unknown value 'ignore'; valid: stop, skip"):
        ForceDataModule(SPLIT, 2, 2, ["rgb"], on_nan="ignore")


# -- whole runs ---------------------------------------------------------------------------------------------
FAST = ["model=single_frame_state", "debug=fast", "logger=none", "callbacks=none"]


def _inject_nan_target(monkeypatch, frame: int = 20):
    """Recordings as loaded, with the first one's target NaN at ``frame``."""
    import forcevision.lit.datamodule as datamodule

    load = datamodule.load_recordings

    def loaded(cfg):
        recordings = load(cfg)
        force = np.array(recordings[0].force)
        force[frame, recordings[0].force_axis] = np.nan
        recordings[0].force = force
        return recordings

    monkeypatch.setattr(datamodule, "load_recordings", loaded)


def test_run_stops_before_training_on_a_nan_target(compose, monkeypatch):
    from forcevision.cli.train import run

    _inject_nan_target(monkeypatch)
    fitted = []
    monkeypatch.setattr("lightning.Trainer.fit", lambda *a, **k: fitted.append(1))
    with pytest.raises(NumericalFaultError, match=r"recording 'synth-liver-0-0' frame 20: data not finite"):
        run(compose(FAST))
    assert not fitted


def test_run_with_skip_trains_and_reports_the_counts(compose, monkeypatch, tmp_path):
    from forcevision.cli.train import run

    _inject_nan_target(monkeypatch)
    metrics = run(compose([*FAST, "on_nan=skip"]))
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    faults = {"on_nan": "skip", "skipped_frames": 1, "skipped_windows": 1, "skipped_steps": 0}
    assert written["numerical_faults"] == metrics["numerical_faults"] == faults
    assert np.isfinite(written["test"]["mae"])


def _nan_loss_at(monkeypatch, call: int) -> None:
    """The ``call``-th training loss (0-based) becomes NaN."""
    original = ForceLitModule._normalised_loss
    calls = {"n": 0}

    def loss(self, batch, weighted=False):
        out = original(self, batch, weighted)
        if weighted:  # training steps only
            calls["n"] += 1
            if calls["n"] == call + 1:
                return (out[0] * float("nan"), *out[1:])
        return out

    monkeypatch.setattr(ForceLitModule, "_normalised_loss", loss)


def test_nan_loss_stops_naming_batch_and_step(compose, monkeypatch):
    from forcevision.cli.train import run

    _nan_loss_at(monkeypatch, 2)
    with pytest.raises(
        NumericalFaultError, match=r"training loss is NaN at batch 2, global step 2 \(epoch 0"
    ):
        run(compose([*FAST, "trainer.fast_dev_run=4"]))


def test_nan_loss_step_is_skipped_and_counted(compose, monkeypatch, tmp_path):
    from forcevision.cli.train import run

    _nan_loss_at(monkeypatch, 1)
    metrics = run(compose([*FAST, "trainer.fast_dev_run=4", "on_nan=skip"]))
    assert metrics["numerical_faults"]["skipped_steps"] == 1
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert written["numerical_faults"]["skipped_steps"] == 1 and np.isfinite(written["test"]["mae"])


def test_skipped_steps_survive_a_checkpoint():
    model = {
        "encoders": {"state": {"name": "state"}},
        "fusion": {"name": "concat"},
        "temporal": {"name": "single_frame"},
    }
    module = ForceLitModule(model=model, on_nan="skip")
    module.skipped_steps = 3
    checkpoint: dict = {}
    module.on_save_checkpoint(checkpoint)
    resumed = ForceLitModule(model=model, on_nan="skip")
    resumed.on_load_checkpoint(checkpoint)
    assert resumed.skipped_steps == 3
