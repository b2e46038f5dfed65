"""Errors broken down by condition: recording, view, specimen, force bin and contact phase, with counts.

A single MAE hides where a model fails. Reviewers ask whether it holds on every recording and
viewpoint, at large forces, and while the tissue is unloading, where viscoelastic hysteresis makes the
same indentation carry less force than while loading (a single-frame model cannot tell the two apart).

The contact phase of each frame comes from the reference force alone: ``rest`` below ``contact_n``
newtons of |F|, otherwise ``loading`` where |F| rises and ``unloading`` where it falls (the centred
difference of |F| over ``phase_frames`` frames each side, within contiguous frames of one recording).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["PHASES", "breakdown", "contact_phases"]

PHASES = ("rest", "loading", "unloading")


def contact_phases(reference: np.ndarray, contact_n: float = 2.0, phase_frames: int = 2) -> np.ndarray:
    """The phase of every frame of one contiguous sequence: an array of ``PHASES`` names."""
    magnitude = np.abs(np.asarray(reference, np.float64))
    n = len(magnitude)
    k = max(1, int(phase_frames))
    ahead = magnitude[np.minimum(np.arange(n) + k, n - 1)]
    behind = magnitude[np.maximum(np.arange(n) - k, 0)]
    rising = ahead - behind >= 0
    out = np.where(rising, "loading", "unloading").astype(object)
    out[magnitude < contact_n] = "rest"
    return out


def _mae_row(errors: Sequence[float], signed: Sequence[float]) -> dict[str, Any]:
    e = np.asarray(errors)
    return {"n": int(len(e)), "mae": float(e.mean()), "bias": float(np.mean(signed))}


def breakdown(
    rows: Iterable[Mapping[str, Any]],
    meta: Mapping[str, Mapping[str, Any]] | None = None,
    bin_width: float = 20.0,
    contact_n: float = 2.0,
    phase_frames: int = 2,
    conditions: Sequence[str] = ("view", "specimen", "tool"),
) -> dict[str, dict[str, dict[str, dict[str, Any]]]]:
    """split → condition → value → {n, mae, bias}; conditions: recording, each of the recordings' meta
    keys in ``conditions`` whose value varies, force_bin (|F| bins of ``bin_width``) and phase. ``bias`` is
    the signed error (prediction − reference) along the force's direction: negative means under-reach."""
    meta = {name: {k: v for k, v in m.items() if k in conditions} for name, m in (meta or {}).items()}
    groups: dict[str, dict[str, dict[str, list[tuple[float, float]]]]] = {}
    by_sequence: dict[tuple[str, str], list[tuple[int, float, float]]] = {}
    for row in rows:
        by_sequence.setdefault((str(row["split"]), str(row["recording"])), []).append(
            (int(row["frame"]), float(row["reference"]), float(row["prediction"]))
        )
    varying = sorted(
        key
        for key in {k for m in meta.values() for k in m}
        if len({str(m.get(key)) for m in meta.values()}) > 1
    )
    for (split, recording), items in sorted(by_sequence.items()):
        items.sort()
        frames = np.array([i[0] for i in items])
        ref = np.array([i[1] for i in items])
        pred = np.array([i[2] for i in items])
        phase = np.empty(len(items), dtype=object)
        cuts = [0, *(np.flatnonzero(np.diff(frames) != 1) + 1).tolist(), len(frames)]
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            phase[a:b] = contact_phases(ref[a:b], contact_n, phase_frames)
        direction = np.where(ref < 0, -1.0, 1.0)
        error, signed = np.abs(pred - ref), (pred - ref) * direction
        labels: dict[str, np.ndarray] = {
            "recording": np.full(len(items), recording, dtype=object),
            "force_bin": np.array(
                [
                    f"{int(b * bin_width)}–{int((b + 1) * bin_width)} N"
                    for b in (np.abs(ref) // bin_width).astype(int)
                ],
                dtype=object,
            ),
            "phase": phase,
        }
        for key in varying:
            labels[key] = np.full(len(items), str(meta.get(recording, {}).get(key)), dtype=object)
        split_groups = groups.setdefault(split, {})
        for condition, values in labels.items():
            for value, e, s in zip(values, error, signed, strict=True):
                split_groups.setdefault(condition, {}).setdefault(str(value), []).append((e, s))
    out: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    for split, conditions in groups.items():
        out[split] = {}
        for condition, values in conditions.items():
            order = (
                sorted(values, key=lambda v: int(v.split("–")[0]))
                if condition == "force_bin"
                else sorted(values)
            )
            out[split][condition] = {
                v: _mae_row([p[0] for p in values[v]], [p[1] for p in values[v]]) for v in order
            }
    return out
