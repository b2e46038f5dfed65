"""Interop: a plain MP4 + force CSV pair ingested into an RGB-only store, and point clouds exported to PLY."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from forcevision.cli.ingest import main as ingest_main
from forcevision.cli.ply import main as ply_main
from forcevision.data.features import recording_fingerprint
from forcevision.data.formats.force_log import ForceLogError, detect_time_unit, read_force_log
from forcevision.data.formats.video_csv import VideoCsvFormatError, frame_times_ns, read_video_csv
from forcevision.data.frames import PointCloudSpec, frame_inputs
from forcevision.data.ingest import ingest
from forcevision.data.ply import PlyError, export_ply, frame_cloud, frame_list, read_ply, write_ply
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.store import open_store
from forcevision.runner.composition import recording_summaries

N_FRAMES, FPS, SIZE = 20, 25.0, (32, 24)  # video: 20 frames at 25 fps → every 40 ms, 0..760 ms
CSV_RATE, CSV_ROWS, CSV_OFFSET_MS = 100.0, 60, 3  # force: 100 Hz from 3 ms → 3..593 ms
MS = 1_000_000


def make_video(path: Path) -> Path:
    """An mp4v video of flat grey frames, frame i at level 10 * i (so the decoded order is checkable)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, SIZE)
    assert writer.isOpened()
    for i in range(N_FRAMES):
        writer.write(np.full((SIZE[1], SIZE[0], 3), 10 * i, np.uint8))
    writer.release()
    return path


def csv_times_ms() -> np.ndarray:
    return CSV_OFFSET_MS + np.arange(CSV_ROWS) * (1000 / CSV_RATE)


def force_of_row(k: np.ndarray | int) -> np.ndarray:
    k = np.asarray(k, dtype=np.float64)
    return np.stack([0.01 * k, 0 * k, -0.1 * k], axis=-1).astype(np.float32)


def write_csv(
    path: Path, header: str = "time,fx,fy,fz", unit: str = "s", rows: list[str] | None = None
) -> Path:
    """The force log: a time column in ``unit`` at 100 Hz (4× the video's rate), force = f(row index)."""
    scale = {"s": 1e-3, "ms": 1.0, "us": 1e3, "ns": 1e6}[unit]
    if rows is None:
        rows = []
        for k, t in enumerate(csv_times_ms()):
            stamp = f"{t * scale:.4f}" if unit == "s" else str(int(round(t * scale)))
            fx, fy, fz = force_of_row(k)
            rows.append(f"{stamp},{fx:.4f},{fy:.4f},{fz:.4f}")
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


@pytest.fixture
def pair(tmp_path: Path) -> tuple[Path, Path]:
    src = tmp_path / "src"
    src.mkdir()
    return make_video(src / "clip.mp4"), write_csv(src / "force.csv")


def expected_rows(start_ms: float, tolerance_ms: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Kept frames and, for each, the index of the nearest CSV row within tolerance."""
    frame_ms = start_ms + np.arange(N_FRAMES) * 1000 / FPS
    dist = np.abs(frame_ms[:, None] - csv_times_ms()[None, :])
    nearest = dist.argmin(axis=1)
    ok = dist[np.arange(N_FRAMES), nearest] <= tolerance_ms
    return np.flatnonzero(ok), nearest[ok]


# -- MP4 + CSV ingest -----------------------------------------------------------------------------
def test_mp4_and_csv_become_an_rgb_only_store_matched_to_the_nearest_row(pair, tmp_path):
    video, csv = pair
    out, summary = ingest(
        "video_csv", video, tmp_path / "store", force_csv=str(csv), video_start=0, show=False
    )
    rec = open_store(out)
    frames, rows = expected_rows(start_ms=0)
    assert len(frames) == 16 and frames.tolist() == list(range(16))  # frames after 603 ms have no force
    assert len(rec) == summary["frames_kept"] == 16 and summary["frames_in"] == N_FRAMES
    assert summary["dropped"]["no_force_within_tolerance"] == 4
    np.testing.assert_array_equal(rec.force, force_of_row(rows))
    assert rows[:3].tolist() == [0, 4, 8]  # 0 ms → row at 3 ms, 40 ms → 43 ms, …
    np.testing.assert_array_equal(rec.t, frames * 40 * MS)
    assert rec.depth.shape == (16, 0, 0) and rec.rgb.shape == (16, SIZE[1], SIZE[0], 3)
    levels = rec.rgb.reshape(16, -1).mean(axis=1)
    np.testing.assert_allclose(levels, 10 * frames, atol=4.5)  # the right frames in order (lossy mp4v)
    sync = rec.meta["sync"]
    assert sync["error_ms_max"] == pytest.approx(7.0) and sync["error_ms_p50"] == pytest.approx(3.0)
    notes = " | ".join(sync["notes"])
    assert "time column 'time' read as s (auto: median row interval 0.01 s = 100 Hz)" in notes
    assert "frame times: container presentation times; video_start: given: 0 s" in notes
    assert rec.meta["format"] == "video_csv" and rec.meta["has_depth"] is False
    assert rec.meta["force_columns"] == {"x": "fx", "y": "fy", "z": "fz"}
    # the store holds it, compositions see no depth, and the feature cache can key it
    assert recording_summaries({"root": str(out)})[0].modalities == frozenset({"rgb"})
    assert len(recording_fingerprint(rec)) == 24
    assert frame_inputs(rec, np.arange(2), ["rgb"], PointCloudSpec())["rgb"].shape == (2, 3, SIZE[1], SIZE[0])


def test_csv_start_aligns_the_first_frame_with_the_first_row(pair, tmp_path):
    video, csv = pair
    rec = read_video_csv(video.parent, video_start="csv_start")  # the folder: its one video and one CSV
    frames, rows = expected_rows(start_ms=CSV_OFFSET_MS)
    assert csv.name == Path(rec.meta["force_csv"]).name and len(rec) == len(frames)
    np.testing.assert_array_equal(rec.force, force_of_row(rows))
    assert rec.meta["sync"]["error_ms_p50"] == 0.0  # every frame on a row but the last: 603 ms, 10 ms past
    assert rec.meta["sync"]["error_ms_max"] == pytest.approx(10.0) and len(rec) == 16
    assert rec.t[0] == CSV_OFFSET_MS * MS and rec.name == "clip"


@pytest.mark.parametrize(
    ("values", "column", "unit"),
    [
        (np.arange(50) * 0.01, "time", "s"),  # 100 Hz from 0, seconds
        (np.arange(50) * 1.0, "t", "ms"),  # 1 kHz, milliseconds
        (np.arange(50) * 2000.0, "t", "us"),  # 500 Hz, microseconds
        (np.arange(50) * 5e6, "stamp", "ns"),  # 200 Hz, nanoseconds from 0
        (1e9 + np.arange(50) * 1e6, "stamp", "ns"),  # ns from 1 s: not Unix seconds (1e6 s apart)
        (1.7e9 + np.arange(50) * 1.0, "timestamp", "s"),  # Unix seconds at 1 Hz
        (1.7e12 + np.arange(50) * 200.0, "timestamp", "ms"),  # Unix ms at 5 Hz
        (1.7e18 + np.arange(50) * 1e8, "%time", "ns"),  # Unix ns (rostopic %time) at 10 Hz
        (np.arange(50) * 1.0, "time_s", "s"),  # the name's suffix wins over the interval
    ],
)
def test_time_unit_auto_detection(values, column, unit):
    assert detect_time_unit(values, column)[0] == unit


@pytest.mark.parametrize("unit", ["ms", "us", "ns"])
def test_the_same_log_in_another_unit_gives_the_same_store(pair, tmp_path, unit):
    video, _ = pair
    csv = write_csv(tmp_path / f"force_{unit}.csv", header="t,fx,fy,fz", unit=unit)
    rec = read_video_csv(video, force_csv=str(csv), video_start=0)
    assert rec.meta["time_unit"] == unit
    np.testing.assert_array_equal(rec.force, force_of_row(expected_rows(start_ms=0)[1]))


def test_ros_export_columns_and_a_single_force_column(tmp_path, pair):
    video, _ = pair
    epoch = 1_700_000_000_000_000_000
    rows = [
        f"{epoch + int(t * MS) + 500},{k},{epoch + int(t * MS)},base,0.5,0.25,{-k / 10}"
        for k, t in enumerate(csv_times_ms())
    ]
    header = "%time,field.header.seq,field.header.stamp,field.header.frame_id,field.wrench.force.x,field.wrench.force.y,field.wrench.force.z"
    ros = write_csv(tmp_path / "wrench.csv", header=header, rows=rows)
    log = read_force_log(ros)
    assert log.time_column == "field.header.stamp" and log.time_unit == "ns"  # the sensor's stamp, not %time
    assert log.force_columns == {
        "x": "field.wrench.force.x",
        "y": "field.wrench.force.y",
        "z": "field.wrench.force.z",
    }
    rec = read_video_csv(video, force_csv=str(ros), video_start=epoch)
    np.testing.assert_allclose(rec.force[:, 2], -expected_rows(0)[1] / 10, atol=1e-6)
    single = write_csv(
        tmp_path / "z.csv",
        header="Time;Force",
        rows=[f"{t / 1000:.3f};{-k / 10}" for k, t in enumerate(csv_times_ms())],
    )
    rec = read_video_csv(video, force_csv=str(single), video_start=0)  # ;-separated, one column → z
    assert rec.meta["force_columns"] == {"x": None, "y": None, "z": "Force"}
    assert (rec.force[:, :2] == 0).all() and rec.force[1, 2] == pytest.approx(-0.4)


def test_frame_times_from_the_container_or_from_fps(pair):
    video, _ = pair
    times, how = frame_times_ns(video)
    assert (
        how == "container presentation times" and (np.diff(times) == 40 * MS).all() and len(times) == N_FRAMES
    )
    times, how = frame_times_ns(video, fps=50)
    assert how == "frame index / 50 fps" and (np.diff(times) == 20 * MS).all()


# -- errors name the file and line ---------------------------------------------------------------
def test_bad_row_is_named_and_skippable(pair, tmp_path):
    video, _ = pair
    lines = write_csv(tmp_path / "ok.csv").read_text().splitlines()
    lines[4] = "abc,0,0,0"
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(ForceLogError, match=rf"{bad}, line 5: time 'abc' \(column time\) is not a number"):
        read_video_csv(video, force_csv=str(bad))
    rec = read_video_csv(video, force_csv=str(bad), on_error="skip", video_start=0)
    assert rec.meta["sync"]["dropped_bad_force_row"] == 1 and len(rec) == 16


def test_missing_time_column_lists_the_columns_found(pair, tmp_path):
    video, _ = pair
    csv = write_csv(tmp_path / "when.csv", header="when,fx,fy,fz")
    with pytest.raises(ForceLogError) as err:
        read_video_csv(video, force_csv=str(csv))
    text = str(err.value)
    assert str(csv) in text and "no time column" in text and "['when', 'fx', 'fy', 'fz']" in text
    assert "time_column=" in text
    with pytest.raises(ForceLogError, match=r"no time column 'clock' \(time_column=\); its columns"):
        read_video_csv(video, force_csv=str(csv), time_column="clock")
    rec = read_video_csv(video, force_csv=str(csv), time_column="when", video_start=0)
    assert rec.meta["time_column"] == "when" and len(rec) == 16


def test_non_monotonic_times_name_the_line(pair, tmp_path):
    video, _ = pair
    lines = write_csv(tmp_path / "ok.csv").read_text().splitlines()
    lines[6], lines[7] = lines[7], lines[6]
    back = tmp_path / "back.csv"
    back.write_text("\n".join(lines) + "\n")
    with pytest.raises(VideoCsvFormatError, match=rf"non-monotonic force stamp at {back} line 8"):
        read_video_csv(video, force_csv=str(back))


def test_no_overlap_between_video_and_csv_names_both(pair):
    video, csv = pair
    with pytest.raises(VideoCsvFormatError) as err:
        read_video_csv(video, force_csv=str(csv), video_start=100)
    text = str(err.value)
    assert f"video {video} and force CSV {csv} do not overlap in time" in text
    assert (
        "the video spans 100..100.76 s" in text and "spans 0.003..0.593 s" in text and "video_start=" in text
    )


def test_cli_ingests_a_pair_and_names_a_bad_option(pair, tmp_path, capsys):
    video, csv = pair
    run = f"hydra.run.dir={tmp_path / 'run'}"
    args = ["format=video_csv", f"source={video}", f"force_csv={csv}", f"out={tmp_path / 's'}", run]
    assert ingest_main([*args, "time_unit=s", "video_start=csv_start", "force_columns=[fx,fy,fz]"]) == 0
    assert "video_csv / nearest" in capsys.readouterr().out and len(open_store(tmp_path / "s")) == 16
    assert ingest_main([*args, "time_unit=minutes"]) == 1
    assert "time_unit: must be auto, ns, us, ms, s; got 'minutes'" in capsys.readouterr().err


# -- PLY -----------------------------------------------------------------------------------------
def test_ply_round_trips_points_and_colours_exactly(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 3)).astype(np.float32)
    col = rng.integers(0, 256, size=(500, 3), dtype=np.uint8)
    path = write_ply(tmp_path / "cloud.ply", pts, col, comments=["frame 3"])
    data = path.read_bytes()
    header, body = data.split(b"end_header\n", 1)
    assert header.decode().splitlines() == [
        "ply",
        "format binary_little_endian 1.0",
        "comment frame 3",
        "element vertex 500",
        "property float x",
        "property float y",
        "property float z",
        "property uchar red",
        "property uchar green",
        "property uchar blue",
    ]
    parsed = np.frombuffer(body, dtype=[("xyz", "<f4", 3), ("rgb", "u1", 3)])  # an independent reader
    assert len(body) == 500 * 15
    np.testing.assert_array_equal(parsed["xyz"], pts)
    np.testing.assert_array_equal(parsed["rgb"], col)
    back, back_col = read_ply(path)
    np.testing.assert_array_equal(back, pts)
    np.testing.assert_array_equal(back_col, col)
    write_ply(path, pts[:10])  # replaced in place, no colours, no temporary file left
    assert read_ply(path)[1] is None and len(read_ply(path)[0]) == 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cloud.ply"]
    with pytest.raises(PlyError, match="1 points are not finite"):
        write_ply(tmp_path / "nan.ply", np.array([[0, 0, np.nan]], np.float32))
    with pytest.raises(PlyError, match=r"points must be \[N, 3\]"):
        write_ply(tmp_path / "bad.ply", np.zeros((4, 2)))
    assert not (tmp_path / "nan.ply").exists()


def depth_recording(name: str = "cam") -> Recording:
    """Three 6×8 frames: a tilted plane with a hole (0 = invalid), colours varying by pixel."""
    v, u = np.mgrid[0:6, 0:8]
    depth = np.stack([(600 + 5 * u + 3 * v + i).astype(np.uint16) for i in range(3)])
    depth[:, 0, 0] = 0
    rgb = np.stack(
        [np.stack([20 * u, 30 * v, np.full_like(u, 40 * i)], -1).astype(np.uint8) for i in range(3)]
    )
    return Recording(
        name=name,
        rgb=rgb,
        depth=depth,
        force=np.zeros((3, 3), np.float32),
        t=np.arange(3, dtype=np.int64),
        intrinsics=Intrinsics(10.0, 11.0, 4.0, 3.0),
        depth_scale=0.001,
    )


def test_ply_export_writes_the_encoders_points_and_the_full_cloud(tmp_path):
    rec = depth_recording()
    spec = PointCloudSpec(n=16)
    paths = export_ply(rec, [0, 2], tmp_path / "enc", "encoder", spec)
    assert [p.name for p in paths] == ["cam_000000.ply", "cam_000002.ply"]
    seen = frame_inputs(rec, np.array([2]), ["points"], spec)["points"][0]  # what PointNet is fed
    np.testing.assert_array_equal(read_ply(paths[1])[0], seen)
    pts, col = frame_cloud(rec, 1, "full")
    assert pts.shape == (47, 3) and col.shape == (47, 3)  # 48 pixels, one without depth
    z = rec.depth[1].reshape(-1)[1:] * 0.001
    np.testing.assert_allclose(pts[:, 2], z, rtol=1e-6)
    np.testing.assert_allclose(pts[0], [(1 - 4) * z[0] / 10, (0 - 3) * z[0] / 11, z[0]], rtol=1e-6)
    np.testing.assert_array_equal(col, rec.rgb[1].reshape(-1, 3)[1:])
    with pytest.raises(ValueError, match="frame 3 is out of range 0..2 of 'cam'"):
        export_ply(rec, [3], tmp_path / "x")


def test_ply_cli_on_a_store_and_on_an_rgb_only_one(pair, tmp_path, capsys):
    from forcevision.data.store import write_store

    write_store(depth_recording(), tmp_path / "stores" / "cam")
    run = f"hydra.run.dir={tmp_path / 'run'}"
    out = tmp_path / "clouds"
    assert ply_main([f"source={tmp_path / 'stores'}", f"out={out}", "frames=[0,2]", "cloud=full", run]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["cam_000000.ply", "cam_000002.ply"]
    assert f"ply: {out}" in capsys.readouterr().out
    assert read_ply(out / "cam_000002.ply")[1] is not None
    video, csv = pair
    ingest("video_csv", video, tmp_path / "rgb_only", force_csv=str(csv), show=False)
    assert ply_main([f"source={tmp_path / 'rgb_only'}", f"out={tmp_path / 'none'}", run]) == 1
    assert "recording 'clip' has no depth frames" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()
    assert ply_main([f"source={tmp_path / 'stores'}", f"out={out}", "frame=[0]", run]) == 1
    assert "frame: unknown key; did you mean frames?" in capsys.readouterr().err
    assert ply_main(["--help"]) == 0
    assert "cloud: encoder" in capsys.readouterr().out


def test_frames_option_takes_one_index_or_a_list():
    assert frame_list(None) is None and frame_list(3) == [3] and frame_list([0, 10]) == [0, 10]
    for bad in ("all", [1.5], [], [True]):
        with pytest.raises(ValueError, match="frames: expected a frame index or a list of them"):
            frame_list(bad)
