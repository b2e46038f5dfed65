"""The synthetic benchmark written in each raw layout as a lab records it, ingested back: the ground truth of
every ingest path (issue 27). Lossless layouts give the in-memory recording back exactly (RGB, depth, force,
the robot state the models read, intrinsics, calibration) and the main job trained on them gives the same
metrics; the MP4 of video_csv comes back within the codec's error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from forcevision.data.formats.kinematics import KinematicsLogError
from forcevision.data.ingest import ingest
from forcevision.data.store import open_store
from forcevision.synth.generate import generate_recordings
from forcevision.synth.layouts import (
    LabClock,
    camera_from_robot,
    ingest_options,
    shaft_quaternions,
    write_layout,
)
from tests.conftest import compose_train

SMALL = {"n_recordings": 1, "frames": 24, "rgb_size": 48, "depth_size": 40, "n_tools": 2}
#: mean absolute RGB error (0..255) the MP4 (mp4v) codec may leave on the synthetic frames
VIDEO_MEAN_ABS_RGB = 6.0


def _ingest_layout(rec, layout: str, root: Path, **write) -> object:
    source = write_layout(rec, root / "raw", layout, **write)
    options = ingest_options(layout, rec, source)
    fmt, src = options.pop("format"), options.pop("source")
    store, _ = ingest(fmt, src, root / "store" / rec.name, show=False, **options)
    return open_store(store)


def _assert_same_recording(got, rec) -> None:
    np.testing.assert_array_equal(got.rgb, rec.rgb)
    np.testing.assert_array_equal(got.depth, rec.depth)
    np.testing.assert_array_equal(got.force, rec.force)
    np.testing.assert_array_equal(got.t, rec.t)
    assert got.intrinsics == rec.intrinsics and got.depth_scale == rec.depth_scale
    n = rec.state.shape[1]
    assert got.meta["state_fields"][:n] == rec.meta["state_fields"]
    np.testing.assert_array_equal(got.state[:, :n], rec.state)
    for key in ("origin", "axes"):
        np.testing.assert_array_equal(
            np.asarray(got.meta["camera_from_specimen"][key]),
            np.asarray(rec.meta["camera_from_specimen"][key]),
        )


@pytest.fixture(scope="module")
def small_recording():
    return generate_recordings(**SMALL)[0]


def test_the_shaft_quaternion_has_the_axis_as_minus_z():
    axis = np.array([[0.3, -0.4, 0.866], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    from forcevision.data.rotations import quaternion_axis

    np.testing.assert_allclose(quaternion_axis(shaft_quaternions(axis), "-z"), axis, atol=1e-12)


@pytest.mark.parametrize("layout", ["store", "folder", "rosbag-1", "rosbag-2"])
def test_a_lossless_layout_ingests_back_to_the_in_memory_recording(small_recording, layout, tmp_path):
    rec = small_recording
    if layout == "store":
        got = open_store(write_layout(rec, tmp_path, "store"))
    else:
        if layout.startswith("rosbag"):
            pytest.importorskip("rosbags", reason="format=rosbag needs the optional 'rosbags' package")
        name, _, version = layout.partition("-")
        got = _ingest_layout(rec, name, tmp_path, **({"ros_version": int(version)} if version else {}))
        report = got.meta["kinematics"]
        assert report["rate_hz"] == pytest.approx(4 * 30.0, rel=0.1)  # the log runs at another rate …
        assert report["velocity"] == "log" and report["frames_nan"] == 0  # … on a clock 37 ms ahead
        assert got.meta["calibration_source"].endswith("calibration.json")
    _assert_same_recording(got, rec)


def test_a_log_read_without_its_clock_offset_is_refused_not_misread(small_recording, tmp_path):
    """The log starts 37 ms after the first frame on its own clock: without the offset the first frame has
    no kinematics, and ingest says so (naming the offset option) instead of storing a shifted trajectory."""
    rec = small_recording
    source = write_layout(rec, tmp_path / "raw", "folder")
    options = ingest_options("folder", rec, source)
    options["kinematics"] = {**options["kinematics"], "offset_ms": 0}
    fmt, src = options.pop("format"), options.pop("source")
    with pytest.raises(KinematicsLogError, match=r"kinematics\.csv.*outside the kinematics log.*offset_ms"):
        ingest(fmt, src, tmp_path / "store", show=False, **options)
    assert not (tmp_path / "store").exists()


def test_video_csv_comes_back_within_the_codec_error(small_recording, tmp_path):
    rec = small_recording
    got = _ingest_layout(rec, "video_csv", tmp_path)
    assert got.rgb.shape == rec.rgb.shape and got.depth.size == 0
    err = np.abs(got.rgb.astype(np.int16) - rec.rgb.astype(np.int16)).mean()
    assert err <= VIDEO_MEAN_ABS_RGB, err
    np.testing.assert_array_equal(got.force, rec.force)  # the force log is lossless


def test_the_calibration_file_maps_robot_points_as_the_meta_does(small_recording):
    rec = small_recording
    pose = rec.meta["camera_from_specimen"]
    p = np.array([0.01, -0.02, 0.005])
    expected = np.asarray(pose["origin"]) + p @ np.asarray(pose["axes"])
    np.testing.assert_allclose(camera_from_robot(rec)[:3] @ np.append(p, 1.0), expected, atol=1e-15)


def test_unknown_layout_is_named(small_recording, tmp_path):
    with pytest.raises(ValueError, match=r"layout: unknown layout 'hdf5'.*folder"):
        write_layout(small_recording, tmp_path, "hdf5")


def test_lab_clock_rates_are_what_the_written_logs_hold(small_recording, tmp_path):
    clock = LabClock(kinematics_per_frame=5, kinematics_offset_ms=-12.0, force_per_frame=3)
    source = write_layout(small_recording, tmp_path, "folder", clock=clock)
    kin_rows = (source / "kinematics.csv").read_text().strip().splitlines()
    force_rows = (source / "force.csv").read_text().strip().splitlines()
    n = len(small_recording)
    assert len(kin_rows) - 1 == (n - 1) * 5 + 1 and len(force_rows) - 1 == (n - 1) * 3 + 1
    first = int(kin_rows[1].split(",")[0])
    assert first == int(small_recording.t[0]) - 12_000_000


TRAIN_SMALL = {"n_recordings": 2, "frames": 120, "rgb_size": 64, "depth_size": 48, "held_out": 0}
QUICK = ["experiment=contact_tcn_ensemble_liver", "model.members=1", "trainer.max_epochs=2", "logger=none"]


def _train(tmp_path: Path, name: str, overrides: list[str]) -> dict:
    from forcevision.cli.train import run

    out = tmp_path / name
    cfg = compose_train([*QUICK, *overrides, f"paths.cache_dir={tmp_path / name / 'cache'}"], out)
    run(cfg)
    return json.loads((out / "metrics.json").read_text())


def test_the_main_job_on_ingested_folders_gives_the_in_memory_metrics(tmp_path):
    """``experiment=contact_tcn_ensemble_liver data.root=<stores>``: a lab's own store runs the main job,
    and from a folder layout (kinematics CSV at another rate and clock, calibration file) its metrics are
    the in-memory run's."""
    synthetic = [f"data.synthetic.{k}={v}" for k, v in TRAIN_SMALL.items()]
    in_memory = _train(tmp_path, "memory", synthetic)
    for rec in generate_recordings(preset="liver", **TRAIN_SMALL):
        _ingest_layout(rec, "folder", tmp_path / "lab")
    ingested = _train(tmp_path, "lab_run", [f"data.root={tmp_path / 'lab' / 'store'}"])
    for split in ("val", "test"):
        for key in ("mae", "pearson_r"):
            assert ingested[split][key] == pytest.approx(in_memory[split][key], rel=1e-6), (split, key)
    assert ingested["baselines"]["median"]["test"]["mae"] == pytest.approx(
        in_memory["baselines"]["median"]["test"]["mae"], rel=1e-9
    )


def test_ingest_estimates_the_calibration_a_folder_lacks(tmp_path):
    """``ingest … calibration=estimate``: a lab without a hand-eye calibration gets one registered from the
    tool tips in its depth frames, within 1° and 2 mm of the truth, with the evidence in meta.json."""
    from forcevision.data.handeye import rotation_error_deg

    rec = generate_recordings(n_recordings=1, frames=150)[0]
    source = write_layout(rec, tmp_path / "raw", "folder")
    options = ingest_options("folder", rec, source)
    options["calibration"] = "estimate"
    # what a lab knows of its tool: the tip's radius, and that its kinematics give the tip's lowest point
    options["estimate"] = {"tip_radius": rec.meta["tool_radius"], "kinematic_point": "bottom"}
    fmt, src = options.pop("format"), options.pop("source")
    store, summary = ingest(fmt, src, tmp_path / "store", show=False, **options)
    got = open_store(store)
    assert got.meta["calibration_source"] == "estimate" and "estimate" in summary["robot"]
    evidence = got.meta["calibration_estimate"]
    assert evidence["inliers"] >= 30 and evidence["residual_mm"] <= 2.0
    est, true = got.meta["camera_from_specimen"], rec.meta["camera_from_specimen"]
    rot = rotation_error_deg(np.asarray(est["axes"]), np.asarray(true["axes"]))
    shift_mm = 1000 * np.linalg.norm(np.asarray(est["origin"]) - np.asarray(true["origin"]))
    assert rot <= 1.0 and shift_mm <= 2.0, (rot, shift_mm)


def test_estimate_without_kinematics_is_refused(small_recording, tmp_path):
    source = write_layout(small_recording, tmp_path / "raw", "folder")
    with pytest.raises(ValueError, match=r"calibration=estimate .* give the robot's log"):
        ingest("folder", source, tmp_path / "store", show=False, calibration="estimate")
    assert not (tmp_path / "store").exists()


def test_synth_writes_a_stereo_endoscope_layout_whose_printed_command_ingests_it(tmp_path, capsys):
    """``synth layout=stereo``: left/right eyes and stereo.yaml (no depth); the ingest line it prints reads
    the recording back with the depth computed from the pair, the robot state and the calibration."""
    from forcevision.cli.synth import main as synth_main

    out = tmp_path / "raw"
    assert (
        synth_main(
            [f"out={out}", "layout=stereo", "n_recordings=1", "frames=12", "rgb_size=96", "quiet=true"]
        )
        == 0
    )
    line = next(x.strip() for x in capsys.readouterr().out.splitlines() if "ingest format=stereo" in x)
    args = dict(a.split("=", 1) for a in line.split()[4:])
    source = Path(args.pop("source"))
    assert {p.name for p in source.iterdir()} >= {"left", "right", "stereo.yaml", "force.csv"}
    assert not (source / "depth").exists()
    options = {"name": args.pop("name"), "calibration": args.pop("calibration")}
    options["kinematics"] = {"csv": args.pop("kinematics.csv")}
    store, _ = ingest(args.pop("format"), source, Path(args.pop("out")), show=False, **options)
    assert not args, f"unread ingest arguments {args}"
    got = open_store(store)
    assert len(got) == 12 and got.depth.shape[1:] == got.rgb.shape[1:3]
    assert (got.depth > 0).mean() > 0.5  # depth from the pair over most of the frame
    assert got.meta["state_fields"][:3] == ["x0", "y0", "z0"] and "camera_from_specimen" in got.meta
