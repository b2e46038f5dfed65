"""The bad-input corpus: each broken recording is built here, ingested, and its error message asserted.

Every case must fail with an error naming the file and the line or frame, leave no temp folder and keep
an existing store byte-identical; cases where dropping the bad piece makes sense must also succeed with
``on_error=skip`` and count the drop, with its reason, in the summary.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pytest

from forcevision.data.ingest import ingest
from forcevision.data.store import open_store

N = 6
T0 = 1_000_000_000
FRAME_NS = 33_333_333
MS = 1_000_000
CAMERA = {"fx": 300.0, "fy": 301.0, "cx": 4.0, "cy": 3.0, "depth_scale": 0.001}
GAO_HEADER = (
    "%time,field.header.seq,field.header.stamp,field.header.frame_id,field.wrench.force.x,"
    "field.wrench.force.y,field.wrench.force.z,field.wrench.torque.x,field.wrench.torque.y,"
    "field.wrench.torque.z"
)


def _rgb(i: int, shape: tuple[int, int] = (8, 10)) -> np.ndarray:
    img = np.zeros((*shape, 3), np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 20 * i, 7, 200 - 10 * i
    return img


def _depth(i: int, shape: tuple[int, int] = (6, 7)) -> np.ndarray:
    return np.full(shape, 700 + i, np.uint16)


def make_gao(root: Path) -> Path:
    """A small Gao 2018 recording "1" (rgbimage1/, depthimage1/, Force_ori/1-force.txt), N frames."""
    (root / "rgbimage1").mkdir(parents=True)
    (root / "depthimage1").mkdir()
    (root / "Force_ori").mkdir()
    for i in range(1, N + 1):
        cv2.imwrite(str(root / "rgbimage1" / f"data{i}.png"), _rgb(i))
        cv2.imwrite(str(root / "depthimage1" / f"data{i}.png"), _depth(i))
    rows = [GAO_HEADER] + [
        f"{T0 + i * FRAME_NS + 5},{i},{T0 + i * FRAME_NS},optoforce_0,0.1,-0.2,{-0.5 * i:.3f},0.0,0.0,0.0"
        for i in range(N)
    ]
    (root / "Force_ori" / "1-force.txt").write_text("\n".join(rows) + "\n")
    return root


def make_folder(root: Path) -> Path:
    """A small folder recording: rgb/, depth/ (0000.png…), frames.csv, force.csv (5 ms), camera.json."""
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(N):
        cv2.imwrite(str(root / "rgb" / f"{i:04d}.png"), _rgb(i))
        cv2.imwrite(str(root / "depth" / f"{i:04d}.png"), _depth(i))
    (root / "camera.json").write_text(json.dumps(CAMERA))
    frames = ["frame,t_ns"] + [f"{i},{T0 + i * FRAME_NS}" for i in range(N)]
    (root / "frames.csv").write_text("\n".join(frames) + "\n")
    st = T0 + MS + np.arange(45) * 5 * MS
    force = ["t_ns,fx,fy,fz"] + [f"{s},0.1,-0.2,{-0.01 * k:.3f}" for k, s in enumerate(st)]
    (root / "force.csv").write_text("\n".join(force) + "\n")
    return root


# -- mutations: each breaks one thing of a freshly built source --------------------------------------
def truncate(rel: str) -> Callable[[Path], None]:
    def go(root: Path) -> None:
        p = root / rel
        p.write_bytes(p.read_bytes()[:40])

    return go


def write_image(rel: str, img: np.ndarray) -> Callable[[Path], None]:
    return lambda root: cv2.imwrite(str(root / rel), img)


def unlink(*rels: str) -> Callable[[Path], None]:
    def go(root: Path) -> None:
        for rel in rels:
            for p in root.glob(rel):
                p.unlink()

    return go


def edit_line(rel: str, line: int, fn: Callable[[list[str]], list[str] | str]) -> Callable[[Path], None]:
    """Replace file line ``line`` (1-based) by ``fn(cells)`` (a string, or cells joined by commas)."""

    def go(root: Path) -> None:
        path = root / rel
        lines = path.read_text().splitlines()
        new = fn(lines[line - 1].split(","))
        lines[line - 1] = new if isinstance(new, str) else ",".join(new)
        path.write_text("\n".join(lines) + "\n")

    return go


def drop_line(rel: str, line: int) -> Callable[[Path], None]:
    def go(root: Path) -> None:
        path = root / rel
        lines = path.read_text().splitlines()
        del lines[line - 1]
        path.write_text("\n".join(lines) + "\n")

    return go


def set_cell(col: int, value: str | Callable[[list[str]], str]) -> Callable[[list[str]], list[str]]:
    def go(cells: list[str]) -> list[str]:
        cells[col] = value(cells) if callable(value) else value
        return cells

    return go


@dataclass
class Case:
    """One corpus entry: how to break the source, the error it must raise, and (if skippable) the drop."""

    fmt: str
    name: str
    mutate: Callable[[Path], None]
    match: str
    skip: dict[str, int] | None = None  # expected summary["dropped"] (non-zero reasons) under on_error=skip
    kept: int | None = None  # frames kept under on_error=skip
    counts: dict[str, int] = field(default_factory=dict)  # other summary counts under on_error=skip


GAO_CSV = "Force_ori/1-force.txt"
GAO_STAMP = 2  # column of field.header.stamp
GAO_Z = 6
CASES = [
    # gao2018 ---------------------------------------------------------------------------------------
    Case(
        "gao2018",
        "truncated_png",
        truncate("rgbimage1/data3.png"),
        r"rgbimage1[/\\]data3\.png is truncated",
        {"unreadable_frame": 1},
        N - 1,
    ),
    Case(
        "gao2018",
        "undecodable_depth",
        lambda r: (r / "depthimage1/data2.png").write_bytes(b"junk" * 8 + b"IEND"),
        r"cannot decode image .*depthimage1[/\\]data2\.png",
        {"unreadable_frame": 1},
        N - 1,
    ),
    Case(
        "gao2018",
        "size_change",
        write_image("rgbimage1/data4.png", _rgb(4, (9, 10))),
        r"rgbimage1[/\\]data4\.png has size \(9, 10, 3\), but the first frame data1\.png has \(8, 10, 3\)",
    ),
    Case(
        "gao2018",
        "depth_8bit",
        write_image("depthimage1/data2.png", np.zeros((6, 7), np.uint8)),
        r"depth image .*depthimage1[/\\]data2\.png must be single-channel 16-bit, got uint8",
    ),
    Case(
        "gao2018",
        "nan_row",
        edit_line(GAO_CSV, 4, set_cell(GAO_Z, "nan")),
        r"1-force\.txt, line 4: non-finite force",
        {"bad_force_row": 1},
        N - 1,
    ),
    Case(
        "gao2018",
        "empty_row",
        edit_line(GAO_CSV, 5, lambda c: ""),
        r"1-force\.txt, line 5: empty row",
        {"bad_force_row": 1},
        N - 1,
    ),
    Case(
        "gao2018",
        "empty_cells_row",
        edit_line(GAO_CSV, 5, lambda c: "," * 9),
        r"1-force\.txt, line 5: empty row",
        {"bad_force_row": 1},
        N - 1,
    ),
    Case(
        "gao2018",
        "non_monotonic_stamp",
        edit_line(GAO_CSV, 4, set_cell(GAO_STAMP, str(T0 + 10))),
        r"non-monotonic frame stamp at .*1-force\.txt line 4",
        {"bad_stamp": 1},
        N - 1,
        {"non_monotonic": 1},
    ),
    Case(
        "gao2018",
        "duplicate_stamp",
        edit_line(GAO_CSV, 4, set_cell(GAO_STAMP, str(T0 + FRAME_NS))),
        r"duplicate frame stamp at .*1-force\.txt line 4",
        {"bad_stamp": 1},
        N - 1,
        {"duplicates": 1},
    ),
    Case(
        "gao2018",
        "missing_frame",
        unlink("rgbimage1/data3.png"),
        r"rgbimage1: frames must be data1\.\.data6\.png; missing data3\.png",
    ),
    Case(
        "gao2018",
        "fewer_rows_than_frames",
        drop_line(GAO_CSV, N + 1),
        r"1-force\.txt has 5 rows but .*rgbimage1 has 6 frames \(no force row for data6\.png",
    ),
    Case(
        "gao2018",
        "more_rows_than_frames",
        unlink("rgbimage1/data6.png", "depthimage1/data6.png"),
        r"1-force\.txt has 6 rows but .*rgbimage1 has 5 frames \(rows from line 7 on have no frame\)",
    ),
    Case(
        "gao2018",
        "empty_recording",
        unlink("rgbimage1/*.png", "depthimage1/*.png"),
        r"no data\{N\}\.png frames in .*rgbimage1",
    ),
    # folder ----------------------------------------------------------------------------------------
    Case(
        "folder",
        "truncated_png",
        truncate("rgb/0002.png"),
        r"rgb[/\\]0002\.png is truncated",
        {"unreadable_frame": 1},
        N - 1,
    ),
    Case(
        "folder",
        "undecodable_depth",
        lambda r: (r / "depth/0004.png").write_bytes(b"junk" * 8 + b"IEND"),
        r"cannot decode image .*depth[/\\]0004\.png",
        {"unreadable_frame": 1},
        N - 1,
    ),
    Case(
        "folder",
        "size_change",
        write_image("rgb/0003.png", _rgb(3, (8, 11))),
        r"rgb[/\\]0003\.png has size \(8, 11, 3\), but the first frame 0000\.png has \(8, 10, 3\)",
    ),
    Case(
        "folder",
        "depth_8bit",
        write_image("depth/0001.png", np.zeros((6, 7), np.uint8)),
        r"depth image .*depth[/\\]0001\.png is 8-bit",
    ),
    Case(
        "folder",
        "nan_row",
        edit_line("force.csv", 5, set_cell(3, "nan")),
        r"force\.csv, line 5: non-finite force",
        {"bad_force_row": 1},
        N,
    ),
    Case(
        "folder",
        "empty_row",
        edit_line("force.csv", 5, lambda c: ",,,"),
        r"force\.csv, line 5: empty row",
        {"bad_force_row": 1},
        N,
    ),
    Case(
        "folder",
        "blank_line",
        edit_line("force.csv", 5, lambda c: ""),
        r"force\.csv, line 5: empty row",
        {"bad_force_row": 1},
        N,
    ),
    Case(
        "folder",
        "empty_frames_row",
        edit_line("frames.csv", 3, lambda c: ""),
        r"frames\.csv, line 3: empty row",
    ),
    Case(
        "folder",
        "non_monotonic_frame_stamp",
        edit_line("frames.csv", 4, set_cell(1, str(T0 + 5))),
        r"non-monotonic frame stamp at .*frames\.csv line 4",
        {"bad_stamp": 1},
        N - 1,
        {"non_monotonic": 1},
    ),
    Case(
        "folder",
        "duplicate_frame_stamp",
        edit_line("frames.csv", 4, set_cell(1, str(T0 + FRAME_NS))),
        r"duplicate frame stamp at .*frames\.csv line 4",
        {"bad_stamp": 1},
        N - 1,
        {"duplicates": 1},
    ),
    Case(
        "folder",
        "non_monotonic_force_stamp",
        edit_line("force.csv", 5, set_cell(0, str(T0))),
        r"non-monotonic force stamp at .*force\.csv line 5",
        {},
        N,
        {"non_monotonic": 1},
    ),
    Case(
        "folder",
        "missing_file",
        unlink("depth/0003.png"),
        r"rgb has 6 frames but .*depth has 5 \(missing from .*depth: 0003\.png\)",
    ),
    Case(
        "folder",
        "fewer_stamps_than_frames",
        drop_line("frames.csv", N + 1),
        r"frames\.csv has 5 rows for 6 frames; no stamp for frame\(s\) \[5\]",
    ),
    Case(
        "folder",
        "more_stamps_than_frames",
        unlink("rgb/0005.png", "depth/0005.png"),
        r"frames\.csv, line 7: frame 5 out of range 0\.\.4",
    ),
    Case("folder", "empty_recording", unlink("rgb/*.png", "depth/*.png"), r"no \.png or \.jpg or \.jpeg frames in .*rgb"),
]
MAKERS = {"gao2018": make_gao, "folder": make_folder}


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("case", CASES, ids=[f"{c.fmt}-{c.name}" for c in CASES])
def test_bad_input(case: Case, tmp_path: Path) -> None:
    src = MAKERS[case.fmt](tmp_path / "src")
    stores = tmp_path / "stores"
    out, _ = ingest(case.fmt, src, stores / "out", show=False)  # a good store, there before the failure
    before = snapshot(out)
    case.mutate(src)

    with pytest.raises(ValueError, match=case.match):
        ingest(case.fmt, src, stores / "out", show=False)
    with pytest.raises(ValueError, match=case.match):
        ingest(case.fmt, src, stores / "new", show=False)
    assert snapshot(out) == before, "a failed re-ingest changed the existing store"
    assert sorted(p.name for p in stores.iterdir()) == ["out"], "a failed ingest left something behind"

    if case.skip is None:
        return
    out, summary = ingest(case.fmt, src, stores / "skipped", show=False, on_error="skip")
    dropped = {k: v for k, v in summary["dropped"].items() if v}
    assert dropped == case.skip
    assert summary["frames_in"] == N and summary["frames_kept"] == case.kept == len(open_store(out))
    for key, n in case.counts.items():
        assert summary[key] == n, key
    if case.skip.get("unreadable_frame") or case.skip.get("bad_force_row"):
        notes = " ".join(open_store(out).meta["sync"]["notes"])
        assert "skipped" in notes and src.name in notes  # the store says which file was skipped


def test_rosbag_unreadable_bag(tmp_path: Path) -> None:
    """An unreadable bag is named in the error (the rosbag reader's own tests cover the rest)."""
    rosbag = pytest.importorskip("forcevision.data.formats.rosbag")
    from forcevision.data import ingest as ingest_mod

    if "rosbag" not in ingest_mod.INGEST_FORMATS:
        pytest.skip("the rosbag format is not registered with ingest yet")
    bag = tmp_path / "rec.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + b"\x00garbage" * 8)
    with pytest.raises((ValueError, getattr(rosbag, "RosbagFormatError", ValueError)), match=r"rec\.bag"):
        ingest(
            "rosbag", bag, tmp_path / "out", show=False, topics={"rgb": "/rgb", "depth": "/d", "force": "/f"}
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.bag"]
