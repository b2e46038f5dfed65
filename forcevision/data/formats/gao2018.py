"""Reader for the Gao et al. 2018 layout (rgbimage*/, depthimage*/, Force_ori/*-force.txt) into a Recording."""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import cv2
import numpy as np

from forcevision.data.recording import GAO2018_INTRINSICS, Intrinsics, Recording
from forcevision.data.sync import MAX_FORCE, MAX_STAMP_NS, SyncError, clean_frames

FORCE_COLUMNS = ("field.wrench.force.x", "field.wrench.force.y", "field.wrench.force.z")
STAMP_COLUMN = "field.header.stamp"
_FRAME_RE = re.compile(r"^data(\d+)\.png$")


class Gao2018FormatError(ValueError):
    """A file of a Gao 2018 recording is missing or malformed; the message names the file."""


def _find_dir(root: Path, prefix: str, name: str | None) -> Path:
    if name is not None:
        path = root / f"{prefix}{name}"
        if not path.is_dir():
            raise Gao2018FormatError(f"missing folder {path}")
        return path
    found = sorted(p for p in root.glob(f"{prefix}*") if p.is_dir())
    if not found:
        raise Gao2018FormatError(f"missing folder {root / (prefix + '*')}")
    if len(found) > 1:
        names = ", ".join(p.name for p in found)
        raise Gao2018FormatError(f"{root} holds several {prefix}* folders ({names}); pass name=")
    return found[0]


def _frame_files(folder: Path) -> list[Path]:
    numbers: dict[int, Path] = {}
    for p in folder.iterdir():
        m = _FRAME_RE.match(p.name)
        if m:
            numbers[int(m.group(1))] = p
    if not numbers:
        raise Gao2018FormatError(f"no data{{N}}.png frames in {folder}")
    n = max(numbers)
    missing = [i for i in range(1, n + 1) if i not in numbers]
    if missing:
        shown = ", ".join(f"data{i}.png" for i in missing[:10])
        more = f" and {len(missing) - 10} more" if len(missing) > 10 else ""
        raise Gao2018FormatError(f"{folder}: frames must be data1..data{n}.png; missing {shown}{more}")
    if 0 in numbers:
        raise Gao2018FormatError(f"{folder}: frame numbers are 1-based, found {numbers[0].name}")
    return [numbers[i] for i in range(1, n + 1)]


def _decode(path: Path, flag: int) -> tuple[np.ndarray | None, str]:
    data = path.read_bytes()
    if b"IEND" not in data[-16:]:
        return None, f"image {path} is truncated (no PNG end chunk)"
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    return img, "" if img is not None else f"cannot decode image {path}"


def _read_frames(files: list[Path], depth: bool, on_error: str, unreadable: dict[int, str]) -> np.ndarray:
    flag = cv2.IMREAD_UNCHANGED if depth else cv2.IMREAD_COLOR
    out: np.ndarray | None = None
    first_shape: tuple[int, ...] = ()
    first = files[0]
    for i, path in enumerate(files):
        img, problem = _decode(path, flag)
        if img is None:
            if on_error != "skip":
                raise Gao2018FormatError(f"{problem} (on_error=skip drops such frames)")
            unreadable[i] = problem
            continue
        if depth and (img.dtype != np.uint16 or img.ndim != 2):
            raise Gao2018FormatError(
                f"depth image {path} must be single-channel 16-bit, got {img.dtype} with shape {img.shape}"
            )
        if out is None:
            first_shape, first = img.shape, path
            out = np.zeros((len(files), *img.shape), dtype=img.dtype)
        elif img.shape != first_shape:
            raise Gao2018FormatError(
                f"image {path} has size {img.shape}, but the first frame {first.name} has {first_shape}"
            )
        if depth:
            out[i] = img
        else:
            cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=out[i])
    if out is None:
        raise Gao2018FormatError(f"no decodable frame among the {len(files)} files of {files[0].parent}")
    return out


def _csv_text(path: Path) -> io.StringIO:
    """The force file's text for ``csv.reader`` (UTF-8, a BOM dropped); other bytes name the file."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return io.StringIO(fh.read(), newline="")
    except UnicodeDecodeError as exc:
        raise Gao2018FormatError(
            f"force file {path} is not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None


def _read_force_csv(
    path: Path, on_error: str = "raise", bad: dict[int, str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Forces float32 [N,3] and stamps int64 [N], one per data row; with ``on_error="skip"`` an unusable
    row keeps its place (NaN force, stamp -1: frame i pairs with row i) and is described in ``bad``."""
    with _csv_text(path) as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise Gao2018FormatError(f"force file {path} is empty") from None
        cols = {}
        for col in (STAMP_COLUMN, *FORCE_COLUMNS):
            if col not in header:
                raise Gao2018FormatError(f"force file {path} has no column '{col}'")
            cols[col] = header.index(col)
        stamps: list[int] = []
        forces: list[tuple[float, float, float]] = []
        for row in reader:
            line = reader.line_num
            problem = None
            if not row or all(not c.strip() for c in row):
                problem = f"force file {path}, line {line}: empty row"
            else:
                try:
                    stamp_txt = row[cols[STAMP_COLUMN]].strip()
                    values = tuple(float(row[cols[c]]) for c in FORCE_COLUMNS)
                    stamp = int(stamp_txt)
                except (IndexError, ValueError):
                    problem = f"force file {path}, line {line}: missing or unparsable value in {row!r}"
                else:
                    if not 0 <= stamp <= MAX_STAMP_NS:
                        problem = (
                            f"force file {path}, line {line}: stamp {stamp} is out of range (ns, 0..2**63-1)"
                        )
                    elif not all(math.isfinite(v) and abs(v) <= MAX_FORCE for v in values):
                        problem = f"force file {path}, line {line}: non-finite force {values} (as float32)"
            if problem is not None:
                if on_error != "skip":
                    raise Gao2018FormatError(problem + " (on_error=skip drops its frame)")
                if bad is not None:
                    bad[len(forces)] = problem
                stamp, values = -1, (math.nan,) * 3
            stamps.append(stamp)
            forces.append(values)  # type: ignore[arg-type]
    if not forces:
        raise Gao2018FormatError(f"force file {path} has no data rows")
    return np.asarray(forces, dtype=np.float32), np.asarray(stamps, dtype=np.int64)


def read_gao2018(root: str | Path, name: str | None = None, on_error: str = "raise") -> Recording:
    """Read one Gao 2018 recording; ``name`` is its id (e.g. "1-1"), needed only if root holds several.

    Frames data{1..N}.png are 1-based; RGB is converted from OpenCV's BGR to RGB; depth is 16-bit
    millimetres; frame i is synchronised with CSV row i (as upstream: frames carry no timestamps), and
    stamps must strictly increase. ``on_error="skip"`` drops the frames whose image is unreadable, whose
    force row is empty/unparsable/non-finite or whose stamp repeats or goes back; ``meta["dropped"]``
    counts them by reason and ``meta["skipped"]`` says which.
    """
    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error: must be one of raise, skip, got '{on_error}'")
    root = Path(root)
    if not root.is_dir():
        raise Gao2018FormatError(f"missing folder {root}")
    rgb_dir = _find_dir(root, "rgbimage", name)
    rid = rgb_dir.name[len("rgbimage") :]
    depth_dir = _find_dir(root, "depthimage", rid)
    force_dir = root / "Force_ori"
    if not force_dir.is_dir():
        raise Gao2018FormatError(f"missing folder {force_dir}")
    force_path = force_dir / f"{rid}-force.txt"
    if not force_path.is_file():
        raise Gao2018FormatError(f"missing force file {force_path}")

    rgb_files = _frame_files(rgb_dir)
    depth_files = _frame_files(depth_dir)
    if len(rgb_files) != len(depth_files):
        raise Gao2018FormatError(
            f"{rgb_dir} has {len(rgb_files)} frames but {depth_dir} has {len(depth_files)}"
        )
    bad_rows: dict[int, str] = {}
    force, stamps = _read_force_csv(force_path, on_error, bad_rows)
    if len(force) != len(rgb_files):
        n, m = len(force), len(rgb_files)
        extra = (
            f"no force row for {rgb_files[n].name}..{rgb_files[-1].name}"
            if n < m
            else f"rows from line {m + 2} on have no frame"
        )
        raise Gao2018FormatError(f"{force_path} has {n} rows but {rgb_dir} has {m} frames ({extra})")
    unreadable: dict[int, str] = {}
    rgb = _read_frames(rgb_files, False, on_error, unreadable)
    depth = _read_frames(depth_files, True, on_error, unreadable)
    keep = np.ones(len(force), dtype=bool)
    keep[list(bad_rows) + list(unreadable)] = False
    ok = np.flatnonzero(keep)
    bad_stamp: dict[int, str] = {}
    try:
        clean, dup, back = clean_frames(stamps[ok], on_error, str(force_path), [int(i) + 2 for i in ok])
    except SyncError as exc:
        raise Gao2018FormatError(str(exc)) from None
    for i in np.setdiff1d(ok, ok[clean]).tolist():
        bad_stamp[i] = f"force file {force_path}, line {i + 2}: stamp {stamps[i]} does not increase"
    keep[list(bad_stamp)] = False
    if not keep.any():
        raise Gao2018FormatError(f"{root}: every frame was dropped (on_error=skip)")
    skipped = {**bad_rows, **unreadable, **bad_stamp}
    meta = {
        "source": str(root),
        "format": "gao2018",
        "recording_id": rid,
        "sync": "by_index",
        "n_frames": int(keep.sum()),
    }
    if skipped:
        meta["skip_report"] = {
            "frames_in": len(rgb_files),
            "dropped": {
                "unreadable_frame": len(set(unreadable) - set(bad_rows)),
                "bad_force_row": len(bad_rows),
                "bad_stamp": len(bad_stamp),
            },
            "duplicates": dup,
            "non_monotonic": back,
            "skipped": [f"{rgb_files[i].name}: {msg}" for i, msg in sorted(skipped.items())],
        }
    return Recording(
        name=rid,
        rgb=rgb[keep] if skipped else rgb,
        depth=depth[keep] if skipped else depth,
        force=force[keep] if skipped else force,
        t=stamps[keep] if skipped else stamps,
        intrinsics=Intrinsics(*GAO2018_INTRINSICS),
        depth_scale=0.001,
        force_axis=2,
        meta=meta,
    )
