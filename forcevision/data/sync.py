"""Frame ↔ force synchronisation by timestamps (nearest or linear), with drop counts and a report."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

import numpy as np

METHODS = ("nearest", "linear")
ON_ERROR = ("raise", "skip")
#: stamps are nanosecond counts in 0..2**63-1, so int64 stamps and their differences cannot overflow
#: (readers reject a stamp outside this range with its file and line)
MAX_STAMP_NS = 2**63 - 1
#: forces are stored as float32: a larger text value would become inf (readers call it non-finite)
MAX_FORCE = float(np.finfo(np.float32).max)


class SyncError(ValueError):
    """Stamps that cannot be synchronised (duplicates, order, no overlap); the message names where."""


@dataclass
class SyncReport:
    """What synchronisation did: counts of frames kept and dropped, stamp problems, sync error, re-bias."""

    method: str
    tolerance_ms: float
    frames_in: int
    frames_kept: int
    dropped_no_force: int = 0
    dropped_bad_stamp: int = 0
    dropped_unreadable_frame: int = 0
    dropped_bad_force_row: int = 0
    duplicates: int = 0
    non_monotonic: int = 0
    error_ms_p50: float | None = None
    error_ms_p95: float | None = None
    error_ms_max: float | None = None
    rebias: list[float] | None = None
    rebias_source: str | None = None
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (goes into meta.json under ``sync``)."""
        return asdict(self)

    @classmethod
    def by_index(cls, n: int, note: str = "frames synchronised by index") -> SyncReport:
        """The report for data whose frame i is already paired with force sample i."""
        return cls(method="by_index", tolerance_ms=0.0, frames_in=n, frames_kept=n, notes=[note])


class SyncResult(NamedTuple):
    """Kept frame indices int64 [K], their forces float32 [K,3], and the report."""

    indices: np.ndarray
    force: np.ndarray
    report: SyncReport


def _where(i: int, label: str, lines: Sequence[int] | None) -> str:
    return f"{label} line {lines[i]}" if lines is not None else f"{label} index {i}"


def clean_frames(
    t: np.ndarray, on_error: str, label: str, lines: Sequence[int] | None
) -> tuple[np.ndarray, int, int]:
    """Indices of frames with strictly increasing stamps (later duplicates / backward stamps dropped)."""
    keep: list[int] = []
    dup = back = 0
    last: int | None = None
    for i, s in enumerate(t.tolist()):
        if last is not None and s <= last:
            kind = "duplicate" if s == last else "non-monotonic"
            if on_error == "raise":
                raise SyncError(
                    f"{kind} frame stamp at {_where(i, label, lines)}: {s} after {last} "
                    "(on_error=skip drops such frames)"
                )
            if s == last:
                dup += 1
            else:
                back += 1
            continue
        keep.append(i)
        last = s
    return np.asarray(keep, dtype=np.int64), dup, back


def _clean_force(
    stamps: np.ndarray, values: np.ndarray, on_error: str, label: str, lines: Sequence[int] | None
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Force samples sorted by stamp with duplicate stamps removed (first kept); counts both."""
    d = np.diff(stamps)
    back = int((d < 0).sum())
    if on_error == "raise":
        bad = np.flatnonzero(d <= 0)
        if len(bad):
            i = int(bad[0]) + 1
            kind = "duplicate" if d[bad[0]] == 0 else "non-monotonic"
            raise SyncError(
                f"{kind} force stamp at {_where(i, label, lines)}: {stamps[i]} after {stamps[i - 1]} "
                "(on_error=skip sorts and de-duplicates)"
            )
    order = np.argsort(stamps, kind="stable")
    s, v = stamps[order], values[order]
    first = np.ones(len(s), dtype=bool)
    first[1:] = s[1:] != s[:-1]
    dup = int((~first).sum())
    return s[first], v[first], dup, back


def apply_rebias(
    force: np.ndarray, rebias: Mapping[str, Any] | None
) -> tuple[np.ndarray, list[float] | None, str | None]:
    """Subtract a sensor offset: the mean of the first ``rest_frames`` frames, or a given ``value``."""
    if not rebias:
        return force, None, None
    keys = set(rebias) - {"rest_frames", "value"}
    if keys or ("rest_frames" in rebias) == ("value" in rebias):
        raise ValueError(f"rebias: give exactly one of rest_frames=N or value=[x,y,z], got {dict(rebias)}")
    if "rest_frames" in rebias:
        n = int(rebias["rest_frames"])
        if not 1 <= n <= len(force):
            raise ValueError(f"rebias.rest_frames={n}: must be between 1 and the {len(force)} kept frames")
        offset = force[:n].astype(np.float64).mean(axis=0)
        how = f"mean of first {n} frames"
    else:
        offset = np.asarray(rebias["value"], dtype=np.float64).reshape(-1)
        if offset.shape != (3,):
            raise ValueError(f"rebias.value must be [x, y, z], got {rebias['value']!r}")
        how = "given value"
    return (force - offset).astype(np.float32), [float(x) for x in offset], how


def synchronise(
    frame_t: np.ndarray,
    force_t: np.ndarray,
    force: np.ndarray,
    *,
    method: str = "nearest",
    tolerance_ms: float = 10.0,
    on_error: str = "raise",
    rebias: Mapping[str, Any] | None = None,
    frame_label: str = "frames",
    force_label: str = "force",
    frame_lines: Sequence[int] | None = None,
    force_lines: Sequence[int] | None = None,
) -> SyncResult:
    """Per-frame force from timestamped samples; frames without a sample within tolerance are dropped.

    nearest: the closest sample within ``tolerance_ms``. linear: interpolated between the two samples
    bracketing the frame when both are within 2×``tolerance_ms`` (an exact stamp match always counts).
    ``*_lines`` map array indices to file lines for error messages.
    """
    if method not in METHODS:
        raise ValueError(f"sync.method: unknown method '{method}'; valid: {', '.join(METHODS)}")
    if on_error not in ON_ERROR:
        raise ValueError(f"on_error: must be one of {', '.join(ON_ERROR)}, got '{on_error}'")
    if tolerance_ms <= 0:
        raise ValueError(f"sync.tolerance_ms must be > 0, got {tolerance_ms}")
    frame_t = np.asarray(frame_t, dtype=np.int64).reshape(-1)
    force_t = np.asarray(force_t, dtype=np.int64).reshape(-1)
    force = np.asarray(force, dtype=np.float64).reshape(len(force_t), -1)
    if len(force_t) == 0:
        raise SyncError(f"{force_label}: no force samples")
    finite = np.isfinite(force) & (np.abs(force) <= MAX_FORCE)  # as float32, the stored type
    if not finite.all():
        i = int(np.flatnonzero(~finite.all(axis=1))[0])
        raise SyncError(f"non-finite force value at {_where(i, force_label, force_lines)}")

    fidx, fdup, fback = clean_frames(frame_t, on_error, frame_label, frame_lines)
    st, sv, sdup, sback = _clean_force(force_t, force, on_error, force_label, force_lines)
    tol = int(round(tolerance_ms * 1e6))
    ft = frame_t[fidx]
    pos = np.searchsorted(st, ft, side="left")
    m = len(st)
    hi = np.clip(pos, 0, m - 1)
    lo = np.clip(pos - 1, 0, m - 1)
    d_hi = np.where(pos < m, st[hi] - ft, np.iinfo(np.int64).max)
    d_lo = np.where(pos > 0, ft - st[lo], np.iinfo(np.int64).max)
    if method == "nearest":
        use_lo = d_lo <= d_hi
        err = np.where(use_lo, d_lo, d_hi)
        ok = err <= tol
        vals = np.where(use_lo[:, None], sv[lo], sv[hi])
    else:
        exact = d_hi == 0
        inside = (pos > 0) & (pos < m)
        ok = exact | (inside & (d_lo <= 2 * tol) & (d_hi <= 2 * tol))
        span = np.maximum(st[hi] - st[lo], 1).astype(np.float64)
        w = np.where(exact, 1.0, d_lo / span)[:, None]
        vals = np.where(exact[:, None], sv[hi], sv[lo] * (1 - w) + sv[hi] * w)
        err = np.where(exact, 0, np.minimum(d_lo, d_hi))
    keep = fidx[ok]
    report = SyncReport(
        method=method,
        tolerance_ms=float(tolerance_ms),
        frames_in=len(frame_t),
        frames_kept=len(keep),
        dropped_no_force=int((~ok).sum()),
        dropped_bad_stamp=len(frame_t) - len(fidx),
        duplicates=fdup + sdup,
        non_monotonic=fback + sback,
    )
    if len(keep) == 0:
        raise SyncError(
            f"{frame_label} / {force_label}: "
            f"no frame has a force sample within {tolerance_ms} ms ({method}): frame stamps span "
            f"{frame_t.min()}..{frame_t.max()} ns, force stamps span {st[0]}..{st[-1]} ns (clock offset?)"
        )
    e_ms = err[ok].astype(np.float64) / 1e6
    report.error_ms_p50 = float(np.percentile(e_ms, 50))
    report.error_ms_p95 = float(np.percentile(e_ms, 95))
    report.error_ms_max = float(e_ms.max())
    out, report.rebias, report.rebias_source = apply_rebias(vals[ok].astype(np.float32), rebias)
    return SyncResult(keep, out.astype(np.float32), report)
