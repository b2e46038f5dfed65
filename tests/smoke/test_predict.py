"""forcevision.cli.predict: force on a video, a frame folder or a recording, with or without a force sensor."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from forcevision.evaluation import overlay
from tests.conftest import LIVER_SAMPLE, compose_train, requires_shared

REPO = Path(__file__).resolve().parents[2]
#: a tiny RGB-only model (ResNet18 → TCN, 7 frames before and after) trained in seconds
RGB_TRAIN = [
    "model=rgb_tcn",
    "model/encoder@model.encoders.rgb=resnet18",
    "debug=fast",
    "trainer.fast_dev_run=false",
    "trainer.max_epochs=1",
    "logger=none",
]
#: a tiny depth model (PointNet on points → TCN)
PC_TRAIN = ["model=pc_tcn", *RGB_TRAIN[2:]]
#: the training data of debug=fast, as generator arguments
FAST_DATA = {"n_recordings": 1, "frames": 64, "rgb_size": 64, "depth_size": 48}
HALF_WINDOW = 7


def _train(overrides: list[str], out: Path) -> Path:
    from forcevision.cli.train import run

    run(compose_train([*overrides, f"paths.cache_dir={out / 'cache'}"], out))
    return out / "checkpoints" / "best.ckpt"


@pytest.fixture(scope="module")
def rgb_ckpt(tmp_path_factory) -> Path:
    return _train(RGB_TRAIN, tmp_path_factory.mktemp("rgb"))


@pytest.fixture(scope="module")
def pc_ckpt(tmp_path_factory) -> Path:
    return _train(PC_TRAIN, tmp_path_factory.mktemp("pc"))


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    """The debug=fast training recording, as a store (lossless frames, with forces)."""
    from forcevision.data.store import write_store
    from forcevision.synth.generate import generate_recordings

    rec = generate_recordings(**FAST_DATA)[0]
    return Path(write_store(rec, tmp_path_factory.mktemp("store") / rec.name))


def _write_video(path: Path, frames_rgb: np.ndarray, fps: float) -> Path:
    h, w = frames_rgb.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    assert writer.isOpened()
    for frame in frames_rgb:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def _read_video(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return frames


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _predict(overrides: list[str], out: Path) -> dict:
    from forcevision.cli.predict import run

    return run(compose_train(overrides, out, config_name="predict"))


def _eval_all(ckpt: Path, root: Path, out: Path) -> dict[int, float]:
    from forcevision.cli import eval as fv_eval

    fv_eval.run(
        compose_train([f"ckpt_path={ckpt}", f"data.root={root}", "data.split=all"], out, config_name="eval")
    )
    return {int(r["frame"]): float(r["prediction"]) for r in _rows(out / "predictions.csv")}


def _check_video_outputs(out: Path, frames: int, size: tuple[int, int], fps: float) -> list[dict[str, str]]:
    rows = _rows(out / "predictions.csv")
    # no forces: no reference column; the checkpoint's calibrated interval (intervals.coverage) as two columns
    assert list(rows[0]) == ["frame", "time_s", "force_n", "lower_n", "upper_n"]
    bounded = [r for r in rows if r["force_n"]]
    assert all(float(r["lower_n"]) <= float(r["force_n"]) <= float(r["upper_n"]) for r in bounded)
    assert [int(r["frame"]) for r in rows] == list(range(frames))
    assert [float(r["time_s"]) for r in rows] == pytest.approx([i / fps for i in range(frames)], abs=1e-6)
    empty = [int(r["frame"]) for r in rows if r["force_n"] == ""]
    assert empty == [*range(HALF_WINDOW), *range(frames - HALF_WINDOW, frames)]  # no full window
    assert all(np.isfinite(float(r["force_n"])) for r in rows if r["force_n"])
    assert (out / "force_over_time.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    written = _read_video(out / "overlay.mp4")
    assert len(written) == frames and {f.shape for f in written} == {(*size, 3)}
    assert not (out / "metrics.json").exists()  # nothing to score without forces
    return rows


def test_video_without_forces_gets_a_row_per_frame_a_plot_and_an_overlay(rgb_ckpt, store, tmp_path):
    """A video made from synthetic frames, through the command line's main (out defaults to the run dir)."""
    from forcevision.cli.predict import main
    from forcevision.data.store import open_store

    rec = open_store(store)
    video = _write_video(tmp_path / "clip.mp4", np.asarray(rec.rgb), fps=25.0)
    run_dir = tmp_path / "run"
    code = main([f"ckpt_path={rgb_ckpt}", f"source={video}", "threshold_n=1.5", f"hydra.run.dir={run_dir}"])
    assert code == 0
    _check_video_outputs(run_dir, len(rec), rec.rgb.shape[1:3], fps=25.0)


@requires_shared
def test_video_of_the_shared_liver_sample(rgb_ckpt, tmp_path):
    from forcevision.inference.sources import detect_source

    files = [LIVER_SAMPLE / "rgbimage1-1" / f"data{i}.png" for i in range(1, 61)]
    frames = np.stack([cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB) for f in files])
    video = _write_video(tmp_path / "liver.avi", frames, fps=30.0)
    assert detect_source(video).kind == "video"
    out = tmp_path / "out"
    result = _predict([f"ckpt_path={rgb_ckpt}", f"source={video}", f"out={out}"], tmp_path / "run")
    assert result["n_frames"] == 60 and result["n_predicted"] == 60 - 2 * HALF_WINDOW
    _check_video_outputs(out, 60, frames.shape[1:3], fps=30.0)


def test_prediction_on_a_recording_equals_eval(rgb_ckpt, store, tmp_path):
    """Lossless frames with forces: predict's trace is eval's (data.split=all), and it scores it the same."""
    expected = _eval_all(rgb_ckpt, store, tmp_path / "eval")
    result = _predict([f"ckpt_path={rgb_ckpt}", f"source={store}", "overlay=false"], tmp_path / "predict")
    rows = _rows(tmp_path / "predict" / "predictions.csv")
    assert list(rows[0]) == ["frame", "time_s", "force_n", "lower_n", "upper_n", "reference_n"]
    got = {int(r["frame"]): float(r["force_n"]) for r in rows if r["force_n"]}
    assert set(got) == set(expected) and len(got) == FAST_DATA["frames"] - 2 * HALF_WINDOW
    assert max(abs(got[f] - expected[f]) for f in got) <= 1e-5
    metrics = json.loads((tmp_path / "predict" / "metrics.json").read_text())
    evaluated = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["all"]["n"] == evaluated["all"]["n"]
    assert metrics["all"]["mae"] == pytest.approx(evaluated["all"]["mae"], abs=1e-5)
    assert metrics["max_abs_force"] == evaluated["max_abs_force"]
    assert metrics["baselines"]["median"]["all"]["mae"] == pytest.approx(
        evaluated["baselines"]["median"]["all"]["mae"]
    )
    assert result["metrics"]["all"]["n"] == metrics["all"]["n"]
    assert not (tmp_path / "predict" / "overlay.mp4").exists()


def test_frame_folder_with_depth_equals_eval_on_the_recording(pc_ckpt, store, tmp_path):
    """PNG frames and 16-bit depth PNGs (numbered without zero padding) feed a points checkpoint."""
    from forcevision.data.store import open_store

    rec = open_store(store)
    frames, depth = tmp_path / "frames", tmp_path / "depth"
    frames.mkdir()
    depth.mkdir()
    for i in range(len(rec)):  # frame2.png sorts before frame10.png
        cv2.imwrite(str(frames / f"frame{i}.png"), cv2.cvtColor(np.asarray(rec.rgb[i]), cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(depth / f"depth{i}.png"), np.asarray(rec.depth[i]))
    intr = rec.intrinsics
    camera = {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "depth_scale": rec.depth_scale}
    (depth / "camera.json").write_text(json.dumps(camera))
    expected = _eval_all(pc_ckpt, store, tmp_path / "eval")
    overrides = [f"ckpt_path={pc_ckpt}", f"source={frames}", f"depth={depth}", "overlay=false"]
    _predict(overrides, tmp_path / "predict")
    rows = _rows(tmp_path / "predict" / "predictions.csv")
    assert float(rows[1]["time_s"]) == pytest.approx(
        1 / 30, abs=1e-6
    )  # a frame folder without fps=: 30 frames/s
    got = {int(r["frame"]): float(r["force_n"]) for r in rows if r["force_n"]}
    assert set(got) == set(expected)
    assert max(abs(got[f] - expected[f]) for f in got) <= 1e-5


def test_depth_checkpoint_on_an_rgb_video_fails_before_reading_or_encoding(
    pc_ckpt, store, tmp_path, monkeypatch, capsys
):
    from forcevision.cli import predict
    from forcevision.data.store import open_store
    from forcevision.inference import sources
    from forcevision.runner import predict as predict_run

    def forbidden(*args, **kwargs):
        raise AssertionError("frames were read or encoded before the checkpoint's needs were checked")

    for module, name in ((sources, "read_video"), (sources, "count_frames"), (predict_run, "serve_features")):
        monkeypatch.setattr(module, name, forbidden)
    video = _write_video(tmp_path / "clip.mp4", np.asarray(open_store(store).rgb[:20]), fps=25.0)
    with pytest.raises(ValueError, match=r"ckpt_path: checkpoint .*best.ckpt' needs depth and points input"):
        _predict([f"ckpt_path={pc_ckpt}", f"source={video}"], tmp_path / "run")
    assert predict.main([f"ckpt_path={pc_ckpt}", f"source={video}", f"hydra.run.dir={tmp_path / 'r2'}"]) == 1
    err = capsys.readouterr().err
    assert "predict failed: ckpt_path:" in err and "pointnet" in err and "give depth=" in err
    assert not (tmp_path / "r2" / "predictions.csv").exists()


def test_help_lists_the_options(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCEVISION_OFFLINE": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "forcevision.cli.predict", "--help"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("usage: python -m forcevision predict ")
    for option in ("ckpt_path: ???", "source: ???", "out: null", "threshold_n: null", "depth:", "fps:"):
        assert option in proc.stdout, option
    assert "hydra.run.dir=DIR" in proc.stdout and list(tmp_path.iterdir()) == []


def test_source_errors_name_the_key(rgb_ckpt, store, tmp_path):
    from forcevision.inference.sources import detect_source

    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="source: .*notes.txt' is a file but not a video"):
        detect_source(tmp_path / "notes.txt")
    with pytest.raises(FileNotFoundError, match="source: .*nowhere' is neither a file nor a folder"):
        detect_source(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="source: .*empty' is not a video file, a folder of PNG/JPG frames"):
        _predict([f"ckpt_path={rgb_ckpt}", f"source={tmp_path / 'empty'}"], tmp_path / "r1")
    with pytest.raises(ValueError, match="fps: source .* is a recording"):
        _predict([f"ckpt_path={rgb_ckpt}", f"source={store}", "fps=25"], tmp_path / "r2")
    two = tmp_path / "two"
    for name in ("a", "b"):
        shutil.copytree(store, two / name)
    with pytest.raises(ValueError, match=r"source: .*two' holds 2 recordings .*; pick one with recording="):
        _predict([f"ckpt_path={rgb_ckpt}", f"source={two}"], tmp_path / "r4")
    with pytest.raises(ValueError, match="recording: 'nope' is not in source"):
        _predict([f"ckpt_path={rgb_ckpt}", f"source={two}", "recording=nope"], tmp_path / "r5")
    with pytest.raises(ValueError, match="threshold_n: must be a positive number"):
        _predict([f"ckpt_path={rgb_ckpt}", f"source={store}", "threshold_n=-3"], tmp_path / "r3")


# -- the overlay --------------------------------------------------------------------------------
def test_draw_overlay_keeps_the_frame_and_colours_the_bar_by_the_threshold():
    frame = np.full((48, 64, 3), 100, np.uint8)
    history = np.r_[np.full(10, np.nan), np.linspace(-4, 4, 30)]
    calm = overlay.draw_overlay(frame, -2.0, history, threshold=5.0, max_force=10.0)
    alarm = overlay.draw_overlay(frame, -6.0, history, threshold=5.0, max_force=10.0)
    none = overlay.draw_overlay(frame, None, history, threshold=None, max_force=10.0)
    assert calm.shape == frame.shape and calm.dtype == np.uint8 and (frame == 100).all()  # input untouched

    def count(img: np.ndarray, colour: tuple[int, int, int]) -> int:
        return int((img[:, -8:] == np.array(colour, np.uint8)).all(-1).sum())  # the bar, at the right

    # the bar filled to |F| / max_force: green below the threshold, red at or above it (the 1-pixel
    # threshold mark across the bar is red in both)
    assert count(calm, overlay.BAR_COLOUR) > 0 and count(alarm, overlay.BAR_COLOUR) == 0
    assert count(alarm, overlay.ALARM_COLOUR) > 2 * count(calm, overlay.ALARM_COLOUR) > 0
    assert count(alarm, overlay.ALARM_COLOUR) > count(calm, overlay.BAR_COLOUR)  # 6 N fills more than 2 N
    assert count(none, overlay.BAR_COLOUR) == count(none, overlay.ALARM_COLOUR) == 0  # no window: empty bar
    with pytest.raises(ValueError, match="max_force must be a positive"):
        overlay.draw_overlay(frame, 1.0, history, threshold=None, max_force=0.0)


def test_history_window_scrolls_from_the_start():
    forces = np.arange(6, dtype=float)
    assert np.isnan(overlay.history_window(forces, 1, 4)[:2]).all()
    assert overlay.history_window(forces, 1, 4)[2:].tolist() == [0.0, 1.0]
    assert overlay.history_window(forces, 5, 3).tolist() == [3.0, 4.0, 5.0]


def test_overlay_falls_back_to_mjpg_avi_with_a_warning(tmp_path, monkeypatch):
    monkeypatch.setattr(overlay, "CODECS", (("ZZZZ", ".mp4"), ("MJPG", ".avi")))  # no such mp4 codec
    frames = np.zeros((5, 32, 48, 3), np.uint8)
    forces = np.array([np.nan, 1.0, 2.0, 3.0, np.nan])
    with pytest.warns(RuntimeWarning, match="writing .*overlay.avi"):
        path = overlay.write_overlay_video(tmp_path / "overlay.mp4", frames, forces, 10.0, 2.5, 4.0)
    assert path == tmp_path / "overlay.avi" and not (tmp_path / "overlay.mp4").exists()
    written = _read_video(path)
    assert len(written) == 5 and written[0].shape == (32, 48, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["overlay.avi"]  # no temporary file left
