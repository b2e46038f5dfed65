"""Reader for the Gao et al. 2018 layout (rgbimage*/, depthimage*/, Force_ori/*-force.txt) into a Recording."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import cv2
import numpy as np

from forcevision.data.recording import GAO2018_INTRINSICS, Intrinsics, Recording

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


def _read_frames(files: list[Path], depth: bool) -> np.ndarray:
    flag = cv2.IMREAD_UNCHANGED if depth else cv2.IMREAD_COLOR
    out: np.ndarray | None = None
    first_shape: tuple[int, ...] = ()
    for i, path in enumerate(files):
        img = cv2.imread(str(path), flag)
        if img is None:
            raise Gao2018FormatError(f"cannot decode image {path}")
        if depth and (img.dtype != np.uint16 or img.ndim != 2):
            raise Gao2018FormatError(
                f"depth image {path} must be single-channel 16-bit, got {img.dtype} with shape {img.shape}"
            )
        if out is None:
            first_shape = img.shape
            out = np.empty((len(files), *img.shape), dtype=img.dtype)
        elif img.shape != first_shape:
            raise Gao2018FormatError(
                f"image {path} has size {img.shape}, but the first frame {files[0].name} has {first_shape}"
            )
        if depth:
            out[i] = img
        else:
            cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=out[i])
    assert out is not None
    return out


def _read_force_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(path, newline="") as fh:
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
            if not row or all(not c.strip() for c in row):
                raise Gao2018FormatError(f"force file {path}, line {line}: empty row")
            try:
                stamp_txt = row[cols[STAMP_COLUMN]].strip()
                values = tuple(float(row[cols[c]]) for c in FORCE_COLUMNS)
                stamp = int(stamp_txt)
            except (IndexError, ValueError):
                raise Gao2018FormatError(
                    f"force file {path}, line {line}: missing or unparsable value in {row!r}"
                ) from None
            if not all(math.isfinite(v) for v in values):
                raise Gao2018FormatError(f"force file {path}, line {line}: non-finite force {values}")
            stamps.append(stamp)
            forces.append(values)  # type: ignore[arg-type]
    if not forces:
        raise Gao2018FormatError(f"force file {path} has no data rows")
    return np.asarray(forces, dtype=np.float32), np.asarray(stamps, dtype=np.int64)


def read_gao2018(root: str | Path, name: str | None = None) -> Recording:
    """Read one Gao 2018 recording; ``name`` is its id (e.g. "1-1"), needed only if root holds several.

    Frames data{1..N}.png are 1-based; RGB is converted from OpenCV's BGR to RGB; depth is 16-bit
    millimetres; frame i is synchronised with CSV row i (as upstream: frames carry no timestamps).
    """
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
    force, stamps = _read_force_csv(force_path)
    if len(force) != len(rgb_files):
        raise Gao2018FormatError(
            f"{force_path} has {len(force)} rows but {rgb_dir} has {len(rgb_files)} frames"
        )
    rgb = _read_frames(rgb_files, depth=False)
    depth = _read_frames(depth_files, depth=True)
    return Recording(
        name=rid,
        rgb=rgb,
        depth=depth,
        force=force,
        t=stamps,
        intrinsics=Intrinsics(*GAO2018_INTRINSICS),
        depth_scale=0.001,
        force_axis=2,
        meta={
            "source": str(root),
            "format": "gao2018",
            "recording_id": rid,
            "sync": "by_index",
            "n_frames": len(rgb_files),
        },
    )
