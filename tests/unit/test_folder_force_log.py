"""format=folder reads its force log as video_csv does: its own time column and unit, named or detected
force columns, another file name, and frame times from fps= instead of frames.csv."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from forcevision.data.formats.folder import FolderFormatError
from forcevision.data.ingest import ingest
from forcevision.data.store import open_store
from tests.unit.test_ingest import N, expected_force, make_folder

T0_S = 1.0  # the frames of make_folder start at 1 s (t_ns 1e9) on the log's clock


def _seconds_log(root: Path, name: str = "sensor.csv", single: bool = False) -> Path:
    """The force of make_folder's force.csv, rewritten as a lab's log: seconds, other column names."""
    st = 1_000_000_000 + 1_000_000 + np.arange(0, 200) * 5_000_000
    k = np.arange(len(st))
    if single:
        rows = ["time_s,force"] + [f"{s / 1e9:.6f},{-v * 0.1:.4f}" for s, v in zip(st, k, strict=True)]
    else:
        rows = ["time_s,force_x,force_y,force_z"] + [
            f"{s / 1e9:.6f},{v * 0.01:.4f},{-v * 0.02:.4f},{-v * 0.1:.4f}" for s, v in zip(st, k, strict=True)
        ]
    path = root / name
    path.write_text("\n".join(rows) + "\n")
    return path


def test_a_log_in_seconds_with_its_own_columns_reads_as_force_csv_does(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    plain, _ = ingest("folder", src, tmp_path / "plain", show=False)
    _seconds_log(src)
    store, _ = ingest("folder", src, tmp_path / "out", show=False, force_csv="sensor.csv", time_unit="s")
    a, b = open_store(plain), open_store(store)
    np.testing.assert_array_equal(b.t, a.t)
    np.testing.assert_allclose(b.force, expected_force(), atol=1e-6)
    np.testing.assert_array_equal(b.rgb, a.rgb)
    notes = " ".join(b.meta["sync"]["notes"])
    assert "sensor.csv" in notes and "time_s" in notes


def test_fps_replaces_frames_csv_and_a_single_column_is_z(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    (src / "frames.csv").unlink()
    _seconds_log(src, single=True)
    store, _ = ingest(
        "folder", src, tmp_path / "out", show=False, force_csv="sensor.csv", fps=30.0, video_start=T0_S
    )
    rec = open_store(store)
    assert len(rec) == N
    np.testing.assert_array_equal(rec.t, 1_000_000_000 + np.round(np.arange(N) * 1e9 / 30).astype(np.int64))
    np.testing.assert_allclose(rec.force[:, 2], expected_force()[:, 2], atol=1e-6)
    np.testing.assert_allclose(rec.force[:, :2], 0.0)
    assert any("fps" in n for n in rec.meta["sync"]["notes"])


def test_missing_frames_csv_without_fps_and_bad_options_are_named(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    (src / "frames.csv").unlink()
    _seconds_log(src)
    with pytest.raises(FolderFormatError, match=r"frames\.csv.*fps="):
        ingest("folder", src, tmp_path / "a", show=False, force_csv="sensor.csv")
    with pytest.raises(ValueError, match=r"fps: expected frames per second > 0"):
        ingest("folder", src, tmp_path / "b", show=False, force_csv="sensor.csv", fps=0)
    with pytest.raises(FolderFormatError, match=r"nope\.csv"):
        ingest("folder", src, tmp_path / "c", show=False, force_csv="nope.csv", fps=30)
    assert not (tmp_path / "a").exists() and not (tmp_path / "c").exists()
