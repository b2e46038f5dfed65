"""Property-based fuzzing of the ingest readers and the store reader (issue 12, scope 7).

Generated inputs: CSV text (random columns, missing and extra fields, non-numeric cells, NaN/inf text,
huge integers, blank lines, BOMs, other encodings, truncation), truncated or byte-flipped PNG/JPEG frames,
duplicated, backward and out-of-range timestamps, image and force-row counts that disagree, corrupted store
files and bags. The property, for every input: the reader returns valid data (shapes, dtypes, finite
forces, strictly increasing stamps, every kept frame paired with its own stamp and force) or raises the
reader's documented error (the conventions of ``test_bad_inputs.py``: FolderFormatError and subclasses,
Gao2018FormatError, RosbagFormatError, StoreError) whose message names the file, and the line for a row
problem. Nothing else may escape. Examples are derandomized, database-less and bounded, so CI sees the
same inputs every run and the file runs in well under a minute.
"""

from __future__ import annotations

import json
import re
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st

from forcevision.data.formats.folder import (
    FolderFormatError,
    read_folder,
    read_force_csv,
    read_frame_stamps,
)
from forcevision.data.formats.gao2018 import Gao2018FormatError, read_gao2018
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.store import StoreError, open_store, write_store
from tests.conftest import fuzz

T0 = 1_000_000_000
FRAME_NS = 33_333_333
MS = 1_000_000
CAMERA = {"fx": 300.0, "fy": 301.0, "cx": 1.0, "cy": 1.0, "depth_scale": 0.001}
GAO_HEADER = [
    "%time",
    "field.header.seq",
    "field.header.stamp",
    "field.header.frame_id",
    "field.wrench.force.x",
    "field.wrench.force.y",
    "field.wrench.force.z",
]
#: messages of errors about a whole file (all others are about a row and must name its line)
FILE_LEVEL = re.compile(
    r"is empty|has no data rows|has no (timestamp )?column|no column|every data row|has \d+ rows|"
    r"not UTF-8|no force samples|no frame has a force sample|every frame was|has \d+ frames|frames must be"
)


# -- strategies -----------------------------------------------------------------------------------------
ODD_CELLS = [
    "",
    " ",
    "nan",
    "NaN",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    "1e400",
    "-1e400",
    "abc",
    "0x1F",
    "1_000",
    "\u0661",
    "\u22121",
    '"',
    "'",
    "1.5.2",
    "\x00",
    " 7 ",
    "+3",
    "1e3",
    "9" * 25,
    "-" + "9" * 25,
]
CELL = st.one_of(
    st.integers(-(2**70), 2**70).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(ODD_CELLS),
    st.text(max_size=4),
)
BIG_INT = st.one_of(st.integers(-(2**64), 2**64), st.sampled_from([2**63 - 1, 2**63, -(2**63), -1, 0, 2**62]))


@st.composite
def mutated(draw, data: bytes, header: int | None = None) -> bytes:
    """``data`` truncated, with bytes flipped, inserted or deleted, or as it is; ``header`` biases the
    position towards the first bytes (file headers)."""
    if not data:
        return draw(st.binary(max_size=8))
    top = len(data) if header is None or draw(st.booleans()) else min(header, len(data))
    pos = st.integers(0, top - 1)
    kind = draw(st.sampled_from(["truncate", "flip", "flips", "insert", "delete", "digit", "digit", "same"]))
    out = bytearray(data)
    digits = [i for i in range(top) if 48 <= data[i] <= 57]
    if kind == "digit" and digits:  # another number of the same width (a header's shape, a stamp)
        out[draw(st.sampled_from(digits))] = ord(draw(st.sampled_from("0123456789")))
        return bytes(out)
    if kind == "truncate":
        return bytes(out[: draw(st.integers(0, len(out) - 1))])
    if kind in ("flip", "flips"):
        for _ in range(1 if kind == "flip" else draw(st.integers(2, 8))):
            out[draw(pos)] ^= draw(st.integers(1, 255))
    elif kind == "insert":
        at = draw(pos)
        out[at:at] = draw(st.binary(min_size=1, max_size=8))
    elif kind == "delete":
        at = draw(pos)
        del out[at : at + draw(st.integers(1, 8))]
    return bytes(out)


@st.composite
def csv_bytes(draw, required: list[str], rows: list[list[str]]) -> bytes:
    """A CSV file built around a well-formed table, then broken in generated ways."""
    header = list(required)
    if draw(st.booleans()):
        header = draw(st.permutations(header))
    extra = draw(st.lists(st.sampled_from(["extra", "", " fx ", "t_ns", "frame", "%time"]), max_size=2))
    header = header + extra
    if draw(st.integers(0, 4)) == 0:
        del header[draw(st.integers(0, len(header) - 1))]
    col = {name: i for i, name in enumerate(required)}
    table = [[r[col[h]] if h in col else draw(CELL) for h in header] for r in rows]
    for row in table:
        for _ in range(draw(st.sampled_from([0, 0, 0, 1, 2]))):
            row[draw(st.integers(0, len(row) - 1))] = draw(CELL)
        shape = draw(st.sampled_from(["same"] * 6 + ["short", "long", "blank"]))
        if shape == "short":
            del row[draw(st.integers(0, len(row) - 1)) :]
        elif shape == "long":
            row.extend(draw(st.lists(CELL, min_size=1, max_size=2)))
        elif shape == "blank":
            row[:] = draw(st.sampled_from([[], [""] * len(row)]))
    lines = [",".join(header)] + [",".join(r) for r in table]
    if draw(st.integers(0, 9)) == 0:
        lines = lines[:1]  # header only
    if draw(st.integers(0, 19)) == 0:
        lines = []  # empty file
    text = draw(st.sampled_from(["\n", "\r\n", "\r"])).join(lines) + draw(st.sampled_from(["\n", "", "\n\n"]))
    if draw(st.integers(0, 4)) == 0:
        text = "\ufeff" + text
    enc = draw(st.sampled_from(["utf-8"] * 6 + ["latin-1", "utf-16", "bytes"]))
    if enc == "bytes":
        return draw(mutated(text.encode()))
    return text.encode(enc, errors="replace")


def force_rows(n: int) -> list[list[str]]:
    st_ = T0 + MS + np.arange(n) * 5 * MS
    return [[str(s), "0.1", "-0.2", f"{-0.01 * k:.3f}"] for k, s in enumerate(st_)]


# -- checks ---------------------------------------------------------------------------------------------
def assert_documented(exc: BaseException, types: tuple[type, ...], *paths: Path, rows: bool = False) -> None:
    """``exc`` is one of ``types`` and names one of ``paths``; with ``rows`` (a CSV was fuzzed) an error
    that is not about the whole file names its line."""
    msg = str(exc)
    assert isinstance(exc, types), f"undocumented {type(exc).__name__}: {msg}"
    assert any(str(p) in msg for p in paths), f"the error names none of {[str(p) for p in paths]}: {msg}"
    if rows and (re.search(r"\bline\b", msg) or not FILE_LEVEL.search(msg)):
        assert re.search(r"line \d+", msg), f"a row problem without its line: {msg}"


def outcome(exc: BaseException) -> str:
    """A short label of an error for ``--hypothesis-show-statistics`` (paths left out)."""
    return f"{type(exc).__name__}: " + re.sub(r"\S*/", "", str(exc))[:50]


def check_recording(rec: Recording) -> None:
    """What every reader promises about a Recording it returns."""
    n = len(rec)
    assert n >= 1
    assert (
        rec.rgb.dtype == np.uint8 and rec.rgb.ndim == 4 and rec.rgb.shape[0] == n and rec.rgb.shape[-1] == 3
    )
    assert rec.depth.dtype == np.uint16 and rec.depth.ndim == 3 and rec.depth.shape[0] == n
    assert rec.force.dtype == np.float32 and rec.force.shape == (n, 3) and np.isfinite(rec.force).all()
    assert rec.t.dtype == np.int64 and rec.t.shape == (n,)
    assert (np.diff(rec.t) > 0).all(), "stamps must strictly increase"


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


def rgb_frame(i: int) -> np.ndarray:
    """A 2×3 BGR frame whose blue channel is ``i + 1`` (so the test can tell which frame it is)."""
    img = np.full((2, 3, 3), 50, np.uint8)
    img[..., 0] = i + 1
    return img


def depth_frame(i: int) -> np.ndarray:
    return np.full((2, 3), 700 + i, np.uint16)


def frame_index(rec: Recording, k: int) -> int:
    """Which source frame kept frame ``k`` came from (the pixel code of ``rgb_frame``), checking depth."""
    i = int(rec.rgb[k, 0, 0, 2]) - 1  # stored as RGB: blue is the last channel
    assert (rec.rgb[k, ..., 2] == i + 1).all() and (rec.depth[k] == 700 + i).all(), "rgb and depth disagree"
    return i


def make_folder(root: Path, n_rgb: int, n_depth: int | None = None) -> Path:
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(n_rgb):
        (root / "rgb" / f"{i:04d}.png").write_bytes(_png(rgb_frame(i)))
    for i in range(n_rgb if n_depth is None else n_depth):
        (root / "depth" / f"{i:04d}.png").write_bytes(_png(depth_frame(i)))
    (root / "camera.json").write_text(json.dumps(CAMERA))
    return root


def write_table(path: Path, header: list[str], rows: list[list[str]]) -> None:
    path.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")


def make_gao(root: Path, n_rgb: int, n_depth: int | None = None) -> Path:
    (root / "rgbimage1").mkdir(parents=True)
    (root / "depthimage1").mkdir()
    (root / "Force_ori").mkdir()
    for i in range(n_rgb):
        (root / "rgbimage1" / f"data{i + 1}.png").write_bytes(_png(rgb_frame(i)))
    for i in range(n_rgb if n_depth is None else n_depth):
        (root / "depthimage1" / f"data{i + 1}.png").write_bytes(_png(depth_frame(i)))
    return root


def gao_rows(stamps: list[int]) -> list[list[str]]:
    return [
        [str(s + 5), str(i), str(s), "optoforce_0", "0.1", "-0.2", f"{-0.5 * i:.3f}"]
        for i, s in enumerate(stamps)
    ]


# -- CSV readers ----------------------------------------------------------------------------------------
@fuzz(150)
@given(data=st.data(), n=st.integers(1, 6), on_error=st.sampled_from(["raise", "skip"]))
def test_folder_force_csv(tmp_path: Path, data, n: int, on_error: str) -> None:
    path = tmp_path / "force.csv"
    path.write_bytes(data.draw(csv_bytes(["t_ns", "fx", "fy", "fz"], force_rows(n))))
    skipped: list[str] = []
    try:
        stamps, values, lines = read_force_csv(path, on_error, skipped)
    except Exception as exc:  # noqa: BLE001 - the property is about which exceptions come out
        event(outcome(exc))
        assert_documented(exc, (FolderFormatError,), path, rows=True)
        return
    event("read ok")
    m = len(stamps)
    assert m >= 1 and stamps.dtype == np.int64 and stamps.shape == (m,)
    assert values.dtype == np.float32 and values.shape == (m, 3) and np.isfinite(values).all()
    assert len(lines) == m and all(b > a for a, b in zip(lines, lines[1:], strict=False)) and min(lines) >= 2
    for msg in skipped:
        assert str(path) in msg and re.search(r"line \d+", msg), msg


@fuzz(120)
@given(data=st.data(), n=st.integers(1, 6))
def test_folder_frames_csv(tmp_path: Path, data, n: int) -> None:
    path = tmp_path / "frames.csv"
    rows = [[str(i), str(T0 + i * FRAME_NS)] for i in range(n)]
    path.write_bytes(data.draw(csv_bytes(["frame", "t_ns"], rows)))
    try:
        stamps, lines = read_frame_stamps(path, n)
    except Exception as exc:  # noqa: BLE001
        event(outcome(exc))
        assert_documented(exc, (FolderFormatError,), path, rows=True)
        return
    event("read ok")
    assert stamps.dtype == np.int64 and stamps.shape == (n,) and all(lines)


@fuzz(60)
@given(data=st.data(), n=st.integers(1, 4), on_error=st.sampled_from(["raise", "skip"]))
def test_gao2018_force_file(tmp_path: Path, data, n: int, on_error: str) -> None:
    root = tmp_path / "gao"
    shutil.rmtree(root, ignore_errors=True)
    make_gao(root, n)
    path = root / "Force_ori" / "1-force.txt"
    rows = gao_rows([T0 + i * FRAME_NS for i in range(n)])
    path.write_bytes(data.draw(csv_bytes(GAO_HEADER, rows)))
    try:
        rec = read_gao2018(root, on_error=on_error)
    except Exception as exc:  # noqa: BLE001
        event(outcome(exc))
        assert_documented(exc, (Gao2018FormatError,), path, root, rows=True)
        return
    event("read ok")
    check_recording(rec)
    for k in range(len(rec)):
        frame_index(rec, k)


def test_bom_and_crlf_read_like_plain_utf8(tmp_path: Path) -> None:
    """A spreadsheet's UTF-8 BOM and CRLF line ends change nothing (they used to hide the first column)."""
    plain, bom = tmp_path / "a.csv", tmp_path / "b.csv"
    text = "t_ns,fx,fy,fz\n" + "\n".join(",".join(r) for r in force_rows(4)) + "\n"
    plain.write_text(text, encoding="utf-8")
    bom.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    a, b = read_force_csv(plain), read_force_csv(bom)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    frames = tmp_path / "frames.csv"
    frames.write_bytes(b"\xef\xbb\xbfframe,t_ns\r\n0,5\r\n1,9\r\n")
    np.testing.assert_array_equal(read_frame_stamps(frames, 2)[0], [5, 9])


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"t_ns,fx,fy,fz\n1,0.5,0.5,\xff\n", r"force\.csv.*not UTF-8"),
        (b"t_ns,fx,fy,fz\n" + b"9" * 25 + b",0,0,0\n", r"force\.csv, line 2: .*stamp"),
        (b"t_ns,fx,fy,fz\n-5,0,0,0\n", r"force\.csv, line 2: .*stamp"),
        (b"t_ns,fx,fy,fz\n5,3.5e38,0,0\n", r"force\.csv, line 2: non-finite force"),  # inf as float32
    ],
)
def test_found_by_fuzzing_folder(tmp_path: Path, content: bytes, match: str) -> None:
    """Inputs the fuzzer found that used to escape as UnicodeDecodeError or OverflowError (or were kept)."""
    path = tmp_path / "force.csv"
    path.write_bytes(content)
    with pytest.raises(FolderFormatError, match=match):
        read_force_csv(path)


# -- timestamps and counts through the whole readers ----------------------------------------------------
def stamp_list(n: int, base: int, step: int) -> st.SearchStrategy[list[int]]:
    """Stamps ``base + i*step`` with some repeated, sent back, jittered or replaced by odd integers."""

    @st.composite
    def go(draw) -> list[int]:
        out: list[int] = []
        for i in range(n):
            kind = draw(st.sampled_from(["ok"] * 12 + ["dup", "back", "jitter", "odd"]))
            s = base + i * step
            if kind == "dup" and out:
                s = out[-1]
            elif kind == "back" and out:
                s = out[-1] - draw(st.integers(1, 3 * step))
            elif kind == "jitter":
                s += draw(st.integers(-step, step))
            elif kind == "odd":
                s = draw(BIG_INT)
            out.append(s)
        return out

    return go()


@fuzz(150)
@given(
    data=st.data(),
    n_rgb=st.integers(1, 5),
    n_depth=st.integers(1, 5),
    on_error=st.sampled_from(["raise", "skip"]),
    method=st.sampled_from(["nearest", "linear"]),
    tolerance_ms=st.sampled_from([0.5, 3.0, 10.0, 1e9]),
)
def test_folder_stamps_and_counts(
    tmp_path: Path, data, n_rgb: int, n_depth: int, on_error: str, method: str, tolerance_ms: float
) -> None:
    with tempfile.TemporaryDirectory(dir=tmp_path) as tmp:
        root = make_folder(Path(tmp) / "rec", n_rgb, data.draw(st.sampled_from([n_rgb] * 3 + [n_depth])))
        n_frames_csv = data.draw(st.sampled_from([n_rgb] * 4 + [max(1, n_rgb - 1), n_rgb + 1]))
        frame_t = data.draw(stamp_list(n_frames_csv, T0, FRAME_NS))
        order = list(range(n_frames_csv))
        if data.draw(st.booleans()):
            order = data.draw(st.permutations(order))
        frame_rows = [[str(i), str(frame_t[i])] for i in order]
        if data.draw(st.integers(0, 9)) == 0 and frame_rows:
            frame_rows.append(list(frame_rows[0]))  # the same frame twice
        write_table(root / "frames.csv", ["frame", "t_ns"], frame_rows)
        n_force = data.draw(st.integers(1, 40))
        force_t = data.draw(stamp_list(n_force, T0 - 20 * MS, 5 * MS))
        values = [[0.1 * j, -0.2, -0.01 * j] for j in range(n_force)]
        write_table(
            root / "force.csv",
            ["t_ns", "fx", "fy", "fz"],
            [[str(s), *map(str, v)] for s, v in zip(force_t, values, strict=True)],
        )
        sync = {"method": method, "tolerance_ms": tolerance_ms}
        try:
            rec = read_folder(root, sync=sync, on_error=on_error)
        except Exception as exc:  # noqa: BLE001
            event(outcome(exc))
            assert_documented(exc, (FolderFormatError,), root, rows=True)
            return
        event("read ok")
        check_recording(rec)
        tol = round(tolerance_ms * 1e6)
        samples = sorted({s: v for s, v in reversed(list(zip(force_t, values, strict=True)))}.items())
        for k in range(len(rec)):
            i = frame_index(rec, k)
            assert rec.t[k] == frame_t[i], "a frame was paired with another frame's stamp"
            near = [(abs(s - int(rec.t[k])), v) for s, v in samples if abs(s - int(rec.t[k])) <= 2 * tol]
            assert near, f"frame {i} kept without a force sample within tolerance"
            if method == "nearest":
                assert any(np.allclose(v, rec.force[k], atol=1e-5) for _, v in near)


@fuzz(60)
@given(
    data=st.data(),
    n_rgb=st.integers(1, 4),
    n_depth=st.integers(1, 4),
    n_rows=st.integers(1, 5),
    on_error=st.sampled_from(["raise", "skip"]),
)
def test_gao2018_stamps_and_counts(
    tmp_path: Path, data, n_rgb: int, n_depth: int, n_rows: int, on_error: str
) -> None:
    with tempfile.TemporaryDirectory(dir=tmp_path) as tmp:
        root = make_gao(Path(tmp) / "gao", n_rgb, data.draw(st.sampled_from([n_rgb] * 3 + [n_depth])))
        rows_n = data.draw(st.sampled_from([n_rgb] * 3 + [n_rows]))
        stamps = data.draw(stamp_list(rows_n, T0, FRAME_NS))
        path = root / "Force_ori" / "1-force.txt"
        write_table(path, GAO_HEADER, gao_rows(stamps))
        try:
            rec = read_gao2018(root, on_error=on_error)
        except Exception as exc:  # noqa: BLE001
            event(outcome(exc))
            assert_documented(exc, (Gao2018FormatError,), root, rows=True)
            return
        event("read ok")
        check_recording(rec)
        for k in range(len(rec)):
            i = frame_index(rec, k)
            assert rec.t[k] == stamps[i] and np.isclose(rec.force[k, 2], -0.5 * i), (
                "frame paired with another row"
            )


# -- corrupted images -----------------------------------------------------------------------------------
def replacement_images(depth: bool) -> list[bytes]:
    """Whole-file replacements: JPEG bytes, an empty file, 8-bit or 3-channel depth, grey or 4-channel rgb."""
    jpeg = cv2.imencode(".jpg", rgb_frame(0))[1].tobytes()
    if depth:
        return [
            jpeg,
            b"",
            _png(np.zeros((2, 3), np.uint8)),
            _png(np.zeros((2, 3, 3), np.uint16)),
            _png(rgb_frame(0)),
        ]
    return [
        jpeg,
        b"",
        _png(np.zeros((2, 3), np.uint8)),
        _png(np.zeros((2, 3, 4), np.uint8)),
        _png(np.zeros((3, 3, 3), np.uint8)),
    ]


@st.composite
def broken_image(draw, original: bytes, depth: bool) -> tuple[bytes, bool]:
    """New file bytes and whether they are a byte-level mutation of ``original`` (pixels must match then)."""
    if draw(st.integers(0, 3)) == 0:
        return draw(st.sampled_from(replacement_images(depth))), False
    return draw(mutated(original, header=40)), True


@fuzz(100)
@given(
    data=st.data(),
    fmt=st.sampled_from(["folder", "gao2018"]),
    depth=st.booleans(),
    which=st.integers(0, 2),
    on_error=st.sampled_from(["raise", "skip"]),
)
def test_corrupted_frames(tmp_path: Path, data, fmt: str, depth: bool, which: int, on_error: str) -> None:
    n = 3
    with tempfile.TemporaryDirectory(dir=tmp_path) as tmp:
        if fmt == "folder":
            root = make_folder(Path(tmp) / "rec", n)
            write_table(
                root / "frames.csv", ["frame", "t_ns"], [[str(i), str(T0 + i * FRAME_NS)] for i in range(n)]
            )
            write_table(root / "force.csv", ["t_ns", "fx", "fy", "fz"], force_rows(30))
            path = root / ("depth" if depth else "rgb") / f"{which:04d}.png"
            errors: tuple[type, ...] = (FolderFormatError,)
        else:
            root = make_gao(Path(tmp) / "gao", n)
            write_table(
                root / "Force_ori" / "1-force.txt",
                GAO_HEADER,
                gao_rows([T0 + i * FRAME_NS for i in range(n)]),
            )
            path = root / ("depthimage1" if depth else "rgbimage1") / f"data{which + 1}.png"
            errors = (Gao2018FormatError,)
        original = path.read_bytes()
        new, same_pixels = data.draw(broken_image(original, depth))
        path.write_bytes(new)
        try:
            rec = (
                read_folder(root, on_error=on_error)
                if fmt == "folder"
                else read_gao2018(root, on_error=on_error)
            )
        except Exception as exc:  # noqa: BLE001
            event(outcome(exc))
            assert_documented(exc, errors, root)
            assert path.name in str(exc), f"the error does not name {path.name}: {exc}"
            return
        event("read ok")
        check_recording(rec)
        if same_pixels or new == original:
            kept = [frame_index(rec, k) for k in range(len(rec))]  # a decoded frame is the original one
            assert kept == sorted(kept) and set(kept) >= set(range(n)) - {which}


@fuzz(60)
@given(data=st.data(), on_error=st.sampled_from(["raise", "skip"]))
def test_corrupted_video(tmp_path: Path, data, on_error: str) -> None:
    """A truncated or byte-flipped MJPG video (no checksums: flipped pixels may decode; shapes must hold)."""
    from forcevision.data.formats.video import VideoFormatError, read_video_recording

    root = tmp_path / "rec"
    good = tmp_path / "good.avi"
    if not good.exists():
        make_folder(root, 3)
        shutil.rmtree(root / "rgb")
        write_table(
            root / "frames.csv", ["frame", "t_ns"], [[str(i), str(T0 + i * FRAME_NS)] for i in range(3)]
        )
        write_table(root / "force.csv", ["t_ns", "fx", "fy", "fz"], force_rows(30))
        writer = cv2.VideoWriter(str(good), cv2.VideoWriter_fourcc(*"MJPG"), 30, (16, 16))
        if not writer.isOpened():
            pytest.skip("this OpenCV build cannot write MJPG video")
        for i in range(3):
            writer.write(np.full((16, 16, 3), 40 * i, np.uint8))
        writer.release()
    path = root / "video.avi"
    path.write_bytes(data.draw(mutated(good.read_bytes(), header=256)))
    try:
        rec = read_video_recording(root, on_error=on_error)
    except Exception as exc:  # noqa: BLE001
        event(outcome(exc))
        assert_documented(exc, (VideoFormatError, FolderFormatError), path)
        return
    event("read ok")
    check_recording(rec)


# -- the store reader -----------------------------------------------------------------------------------
def store_recording() -> Recording:
    n = 4
    return Recording(
        name="fuzz",
        rgb=np.arange(n * 2 * 3 * 3, dtype=np.uint8).reshape(n, 2, 3, 3),
        depth=np.full((n, 2, 3), 700, np.uint16),
        force=np.linspace(-1, 1, n * 3, dtype=np.float32).reshape(n, 3),
        t=T0 + np.arange(n, dtype=np.int64) * FRAME_NS,
        intrinsics=Intrinsics(300.0, 301.0, 1.0, 1.0),
        meta={"format": "folder", "sync": {"method": "nearest"}},
    )


JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**65), 2**65)
    | st.floats(allow_nan=False)
    | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=6,
)
META_KEYS = [
    "schema_version",
    "name",
    "n_frames",
    "intrinsics",
    "depth_scale",
    "force_axis",
    "arrays",
    "meta",
]


@st.composite
def broken_meta(draw, doc: dict) -> bytes:
    doc = json.loads(json.dumps(doc))
    kind = draw(st.sampled_from(["set", "set", "drop", "intrinsic", "bytes", "whole"]))
    if kind == "set":
        doc[draw(st.sampled_from(META_KEYS))] = draw(JSON)
    elif kind == "drop":
        doc.pop(draw(st.sampled_from(META_KEYS)), None)
    elif kind == "intrinsic":
        doc["intrinsics"][draw(st.sampled_from(["fx", "fy", "cx", "cy"]))] = draw(JSON)
    elif kind == "whole":
        return json.dumps(draw(JSON)).encode()
    text = json.dumps(doc).encode()
    return draw(mutated(text)) if kind == "bytes" else text


@fuzz(250)
@given(data=st.data(), target=st.sampled_from(["meta.json", "rgb.npy", "depth.npy", "force.npy", "t.npy"]))
def test_store_reader(tmp_path: Path, data, target: str) -> None:
    good = tmp_path / "good"
    if not good.exists():
        write_store(store_recording(), good)
    ref = open_store(good, mmap=False)
    with tempfile.TemporaryDirectory(dir=tmp_path) as tmp:
        folder = Path(tmp) / "store"
        shutil.copytree(good, folder)
        path = folder / target
        if target == "meta.json":
            path.write_bytes(data.draw(broken_meta(json.loads(path.read_text()))))
        else:
            path.write_bytes(data.draw(mutated(path.read_bytes(), header=128)))
        mmap = data.draw(st.booleans())
        try:
            rec = open_store(folder, mmap=mmap)
            for key in ("rgb", "depth", "force", "t"):
                np.asarray(getattr(rec, key)).sum()  # every byte of a memory map is readable
        except Exception as exc:  # noqa: BLE001
            event(outcome(exc))
            assert_documented(exc, (StoreError,), folder)
            return
        event("read ok")
        for key in ("rgb", "depth", "force", "t"):
            got, want = getattr(rec, key), getattr(ref, key)
            assert got.shape == want.shape and got.dtype == want.dtype, f"{key}: {got.shape} {got.dtype}"
        assert rec.force_axis in (0, 1, 2) and np.isfinite(rec.depth_scale) and rec.depth_scale > 0
        assert all(
            np.isfinite(v)
            for v in (rec.intrinsics.fx, rec.intrinsics.fy, rec.intrinsics.cx, rec.intrinsics.cy)
        )
        assert isinstance(rec.meta, dict)
        assert len(rec.target) == len(rec)  # the force column models predict exists


@pytest.mark.parametrize(
    ("target", "old", "new", "match"),
    [
        (
            "rgb.npy",
            b"(4, 2, 3, 3)",
            b"(4, 2, 1, 3)",
            r"rgb\.npy has shape \[4, 2, 1, 3\], inconsistent with meta\.json",
        ),
        ("rgb.npy", b"(4, 2, 3, 3)", b"(4, 2, 3, 1)", r"rgb\.npy has shape"),
        ("force.npy", b"(4, 3)", b"(4, 2)", r"force\.npy has shape"),
        ("meta.json", b'"force_axis": 2', b'"force_axis": 5', r"meta\.json needs force_axis 0, 1 or 2"),
        ("meta.json", b'"depth_scale": 0.001', b'"depth_scale": -1', r"depth_scale > 0"),
    ],
)
def test_found_by_fuzzing_store(tmp_path: Path, target: str, old: bytes, new: bytes, match: str) -> None:
    """A damaged .npy header that describes a smaller array still loads; meta.json values out of range
    broke later code (IndexError on the target column). Both used to open silently."""
    folder = write_store(store_recording(), tmp_path / "store")
    path = folder / target
    data = path.read_bytes()
    assert old in data
    path.write_bytes(data.replace(old, new))
    for mmap in (True, False):
        with pytest.raises(StoreError, match=match):
            open_store(folder, mmap=mmap)


# -- ROS bags -------------------------------------------------------------------------------------------
@fuzz(40)
@given(data=st.data())
def test_rosbag_reader(tmp_path: Path, data) -> None:
    pytest.importorskip("rosbags")
    from forcevision.data.formats.rosbag import RosbagFormatError, read_rosbag
    from tests.unit.test_rosbag import TOPICS, write_ros1

    good = tmp_path / "good.bag"
    if not good.exists():
        write_ros1(good)
    bad = tmp_path / "bad.bag"
    bad.write_bytes(data.draw(mutated(good.read_bytes(), header=4096)))
    try:
        rec = read_rosbag(bad, topics=TOPICS, on_error=data.draw(st.sampled_from(["raise", "skip"])))
    except Exception as exc:  # noqa: BLE001
        event(outcome(exc))
        assert_documented(exc, (RosbagFormatError,), bad)
        return
    event("read ok")
    check_recording(rec)


def test_rosbag_reader_names_the_bag_for_a_bad_depth_encoding(tmp_path: Path) -> None:
    """The case the fuzzer found on an AVX2 machine's examples: a depth message whose encoding is
    ``06UC1`` (one byte of ``16UC1`` mutated) is refused with the bag's path, the topic and the message."""
    pytest.importorskip("rosbags")
    from forcevision.data.formats.rosbag import RosbagFormatError, read_rosbag
    from tests.unit.test_rosbag import TOPICS, write_ros1

    good = tmp_path / "good.bag"
    write_ros1(good)
    raw = good.read_bytes()
    assert b"16UC1" in raw
    bad = tmp_path / "bad_06UC1.bag"
    bad.write_bytes(raw.replace(b"16UC1", b"06UC1"))
    with pytest.raises(RosbagFormatError) as err:
        read_rosbag(bad, topics=TOPICS, on_error="raise")
    assert str(bad) in str(err.value) and "06UC1" in str(err.value)
