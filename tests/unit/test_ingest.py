"""Ingest of folder and video sources written by the test, bad inputs, and the Hydra CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from forcevision.cli.ingest import main
from forcevision.data.formats.folder import FolderFormatError
from forcevision.data.formats.video import VideoFormatError
from forcevision.data.ingest import ingest
from forcevision.data.store import open_store

N = 6
MS = 1_000_000
CAMERA = {"fx": 300.0, "fy": 301.0, "cx": 8.0, "cy": 6.0, "depth_scale": 0.001}


def frames_rgb() -> np.ndarray:
    """Smooth RGB frames (so a lossy codec stays close), uint8 [N,12,16,3]."""
    y, x = np.mgrid[0:12, 0:16]
    out = np.empty((N, 12, 16, 3), dtype=np.uint8)
    for i in range(N):
        out[i, ..., 0] = 10 * x + 5 * i
        out[i, ..., 1] = 15 * y
        out[i, ..., 2] = 40 + 20 * i
    return out


def frames_depth() -> np.ndarray:
    return (np.arange(N * 12 * 16, dtype=np.uint16).reshape(N, 12, 16) + 600).astype(np.uint16)


def write_common(root: Path, depth: np.ndarray) -> None:
    (root / "depth").mkdir(parents=True)
    for i, d in enumerate(depth):
        cv2.imwrite(str(root / "depth" / f"{i:04d}.png"), d)
    (root / "camera.json").write_text(json.dumps(CAMERA))
    # frames at 33.3 ms; force at 1 kHz-ish every 5 ms, offset 1 ms → nearest error ≤ 2.5 ms
    lines = ["frame,t_ns"] + [f"{i},{1_000_000_000 + i * 33_333_333}" for i in range(N)]
    (root / "frames.csv").write_text("\n".join(lines) + "\n")
    st = 1_000_000_000 + MS + np.arange(0, 200) * 5 * MS
    rows = ["t_ns,fx,fy,fz"] + [
        f"{s},{k * 0.01:.4f},{-k * 0.02:.4f},{-k * 0.1:.4f}" for k, s in enumerate(st)
    ]
    (root / "force.csv").write_text("\n".join(rows) + "\n")


def expected_force() -> np.ndarray:
    ft = 1_000_000_000 + np.arange(N) * 33_333_333
    st = 1_000_000_000 + MS + np.arange(0, 200) * 5 * MS
    k = np.abs(ft[:, None] - st[None, :]).argmin(axis=1)
    return np.stack([k * 0.01, -k * 0.02, -k * 0.1], axis=1).astype(np.float32)


def make_folder(root: Path) -> Path:
    write_common(root, frames_depth())
    (root / "rgb").mkdir()
    for i, im in enumerate(frames_rgb()):
        cv2.imwrite(str(root / "rgb" / f"{i:04d}.png"), cv2.cvtColor(im, cv2.COLOR_RGB2BGR))
    return root


def make_video(root: Path) -> Path:
    write_common(root, frames_depth())
    writer = cv2.VideoWriter(str(root / "rgb.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (16, 12))
    assert writer.isOpened()
    for im in frames_rgb():
        writer.write(cv2.cvtColor(im, cv2.COLOR_RGB2BGR))
    writer.release()
    return root


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_folder_round_trip(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    before = snapshot(src)
    out, summary = ingest("folder", src, tmp_path / "store", show=False)
    assert snapshot(src) == before
    rec = open_store(out)
    np.testing.assert_array_equal(rec.rgb, frames_rgb())
    np.testing.assert_array_equal(rec.depth, frames_depth())
    np.testing.assert_allclose(rec.force, expected_force(), atol=1e-6)
    assert rec.t.tolist() == [1_000_000_000 + i * 33_333_333 for i in range(N)]
    assert rec.intrinsics.fx == 300.0 and rec.depth_scale == 0.001 and rec.name == "src"
    sync = rec.meta["sync"]
    assert sync["method"] == "nearest" and sync["frames_kept"] == N and sync["error_ms_max"] <= 2.5
    assert summary["frames_kept"] == N and summary["dropped"]["no_force_within_tolerance"] == 0


def test_folder_drops_and_rebias(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    # only force samples up to ~1.07 s: frames 3.. have nothing within 10 ms
    lines = (src / "force.csv").read_text().splitlines()[:16]
    (src / "force.csv").write_text("\n".join(lines) + "\n")
    out, summary = ingest(
        "folder", src, tmp_path / "s", show=False, sync={"method": "nearest"}, rebias={"rest_frames": 1}
    )
    rec = open_store(out)
    assert len(rec) == 3 and summary["dropped"]["no_force_within_tolerance"] == 3
    np.testing.assert_allclose(rec.force[0], 0, atol=1e-6)
    np.testing.assert_array_equal(rec.rgb, frames_rgb()[:3])


def test_video_round_trip(tmp_path: Path) -> None:
    src = make_video(tmp_path / "src")
    out, _ = ingest("video", src, tmp_path / "store", show=False, view="top", specimen="phantom")
    rec = open_store(out)
    assert rec.rgb.shape == (N, 12, 16, 3)
    err = np.abs(rec.rgb.astype(int) - frames_rgb().astype(int))
    assert err.mean() < 8, err.mean()  # MJPG is lossy
    np.testing.assert_array_equal(rec.depth, frames_depth())
    np.testing.assert_allclose(rec.force, expected_force(), atol=1e-6)
    doc = json.loads((out / "meta.json").read_text())
    assert doc["view"] == "top" and doc["specimen"] == "phantom" and doc["meta"]["video"] == "rgb.avi"


def test_video_frame_count_mismatch(tmp_path: Path) -> None:
    src = make_video(tmp_path / "src")
    (src / "depth" / f"{N - 1:04d}.png").unlink()
    with pytest.raises(VideoFormatError, match=rf"rgb.avi has {N} frames but .*depth has {N - 1}"):
        ingest("video", src, tmp_path / "s", show=False)


def test_truncated_png_named(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    p = src / "rgb" / "0002.png"
    p.write_bytes(p.read_bytes()[:60])
    with pytest.raises(FolderFormatError, match=r"0002.png is truncated"):
        ingest("folder", src, tmp_path / "s", show=False)
    assert not (tmp_path / "s").exists()


def test_nan_force_row_names_line(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    lines = (src / "force.csv").read_text().splitlines()
    lines[4] = lines[4].rsplit(",", 1)[0] + ",nan"
    (src / "force.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(FolderFormatError, match=r"force.csv, line 5: non-finite force"):
        ingest("folder", src, tmp_path / "s", show=False)
    lines[4] = "abc,1,2"
    (src / "force.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(FolderFormatError, match=r"force.csv, line 5: missing or unparsable"):
        ingest("folder", src, tmp_path / "s", show=False)


def test_8bit_depth_and_size_change_named(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    cv2.imwrite(str(src / "depth" / "0001.png"), np.zeros((12, 16), np.uint8))
    with pytest.raises(FolderFormatError, match=r"depth image .*0001.png is 8-bit"):
        ingest("folder", src, tmp_path / "s", show=False)
    cv2.imwrite(str(src / "depth" / "0001.png"), np.zeros((12, 15), np.uint16))
    with pytest.raises(FolderFormatError, match=r"0001.png has size \(12, 15\).*0000.png"):
        ingest("folder", src, tmp_path / "s", show=False)


def test_mismatched_counts_and_stamps(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    (src / "rgb" / "0005.png").unlink()
    with pytest.raises(FolderFormatError, match=rf"rgb has {N - 1} frames but .*depth has {N}"):
        ingest("folder", src, tmp_path / "s", show=False)
    src = make_folder(tmp_path / "src2")
    lines = (src / "frames.csv").read_text().splitlines()
    (src / "frames.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(FolderFormatError, match=rf"frames.csv has {N - 1} rows for {N} frames"):
        ingest("folder", src, tmp_path / "s", show=False)
    lines[3] = lines[3].split(",")[0] + "," + lines[2].split(",")[1]
    (src / "frames.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(FolderFormatError, match=r"duplicate frame stamp at .*frames.csv line 4"):
        ingest("folder", src, tmp_path / "s", show=False)
    _, summary = ingest("folder", src, tmp_path / "s", show=False, on_error="skip")
    assert summary["frames_kept"] == N - 1 and summary["duplicates"] == 1


def test_refuses_overlap_and_unknowns(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    with pytest.raises(ValueError, match="overlap"):
        ingest("folder", src, src / "store", show=False)
    with pytest.raises(ValueError, match="overlap"):
        ingest("folder", src, tmp_path, show=False)
    with pytest.raises(ValueError, match="unknown ingest format 'bag'"):
        ingest("bag", src, tmp_path / "s")
    with pytest.raises(ValueError, match="unknown ingest option"):
        ingest("folder", src, tmp_path / "s", tolerance=3)


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = make_folder(tmp_path / "src")
    run_dir = tmp_path / "run"
    args = ["format=folder", f"source={src}", f"out={tmp_path / 's'}", f"hydra.run.dir={run_dir}"]
    rc = main([*args, "sync.method=linear", "sync.tolerance_ms=20", "rebias.rest_frames=2"])
    assert rc == 0, capsys.readouterr().err
    sync = open_store(tmp_path / "s").meta["sync"]
    assert (
        sync["method"] == "linear"
        and sync["tolerance_ms"] == 20
        and sync["rebias_source"] == "mean of first 2 frames"
    )
    assert "frames kept" in capsys.readouterr().out
    assert run_dir.is_dir() and not (run_dir / ".hydra").exists()  # hydra.* keys are accepted; no .hydra


def test_cli_bad_arguments_name_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = make_folder(tmp_path / "src")
    run = f"hydra.run.dir={tmp_path / 'run'}"
    assert main(["format=folder", f"source={src}", run]) == 1
    err = capsys.readouterr().err
    assert "missing out" in err and "usage: python -m forcevision ingest" in err
    assert main(["format=folder", f"source={src}", f"out={tmp_path / 's'}", "tolerance=3", run]) == 1
    assert "tolerance: unknown key; did you mean sync.tolerance_ms?" in capsys.readouterr().err
    assert main(["format=bag", f"source={src}", f"out={tmp_path / 's'}", run]) == 1
    assert "format: unknown ingest format 'bag'" in capsys.readouterr().err
    assert main(["format=folder", f"source={tmp_path / 'nowhere'}", f"out={tmp_path / 's'}", run]) == 1
    assert "source: " in capsys.readouterr().err and not (tmp_path / "s").exists()


def test_folder_reads_jpeg_rgb_frames_and_names_a_truncated_one(tmp_path: Path) -> None:
    """RGB frames may be JPEG (depth stays 16-bit PNG); a JPEG cut short is named like a truncated PNG."""
    root = tmp_path / "src"
    write_common(root, frames_depth())
    (root / "rgb").mkdir()
    for i, im in enumerate(frames_rgb()):
        cv2.imwrite(
            str(root / "rgb" / f"{i:04d}.jpg"),
            cv2.cvtColor(im, cv2.COLOR_RGB2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, 100],
        )
    out, _ = ingest("folder", root, tmp_path / "store", show=False)
    rec = open_store(out)
    assert len(rec) == N and rec.rgb.shape[1:] == frames_rgb().shape[1:]
    assert np.abs(rec.rgb.astype(int) - frames_rgb().astype(int)).mean() < 4  # lossy, close
    cut = root / "rgb" / "0002.jpg"
    cut.write_bytes(cut.read_bytes()[:-40])
    with pytest.raises(ValueError, match=r"0002\.jpg is truncated \(no JPEG end marker\)"):
        ingest("folder", root, tmp_path / "store2", show=False)
