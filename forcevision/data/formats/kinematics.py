"""Reader for a robot-kinematics log (a CSV with its own time column), resampled to frame times.

Per tool the log holds a tip position (``x,y,z`` for one tool; ``psm1_x, psm1_y, psm1_z``, ``psm2_x`` …
or ``psm1_pos_x`` … for several), optionally an orientation (a quaternion ``qx,qy,qz,qw`` or a rotation
matrix ``r11 .. r33``) and a jaw angle (``jaw``). The time column and its unit are found as for the force
log (:mod:`forcevision.data.formats.force_log`); positions are stored in metres, their unit read from the
magnitude (a dVRK PSM's workspace lies within ±0.3 m, so values past 1 are millimetres) unless given.
:func:`resample_kinematics` gives the per-frame robot state in the synthetic benchmark's layout, which the
models read: per tool its tip, velocity and shaft axis (fields x0, y0, z0, vx0, …, az0, x1, …), then the
quaternions and jaw angles.
Errors name the file and the line (or the column) at fault.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np

from forcevision.data.formats.folder import FolderFormatError
from forcevision.data.formats.force_log import (
    TIME_UNITS,
    csv_delimiter,
    csv_text,
    find_column,
    resolve_time_unit,
    time_column_index,
    to_ns,
)
from forcevision.data.rotations import matrix_to_quaternion, quaternion_axis, sign_continuous, slerp

__all__ = [
    "DEFAULT_MAX_GAP_MS",
    "POSITION_UNITS",
    "KinematicsLog",
    "KinematicsLogError",
    "read_kinematics_csv",
    "resample_kinematics",
    "slerp",
]

#: metres per unit
POSITION_UNITS = {"m": 1.0, "mm": 1e-3}
#: a tip farther than this from the origin (in the log's numbers) means the log is in millimetres
MM_THRESHOLD = 1.0
#: a frame between two samples farther apart than this gets a NaN row (a hole in the log, not motion)
DEFAULT_MAX_GAP_MS = 50.0
#: |R·Rᵀ − I| and |det R − 1| above this: not a rotation matrix (logs print about six decimals)
ORTHO_TOL = 1e-3
#: a quaternion shorter than this cannot be normalised
MIN_QUAT_NORM = 1e-9
#: ``<tool>_x``, ``<tool>_pos_x``, ``<tool>.position.x`` … (case-insensitive); group 1 is the tool's prefix
_POSITION_X = re.compile(r"^(|.*?[_.])(?:pos[_.]|position[_.])?x$", re.IGNORECASE)
#: a prefix whose last word says the x is not a position (force, velocity, quaternion parts …)
_NOT_A_TOOL = {
    "acc", "accel", "acceleration", "ang", "angular", "effort", "euler", "f", "force", "linear", "omega", "q",
    "quat", "quaternion", "rot", "rpy", "torque", "twist", "vel", "velocity", "wrench", "orientation",
}  # fmt: skip
_QUAT_SETS = ("q{}", "q_{}", "quat_{}", "orientation_{}", "orientation.{}")
_JAW_NAMES = ("jaw", "jaw_angle", "gripper")
#: a tool's tip velocity, in the positions' unit per second (dVRK measured_cv's linear part)
_VELOCITY_SETS = ("v{}", "v_{}", "vel_{}", "velocity_{}", "linear_{}", "velocity.linear.{}")


class KinematicsLogError(FolderFormatError):
    """The kinematics CSV is missing, malformed or ambiguous; the message names the file and line or column."""


@dataclass
class KinematicsLog:
    """A parsed kinematics log: stamps int64 ns [N], tip positions float64 metres [N, T, 3], optional
    orientations as unit quaternions xyzw [N, T, 4] (sign-continuous) and jaw angles [N, T], and how it was
    read. A tool without orientation (or jaw) columns has NaN there when another tool has them."""

    path: Path
    t_ns: np.ndarray
    tools: list[str]
    positions: np.ndarray
    orientations: np.ndarray | None
    jaw: np.ndarray | None
    time_column: str
    time_unit: str
    time_unit_reason: str
    position_unit: str
    position_unit_reason: str
    columns: dict[str, dict[str, list[str]]]
    lines: list[int]
    notes: list[str] = field(default_factory=list)
    #: tip velocities in m/s [N, T, 3] where the log records them (vx, vy, vz columns; dVRK measured_cv);
    #: None → derived from the positions when resampled
    velocities: np.ndarray | None = None

    def describe(self) -> str:
        """One line for a report: the tools, the columns read and the units, with why."""
        return (
            f"kinematics log {self.path.name}: {len(self.t_ns)} samples, tools {', '.join(self.tools)}; time "
            f"column '{self.time_column}' read as {self.time_unit} ({self.time_unit_reason}); positions in "
            f"{self.position_unit} ({self.position_unit_reason})"
        )


def _tool_columns(path: Path, header: list[str], tools: list[str] | None) -> dict[str, dict[str, list[int]]]:
    """tool name → {"position": [x, y, z], "quaternion": [x, y, z, w] | "matrix": [r11 .. r33],
    "velocity": [vx, vy, vz], "jaw": [j]}."""
    found: dict[str, dict[str, list[int]]] = {}
    for col in header:
        m = _POSITION_X.match(col)
        if m is None:
            continue
        raw, base = col[:-1], m.group(1)
        name = base.rstrip("_.") or "tool"
        if base and re.split(r"[_.]", base.rstrip("_."))[-1].lower() in _NOT_A_TOOL:
            continue
        idx = [find_column(header, raw + axis) for axis in "xyz"]
        if any(i is None for i in idx) or name in found:
            continue
        entry: dict[str, list[int]] = {"position": [int(i) for i in idx if i is not None]}
        for pattern in _QUAT_SETS:
            q = [find_column(header, base + pattern.format(a)) for a in "xyzw"]
            if all(i is not None for i in q):
                entry["quaternion"] = [int(i) for i in q if i is not None]
                break
        else:
            r = [find_column(header, f"{base}r{i}{j}") for i in (1, 2, 3) for j in (1, 2, 3)]
            if all(i is not None for i in r):
                entry["matrix"] = [int(i) for i in r if i is not None]
        for pattern in _VELOCITY_SETS:
            v = [find_column(header, base + pattern.format(a)) for a in "xyz"]
            if all(i is not None for i in v):
                entry["velocity"] = [int(i) for i in v if i is not None]
                break
        jaw = next((i for n in _JAW_NAMES if (i := find_column(header, base + n)) is not None), None)
        if jaw is not None:
            entry["jaw"] = [jaw]
        found[name] = entry
    if not found:
        raise KinematicsLogError(
            f"{path} has no position columns (x/y/z, <tool>_x/_y/_z or <tool>_pos_x/_y/_z); its columns: {header}"
        )
    if tools is None:
        return found
    by_lower = {n.lower(): n for n in found}
    missing = [t for t in tools if t.lower() not in by_lower]
    if missing:
        raise KinematicsLogError(
            f"{path} has no position columns for tool(s) {missing} (tools=); found {list(found)}"
        )
    return {by_lower[t.lower()]: found[by_lower[t.lower()]] for t in tools}


def _number(path: Path, line: int, header: list[str], row: list[str], col: int) -> Decimal:
    cell = row[col].strip()
    try:
        value = Decimal(cell)
    except InvalidOperation:
        value = None
    if value is None or not value.is_finite() or not math.isfinite(float(value)):
        raise KinematicsLogError(
            f"{path}, line {line}: column '{header[col]}' value '{cell}' is not a finite number"
        )
    return value


def _position_unit(path: Path, positions: np.ndarray, given: str | None) -> tuple[str, str]:
    if given is not None:
        if given not in POSITION_UNITS:
            raise ValueError(
                f"position_unit: must be {' or '.join(POSITION_UNITS)}, got '{given}' (for {path})"
            )
        return given, "given"
    peak = float(np.max(np.abs(positions))) if positions.size else 0.0
    if peak > MM_THRESHOLD:
        return (
            "mm",
            f"auto: largest |coordinate| {peak:.4g} > {MM_THRESHOLD} (a PSM's workspace is within ±0.3 m)",
        )
    return "m", f"auto: largest |coordinate| {peak:.4g} ≤ {MM_THRESHOLD}"


def read_kinematics_csv(
    path: str | Path,
    *,
    time_column: str | None = None,
    time_unit: str | None = None,
    tools: list[str] | None = None,
    position_unit: str | None = None,
) -> KinematicsLog:
    """Parse a kinematics CSV: stamps (strictly increasing), per-tool tip positions in metres, optional unit
    quaternions (from ``qx..qw`` or ``r11..r33``, normalised and sign-continuous) and jaw angles.

    ``tools`` picks and orders tools by name (the prefix before ``_x``; ``tool`` for bare ``x,y,z``);
    ``time_unit`` is one of ns/us/ms/s (else detected), ``position_unit`` m or mm (else detected).
    """
    path = Path(path)
    if time_unit not in (None, "auto", *TIME_UNITS):
        raise ValueError(f"time_unit: must be auto, {', '.join(TIME_UNITS)}; got '{time_unit}'")
    text = csv_text(path, KinematicsLogError)
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=csv_delimiter(text.split("\n", 1)[0]))
    try:
        header = [c.strip() for c in next(reader)]
    except StopIteration:
        raise KinematicsLogError(f"{path} is empty") from None
    tcol = time_column_index(path, header, time_column, KinematicsLogError)
    cols = _tool_columns(path, header, tools)
    used = sorted({tcol, *(c for entry in cols.values() for group in entry.values() for c in group)})
    times: list[Decimal] = []
    rows: list[list[float]] = []
    lines: list[int] = []
    for row in reader:
        line = reader.line_num
        if not any(c.strip() for c in row):
            continue  # blank lines carry nothing
        if len(row) <= used[-1]:
            raise KinematicsLogError(f"{path}, line {line}: {len(row)} values, the header has {len(header)}")
        values = {c: _number(path, line, header, row, c) for c in used}
        stamp = values.pop(tcol)
        if times and stamp <= times[-1]:
            raise KinematicsLogError(
                f"{path}, line {line}: time {stamp} is not after the previous row's {times[-1]} (line {lines[-1]}); "
                "stamps must increase"
            )
        times.append(stamp)
        rows.append([float(values.get(c, 0.0)) for c in range(used[-1] + 1)])
        lines.append(line)
    if not times:
        raise KinematicsLogError(f"{path}: no data rows")
    column = header[tcol]
    unit, unit_reason = resolve_time_unit(path, times, column, time_unit, KinematicsLogError)
    t_ns = np.array([to_ns(t, unit) for t in times], dtype=np.int64)
    table = np.asarray(rows, dtype=np.float64)
    names = list(cols)
    raw_pos = np.stack([table[:, cols[n]["position"]] for n in names], axis=1)
    punit, preason = _position_unit(path, raw_pos, position_unit)
    notes: list[str] = []
    orientations = None
    if any("quaternion" in cols[n] or "matrix" in cols[n] for n in names):
        orientations = np.full((len(times), len(names), 4), np.nan)
        for k, n in enumerate(names):
            if "quaternion" in cols[n]:
                q = table[:, cols[n]["quaternion"]]
                norm = np.linalg.norm(q, axis=1)
                bad = np.flatnonzero(norm < MIN_QUAT_NORM)
                if len(bad):
                    raise KinematicsLogError(
                        f"{path}, line {lines[bad[0]]}: tool {n}'s quaternion has zero norm"
                    )
                orientations[:, k] = sign_continuous(q / norm[:, None])
            elif "matrix" in cols[n]:
                r = table[:, cols[n]["matrix"]].reshape(-1, 3, 3)
                err = np.abs(r @ r.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
                err = np.maximum(err, np.abs(np.linalg.det(r) - 1.0))
                bad = np.flatnonzero(err > ORTHO_TOL)
                if len(bad):
                    raise KinematicsLogError(
                        f"{path}, line {lines[bad[0]]}: tool {n}'s rotation matrix is not orthonormal with det +1 "
                        f"(|R·Rᵀ − I|, |det − 1| up to {err[bad[0]]:.3g} > {ORTHO_TOL})"
                    )
                orientations[:, k] = sign_continuous(matrix_to_quaternion(r))
            else:
                notes.append(f"tool {n} has no orientation columns: its quaternion is NaN")
    velocities = None
    if any("velocity" in cols[n] for n in names):
        velocities = np.full((len(times), len(names), 3), np.nan)
        for k, n in enumerate(names):
            if "velocity" in cols[n]:
                velocities[:, k] = table[:, cols[n]["velocity"]] * POSITION_UNITS[punit]
            else:
                notes.append(f"tool {n} has no velocity columns: its velocity is NaN")
    jaw = None
    if any("jaw" in cols[n] for n in names):
        jaw = np.full((len(times), len(names)), np.nan)
        for k, n in enumerate(names):
            if "jaw" in cols[n]:
                jaw[:, k] = table[:, cols[n]["jaw"][0]]
            else:
                notes.append(f"tool {n} has no jaw column: its jaw angle is NaN")
    return KinematicsLog(
        path=path,
        t_ns=t_ns,
        tools=names,
        positions=raw_pos * POSITION_UNITS[punit],
        orientations=orientations,
        jaw=jaw,
        time_column=column,
        time_unit=unit,
        time_unit_reason=unit_reason,
        position_unit=punit,
        position_unit_reason=preason,
        columns={n: {k: [header[c] for c in v] for k, v in cols[n].items()} for n in names},
        lines=lines,
        notes=notes,
        velocities=velocities,
    )


def resample_kinematics(
    log: KinematicsLog,
    frame_t_ns: np.ndarray,
    *,
    max_gap_ms: float = DEFAULT_MAX_GAP_MS,
    shaft_axis: str = "-z",
) -> tuple[np.ndarray, list[str], dict[str, Any]]:
    """The robot state at each frame time: state float32 [F, D], its field names and a report.

    Per tool k, in the synthetic benchmark's layout that the models read: x{k}, y{k}, z{k} (the tip),
    vx{k}, vy{k}, vz{k} (its velocity: the log's own where it records one, else central differences of the
    log's positions) and, where the log has orientations, ax{k}, ay{k}, az{k} (the shaft's unit axis, tip to
    handle, by ``shaft_axis``); after every tool's block, the quaternions qx{k} … qw{k} and the jaw angles
    jaw{k}. Positions, velocities and jaw angles are interpolated linearly between the two samples around a
    frame, orientations by slerp. A frame before the first or after the last sample, or strictly inside an
    interval longer than ``max_gap_ms``, gets a NaN row; the report counts them and gives the log's rate,
    span and gaps.
    """
    if max_gap_ms <= 0:
        raise ValueError(f"max_gap_ms must be > 0, got {max_gap_ms}")
    f = np.asarray(frame_t_ns, dtype=np.int64).ravel()
    t = log.t_ns
    n, n_tools = len(t), len(log.tools)
    max_gap_ns = int(round(max_gap_ms * 1e6))
    before = f < t[0]
    after = f > t[-1]
    inside = ~(before | after)
    i0 = np.clip(np.searchsorted(t, f, side="right") - 1, 0, max(n - 2, 0))
    i1 = np.minimum(i0 + 1, n - 1)
    w = np.zeros(len(f))
    dt = np.zeros(len(f), dtype=np.int64)
    if n > 1:
        dt[inside] = t[i1[inside]] - t[i0[inside]]
        w[inside] = (f[inside] - t[i0[inside]]) / dt[inside]
    in_gap = inside & (dt > max_gap_ns) & (w > 0) & (w < 1)
    valid = inside & ~in_gap

    def linear(a: np.ndarray) -> np.ndarray:
        return a[i0] + w.reshape(-1, *([1] * (a.ndim - 1))) * (a[i1] - a[i0])

    pos = linear(log.positions)  # [F, T, 3]
    if n > 1:
        vel = linear(np.gradient(log.positions, t.astype(np.float64) / 1e9, axis=0))
        velocity_source = "derived"
    else:
        vel, velocity_source = np.full_like(pos, np.nan), "none"
    if log.velocities is not None:  # a tool whose log records its velocity keeps it; the others derive it
        logged = np.isfinite(log.velocities).any(axis=(0, 2))
        vel[:, logged] = linear(log.velocities)[:, logged]
        velocity_source = (
            "log" if logged.all() else f"log for {int(logged.sum())} of {n_tools} tools, else derived"
        )
    blocks = [pos, vel]
    names = ["x", "y", "z", "vx", "vy", "vz"]
    quat = None
    if log.orientations is not None:
        quat = slerp(log.orientations[i0], log.orientations[i1], np.repeat(w[:, None], n_tools, axis=1))
        blocks.append(quaternion_axis(quat, shaft_axis))
        names += ["ax", "ay", "az"]
    per_tool = np.concatenate(blocks, axis=2)  # [F, T, 6 or 9]
    fields = [f"{a}{k}" for k in range(n_tools) for a in names]
    parts = [per_tool.reshape(len(f), -1)]
    if quat is not None:
        fields += [f"{a}{k}" for k in range(n_tools) for a in ("qx", "qy", "qz", "qw")]
        parts.append(quat.reshape(len(f), 4 * n_tools))
    if log.jaw is not None:
        fields += [f"jaw{k}" for k in range(n_tools)]
        parts.append(linear(log.jaw))
    state = np.concatenate(parts, axis=1)
    state[~valid] = np.nan
    steps = np.diff(t)
    gap_at = np.flatnonzero(steps > max_gap_ns)
    gaps = [
        {
            "after_line": log.lines[i],
            "start_ns": int(t[i]),
            "end_ns": int(t[i + 1]),
            "ms": float(steps[i]) / 1e6,
        }
        for i in gap_at
    ]
    report: dict[str, Any] = {
        "file": str(log.path),
        "samples": n,
        "tools": list(log.tools),
        "rate_hz": float(1e9 / np.median(steps)) if n > 1 else None,
        "span_ns": [int(t[0]), int(t[-1])],
        "span_s": float(t[-1] - t[0]) / 1e9,
        "max_gap_ms": float(max_gap_ms),
        "gaps": gaps[:50],
        "gaps_found": len(gaps),
        "frames": len(f),
        "frames_valid": int(valid.sum()),
        "frames_before_log": int(before.sum()),
        "frames_after_log": int(after.sum()),
        "frames_in_gaps": int(in_gap.sum()),
        "frames_nan": int((~valid).sum()),
        "time_unit": log.time_unit,
        "position_unit": log.position_unit,
        "velocity": velocity_source,
        "shaft_axis": shaft_axis if quat is not None else None,
        "notes": list(log.notes),
    }
    return state.astype(np.float32), fields, report
