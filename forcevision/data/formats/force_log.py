"""Reader for a force-sensor log: a CSV with its own time column (any unit) and force column(s).

The log a user has next to a screen recording: a time column in seconds, milliseconds, microseconds or
nanoseconds (Unix time or counted from the start of the log), and the force as three columns (x, y, z)
or as one (the component the models predict, stored as z). Column names and the unit are found from
common names (ROS ``rostopic echo -p`` exports included) unless given; errors name the file and line.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np

from forcevision.data.formats.errors import FolderFormatError
from forcevision.data.sync import MAX_FORCE

__all__ = [
    "CSV_START",
    "FORCE_COLUMN_SETS",
    "SINGLE_FORCE_COLUMNS",
    "TIME_COLUMNS",
    "TIME_UNITS",
    "ForceLog",
    "ForceLogError",
    "csv_delimiter",
    "csv_text",
    "first_frame_ns",
    "detect_time_unit",
    "find_column",
    "read_force_log",
    "resolve_time_unit",
    "time_column_index",
    "to_ns",
]

#: time columns tried in this order (case-insensitive) when ``time_column`` is not given
TIME_COLUMNS = (
    "t_ns",
    "stamp",
    "field.header.stamp",  # rostopic echo -p: the sensor's own stamp …
    "%time",  # … and the time the message was received
    "time",
    "timestamp",
    "t",
    "time_s",
    "t_s",
    "time_ms",
    "t_ms",
    "time_us",
    "t_us",
)
#: nanoseconds per unit
TIME_UNITS = {"ns": 1, "us": 1_000, "ms": 1_000_000, "s": 1_000_000_000}
#: (x, y, z) force column names tried in this order (case-insensitive)
FORCE_COLUMN_SETS = (
    ("fx", "fy", "fz"),
    ("force_x", "force_y", "force_z"),
    ("field.wrench.force.x", "field.wrench.force.y", "field.wrench.force.z"),
    ("wrench.force.x", "wrench.force.y", "wrench.force.z"),
    ("force.x", "force.y", "force.z"),
)
#: a single force column (stored as z, the component the models predict), tried when no (x, y, z) set is
SINGLE_FORCE_COLUMNS = ("fz", "force_z", "field.wrench.force.z", "wrench.force.z", "force.z", "force", "f")
#: Unix times from 2001-09 to 2286 in each unit: a log whose first stamp lies in one is read in that unit
EPOCH_RANGES = {"s": (1e9, 1e10), "ms": (1e12, 1e13), "us": (1e15, 1e16), "ns": (1e18, 1e19)}
#: by row interval, the unit that puts the sampling rate at 10 Hz .. 10 kHz (interval 0.1 ms .. 100 ms)
INTERVAL_S = (1e-4, 1e-1)
#: stamps (ns) are kept within ±2**62 so that differences of two stay inside int64
MAX_ABS_NS = 2**62


#: ``video_start`` / folder ``fps`` runs: the first frame at the log's earliest time
CSV_START = "csv_start"


class ForceLogError(FolderFormatError):
    """The force CSV is missing, malformed or ambiguous; the message names the file (and line)."""


@dataclass
class ForceLog:
    """A parsed force log: stamps int64 ns [M], force float32 [M, 3], file lines, and how it was read."""

    path: Path
    stamps: np.ndarray
    force: np.ndarray
    lines: list[int]
    time_column: str
    time_unit: str
    unit_reason: str
    force_columns: dict[str, str | None]
    skipped: list[str] = field(default_factory=list)

    def describe(self) -> str:
        """One line for the sync report's notes: which columns were read, in which unit, and why."""
        cols = ", ".join(f"{axis}={name}" for axis, name in self.force_columns.items() if name)
        return (
            f"force log {self.path.name}: time column '{self.time_column}' read as {self.time_unit} "
            f"({self.unit_reason}); force columns {cols}"
        )


def csv_text(path: Path, error: type[ValueError] = ForceLogError) -> str:
    """The text of a CSV log (a UTF-8 BOM dropped); ``error`` names the file when it is missing or not text."""
    if not path.is_file():
        raise error(f"missing file {path}")
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{path} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def csv_delimiter(first_line: str) -> str:
    """``,`` unless the header has none and is separated by tabs or semicolons instead."""
    if "," in first_line:
        return ","
    return next((d for d in ("\t", ";") if d in first_line), ",")


def find_column(header: Sequence[str], name: str) -> int | None:
    """The index of column ``name`` in ``header`` (case-insensitive), or None."""
    lower = [h.lower() for h in header]
    return lower.index(name.lower()) if name.lower() in lower else None


def time_column_index(
    path: Path, header: list[str], given: str | None, error: type[ValueError] = ForceLogError
) -> int:
    """The time column: ``given`` (``time_column=``), else the first of :data:`TIME_COLUMNS` in the header."""
    if given is not None:
        idx = find_column(header, given)
        if idx is None:
            raise error(f"{path} has no time column '{given}' (time_column=); its columns: {header}")
        return idx
    for name in TIME_COLUMNS:
        idx = find_column(header, name)
        if idx is not None:
            return idx
    raise error(
        f"{path} has no time column: none of {', '.join(TIME_COLUMNS)}; its columns: {header}; "
        "name it with time_column=<column>"
    )


def _force_columns(path: Path, header: list[str], given: Sequence[str] | str | None) -> dict[str, int | None]:
    if given is not None:
        names = [given] if isinstance(given, str) else [str(g) for g in given]
        if len(names) not in (1, 3):
            raise ForceLogError(
                f"force_columns: give [x, y, z] or one column (stored as z), got {names} (for {path})"
            )
        idx = [find_column(header, n) for n in names]
        missing = [n for n, i in zip(names, idx, strict=True) if i is None]
        if missing:
            raise ForceLogError(
                f"{path} has no force column(s) {missing} (force_columns=); its columns: {header}"
            )
        return dict(zip("xyz", idx, strict=True)) if len(idx) == 3 else {"x": None, "y": None, "z": idx[0]}
    for names in FORCE_COLUMN_SETS:
        idx = [find_column(header, n) for n in names]
        if all(i is not None for i in idx):
            return dict(zip("xyz", idx, strict=True))
    for name in SINGLE_FORCE_COLUMNS:
        idx1 = find_column(header, name)
        if idx1 is not None:
            return {"x": None, "y": None, "z": idx1}
    tried = (
        ", ".join("/".join(s) for s in FORCE_COLUMN_SETS) + ", or one of " + ", ".join(SINGLE_FORCE_COLUMNS)
    )
    raise ForceLogError(
        f"{path} has no force columns ({tried}); its columns: {header}; name them with "
        "force_columns=[x,y,z] or force_columns=<one column>"
    )


def _decimal(text: str) -> Decimal:
    value = Decimal(text.strip())
    if not value.is_finite():
        raise InvalidOperation
    return value


def detect_time_unit(values: np.ndarray, column: str = "") -> tuple[str, str]:
    """The unit of a time column and why: a ``_ns/_us/_ms/_s`` name suffix, else Unix-time magnitude of the
    first stamp (with a plausible interval), else the median row interval read as 0.1 ms .. 100 ms."""
    for unit in TIME_UNITS:
        if column.lower().endswith(f"_{unit}"):
            return unit, f"auto: column name ends in _{unit}"
    v = np.asarray(values, dtype=np.float64)
    steps = np.diff(v)
    steps = steps[steps > 0]
    step = float(np.median(steps)) if len(steps) else None
    first = abs(float(v[0])) if len(v) else 0.0
    for unit, (lo, hi) in EPOCH_RANGES.items():
        if lo <= first < hi and (step is None or step * TIME_UNITS[unit] / 1e9 <= 10.0):
            return unit, f"auto: first stamp {first:.6g} is Unix time in {unit}"
    if step is None:
        raise ValueError(
            f"time column '{column}': cannot tell its unit (fewer than two increasing stamps); give time_unit="
        )
    for unit in ("s", "ms", "us", "ns"):
        if INTERVAL_S[0] < step * TIME_UNITS[unit] / 1e9 <= INTERVAL_S[1]:
            return (
                unit,
                f"auto: median row interval {step:.6g} {unit} = {1e9 / (step * TIME_UNITS[unit]):.4g} Hz",
            )
    unit = "s" if step * 1.0 <= INTERVAL_S[0] else "ns"
    return unit, f"auto: median row interval {step:.6g} is outside every unit's 10 Hz..10 kHz; guessed {unit}"


def resolve_time_unit(
    path: Path,
    times: Sequence[Decimal],
    column: str,
    time_unit: str | None,
    error: type[ValueError] = ForceLogError,
) -> tuple[str, str]:
    """(unit, how it was found) of a log's time column: ``time_unit`` as given, or detected (``auto``/None)
    from the column's name and values (:func:`detect_time_unit`); ``error`` names the file when it cannot."""
    if time_unit not in (None, "auto"):
        return str(time_unit), "given"
    try:
        return detect_time_unit(np.array([float(v) for v in times]), column)
    except ValueError as exc:
        raise error(f"{path}: {exc}") from None


def to_ns(value: Decimal | float | int | str, unit: str) -> int:
    """A time in ``unit`` as integer nanoseconds (exact for decimal text; half-even rounding)."""
    d = value if isinstance(value, Decimal) else Decimal(str(value))
    return int((d * TIME_UNITS[unit]).to_integral_value(ROUND_HALF_EVEN))


def read_force_log(
    path: str | Path,
    *,
    time_column: str | None = None,
    time_unit: str = "auto",
    force_columns: Sequence[str] | str | None = None,
    on_error: str = "raise",
) -> ForceLog:
    """Parse a force CSV with its own time column; the force is float32 [M, 3] (a single column → z, x = y = 0).

    With ``on_error="skip"`` empty, short, unparsable and non-finite rows are left out and described in
    ``ForceLog.skipped``; otherwise the first one raises, naming the file and line. Row order is kept (the
    synchroniser checks that the stamps increase, naming the line that does not).
    """
    path = Path(path)
    if time_unit not in ("auto", *TIME_UNITS):
        raise ValueError(f"time_unit: must be auto, {', '.join(TIME_UNITS)}; got '{time_unit}'")
    text = csv_text(path)
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=csv_delimiter(text.split("\n", 1)[0]))
    try:
        header = [c.strip() for c in next(reader)]
    except StopIteration:
        raise ForceLogError(f"{path} is empty") from None
    tcol = time_column_index(path, header, time_column)
    fcols = _force_columns(path, header, force_columns)
    used = [tcol, *(c for c in fcols.values() if c is not None)]
    times: list[Decimal] = []
    values: list[list[float]] = []
    lines: list[int] = []
    skipped: list[str] = []
    rows = [(reader.line_num, row) for row in reader]
    while rows and not any(c.strip() for c in rows[-1][1]):  # trailing blank lines are harmless
        rows.pop()
    for line, row in rows:
        problem = None
        if not any(c.strip() for c in row):
            problem = f"{path}, line {line}: empty row"
        elif len(row) <= max(used):
            problem = f"{path}, line {line}: {len(row)} values, the header has {len(header)}: {row!r}"
        else:
            try:
                stamp = _decimal(row[tcol])
            except (InvalidOperation, ValueError):
                problem = f"{path}, line {line}: time '{row[tcol]}' (column {header[tcol]}) is not a number"
            else:
                try:
                    vals = [0.0 if c is None else float(row[c]) for c in fcols.values()]
                except ValueError:
                    problem = f"{path}, line {line}: unparsable force value in {row!r}"
                else:
                    if not all(math.isfinite(v) and abs(v) <= MAX_FORCE for v in vals):
                        problem = f"{path}, line {line}: non-finite force {vals} (as float32)"
        if problem is not None:
            if on_error != "skip":
                raise ForceLogError(problem + " (on_error=skip drops such rows)")
            skipped.append(problem)
            continue
        times.append(stamp)
        values.append(vals)
        lines.append(line)
    if not times:
        raise ForceLogError(
            f"{path}: no usable data rows" + (f" (first problem: {skipped[0]})" if skipped else "")
        )
    column = header[tcol]
    unit, reason = resolve_time_unit(path, times, column, time_unit)
    stamps = np.empty(len(times), dtype=np.int64)
    for i, t in enumerate(times):
        ns = to_ns(t, unit)
        if abs(ns) > MAX_ABS_NS:
            raise ForceLogError(f"{path}, line {lines[i]}: time {t} {unit} is out of range (|t| ≤ 2**62 ns)")
        stamps[i] = ns
    return ForceLog(
        path=path,
        stamps=stamps,
        force=np.asarray(values, dtype=np.float32).reshape(-1, 3),
        lines=lines,
        time_column=column,
        time_unit=unit,
        unit_reason=reason,
        force_columns={axis: None if c is None else header[c] for axis, c in fcols.items()},
        skipped=skipped,
    )


def first_frame_ns(first_frame: Any, log: ForceLog) -> tuple[int, str]:
    """The log-clock time (ns) of the first frame, given in the log's unit or as :data:`CSV_START`, and how
    it was chosen (frame times counted from a frame rate need their start on the force log's clock)."""
    if first_frame is None or first_frame == CSV_START:
        return int(log.stamps.min()), f"{CSV_START} (first frame at the earliest time of {log.path.name})"
    if isinstance(first_frame, bool):
        first_frame = "invalid"
    try:
        value = Decimal(str(first_frame).strip())
        if not value.is_finite():
            raise InvalidOperation
    except InvalidOperation:
        raise ValueError(
            f"video_start: expected the CSV-clock time of the first frame (a number in the CSV's unit, "
            f"{log.time_unit}) or {CSV_START}, got {first_frame!r}"
        ) from None
    return to_ns(value, log.time_unit), f"given: {value} {log.time_unit}"
