"""Numerical faults: NaN or Inf in recordings, cached features or the training loss, found and named.

``on_nan`` (``conf/train.yaml``) says what a fault does: ``stop`` (default) raises
:class:`NumericalFaultError` naming the recording and frame (or the batch and global step); ``skip``
drops every window that reads a non-finite value (as an input frame, its target or a feature) from the
splits before training, and skips training steps whose loss is not finite. The counts go to metrics.json
(``numerical_faults``). Checks are vectorised, one ``np.isfinite`` per array: integer arrays (RGB, stored
depth, stamps) cannot hold NaN and are not scanned.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from forcevision.data.recording import Recording
from forcevision.data.windows import WindowSpec

__all__ = [
    "ON_NAN",
    "NumericalFaultError",
    "apply_policy",
    "check_on_nan",
    "drop_nonfinite_windows",
    "feature_faults",
    "nonfinite_rows",
    "recording_faults",
]

ON_NAN = ("stop", "skip")
#: the recording arrays each modality's encoder input is computed from
SOURCES: dict[str, tuple[str, ...]] = {
    "rgb": ("rgb",),
    "rgb_change": ("rgb",),
    "depth": ("depth",),
    "points": ("depth",),
    "deformation": ("depth",),
    "indentation": ("depth", "state"),
    "state": ("state",),
}
#: frames listed in a message, at most
SHOWN = 5


class NumericalFaultError(ValueError):
    """A NaN or Inf in the data, the features or the loss, with ``on_nan=stop``; the message says where."""


def check_on_nan(value: object) -> str:
    """``value`` if it is a valid ``on_nan`` policy, else a ValueError naming the key."""
    text = str(value)
    if text not in ON_NAN:
        raise ValueError(f"on_nan: unknown value {value!r}; valid: {', '.join(ON_NAN)}")
    return text


def nonfinite_rows(array: np.ndarray | None) -> np.ndarray:
    """Bool [T]: rows (frames) of ``array`` holding any NaN or Inf; all False for integer arrays."""
    if array is None:
        return np.zeros(0, bool)
    a = np.asarray(array)
    if not np.issubdtype(a.dtype, np.inexact):
        return np.zeros(len(a), bool)
    return ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)


def _kind(values: np.ndarray) -> str:
    """The kind of the non-finite values given: NaN, Inf or NaN/Inf."""
    nan = bool(np.isnan(values).any())
    inf = bool(np.isinf(values).any())
    return "NaN/Inf" if nan and inf else "NaN" if nan else "Inf"


def _frames_text(frames: np.ndarray) -> str:
    shown = ", ".join(str(int(f)) for f in frames[:SHOWN])
    return shown + (f", … ({len(frames)} frames)" if len(frames) > SHOWN else "")


def recording_faults(
    recording: Recording, keys: Iterable[str], targets: bool = True
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Non-finite input frames and target frames of one recording: (bad input [T], bad target [T], reasons).
    ``targets=False`` (data without force, which is NaN by design) looks at the inputs only.

    Inputs are the arrays the modalities in ``keys`` are computed from (``SOURCES``), plus the scalars
    they are scaled by (depth_scale, intrinsics); a non-finite scalar makes every frame bad. Each reason
    names the array, the kind of value and the first frames.
    """
    n = len(recording)
    bad_input = np.zeros(n, bool)
    reasons: list[str] = []
    arrays = sorted({a for key in keys for a in SOURCES.get(key, ())})
    for name in arrays:
        arr = getattr(recording, name, None)
        rows = nonfinite_rows(arr)
        if rows.any():
            frames = np.flatnonzero(rows)
            reasons.append(f"{name} is {_kind(np.asarray(arr[frames]))} at frame {_frames_text(frames)}")
            bad_input |= rows
    if "depth" in arrays:
        scalars = {"depth_scale": recording.depth_scale, **vars(recording.intrinsics)}
        wrong = [k for k, v in scalars.items() if not np.isfinite(float(v))]
        if wrong:
            reasons.append(f"{', '.join(wrong)} not finite (every frame's depth input)")
            bad_input[:] = True
    target = recording.target
    bad_target = ~np.isfinite(target) if targets else np.zeros(n, bool)
    if bad_target.any():
        frames = np.flatnonzero(bad_target)
        reasons.append(f"target force is {_kind(target[frames])} at frame {_frames_text(frames)}")
    return bad_input, bad_target, reasons


def feature_faults(
    features: Mapping[str, np.ndarray], frames: np.ndarray, n_frames: int
) -> tuple[np.ndarray, list[str]]:
    """Frames among ``frames`` with a non-finite feature in any slot (bool [n_frames]), and why per slot.

    Frames not asked for are NaN by design (data/features.py) and are not looked at.
    """
    frames = np.asarray(frames, dtype=np.int64)
    bad = np.zeros(n_frames, bool)
    reasons = []
    for slot, arr in sorted(features.items()):
        if not len(frames):
            break
        values = arr[frames]
        rows = ~np.isfinite(values).all(axis=1)
        if rows.any():
            reasons.append(f"feature '{slot}' is {_kind(values[rows])} at frame {_frames_text(frames[rows])}")
            bad[frames[rows]] = True
    return bad, reasons


def drop_nonfinite_windows(
    splits: Mapping[str, Sequence[tuple[int, np.ndarray]]],
    spec: WindowSpec,
    bad_input: Mapping[int, np.ndarray],
    bad_target: Mapping[int, np.ndarray],
) -> tuple[dict[str, list[tuple[int, np.ndarray]]], int, dict[int, np.ndarray]]:
    """Splits without the windows that read a bad input frame or whose target is bad.

    ``bad_input`` / ``bad_target`` are bool [T] per recording index (absent: none bad). Returns the new
    splits, the number of windows dropped, and the bad frames those windows used (sorted, per recording).
    """
    out: dict[str, list[tuple[int, np.ndarray]]] = {}
    dropped = 0
    used: dict[int, set[int]] = {}
    for split, pairs in splits.items():
        kept = []
        for rec, targets in pairs:
            t = np.asarray(targets, dtype=np.int64)
            inp = bad_input.get(rec)
            tgt = bad_target.get(rec)
            window = spec.indices(t) if inp is not None and len(t) else None
            hit_input = inp[window] if window is not None else np.zeros((len(t), 0), bool)
            hit_target = tgt[t] if tgt is not None and len(t) else np.zeros(len(t), bool)
            bad = hit_input.any(axis=1) | hit_target
            if bad.any():
                frames = used.setdefault(rec, set())
                if window is not None:
                    frames.update(int(f) for f in np.unique(window[hit_input]))
                frames.update(int(f) for f in t[hit_target])
                dropped += int(bad.sum())
            if (~bad).any():
                kept.append((rec, t[~bad]))
        out[split] = kept
    return out, dropped, {rec: np.array(sorted(v), dtype=np.int64) for rec, v in sorted(used.items())}


def apply_policy(
    splits: Mapping[str, Sequence[tuple[int, np.ndarray]]],
    spec: WindowSpec,
    faults: Mapping[int, tuple[np.ndarray | None, np.ndarray | None, list[str]]],
    names: Sequence[str],
    on_nan: str,
    what: str,
) -> tuple[dict[str, list[tuple[int, np.ndarray]]], int, int]:
    """Apply ``on_nan`` to the faults found (recording index → bad inputs [T], bad targets [T], reasons).

    ``stop``: raise NumericalFaultError naming the recording and the first bad frame a window reads;
    ``skip``: return the splits without those windows, the windows dropped and the bad frames they read.
    Faults that no window reads change nothing.
    """
    bad_input = {r: f[0] for r, f in faults.items() if f[0] is not None}
    bad_target = {r: f[1] for r, f in faults.items() if f[1] is not None}
    kept, dropped, used = drop_nonfinite_windows(splits, spec, bad_input, bad_target)
    if not dropped:
        return {k: list(v) for k, v in splits.items()}, 0, 0
    if check_on_nan(on_nan) == "stop":
        rec, frames = next(iter(used.items()))
        raise NumericalFaultError(
            f"recording '{names[rec]}' frame {int(frames[0])}: {what} not finite ({'; '.join(faults[rec][2])}); "
            f"{dropped} window(s) of the splits read such frames. Fix the data, or set on_nan=skip to drop "
            "those windows (counted in metrics.json)"
        )
    return kept, dropped, sum(len(v) for v in used.values())
