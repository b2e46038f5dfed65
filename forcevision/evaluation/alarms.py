"""Excess-force alarms evaluated as events: over-threshold episodes, their onset latency, misses, false alarms.

The paper's stated clinical use is a warning when the tool presses too hard. A per-frame MAE says little
about that: what matters is whether each true over-threshold episode raises an alarm, how late, and how
often an alarm fires with no excess force. This module finds the episodes in a reference and a predicted
force sequence and matches them:

- an **episode** is a run of consecutive frames with ``|F| >= threshold``; predicted runs shorter than
  ``min_frames`` are dropped (debouncing a one-frame spike), and runs separated by at most ``merge_gap``
  frames are joined;
- a true episode is **detected** when a predicted episode overlaps it (widened by ``tolerance`` frames on
  each side); its **onset latency** is the first overlapping predicted onset minus the true onset
  (negative: early). Several predicted episodes inside one true episode count as one detection;
- a predicted episode that overlaps no (widened) true episode is a **false alarm**.

Latencies are in milliseconds from the frames' timestamps. A centred temporal head can only emit the
prediction of frame t once frame t + lookahead has arrived, so the **decision latency** adds that wait:
the time a live system would actually raise the alarm after the onset.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "AlarmSpec",
    "Episode",
    "Match",
    "alarm_report",
    "episodes",
    "match_episodes",
    "resolve_threshold",
]


@dataclass(frozen=True)
class Episode:
    """Frames ``start`` .. ``stop - 1`` of a sequence are over the threshold."""

    start: int
    stop: int

    def overlaps(self, other: Episode, tolerance: int = 0) -> bool:
        """True when the two share a frame once this episode is widened by ``tolerance`` frames."""
        return self.start - tolerance < other.stop and other.start < self.stop + tolerance


@dataclass(frozen=True)
class Match:
    """The outcome of matching one sequence: detected true episodes with their onset delay (frames)."""

    true: tuple[Episode, ...]
    predicted: tuple[Episode, ...]
    detected: tuple[tuple[Episode, int], ...]  # (true episode, index of the first predicted onset frame)
    missed: tuple[Episode, ...]
    false_alarms: tuple[Episode, ...]


@dataclass(frozen=True)
class AlarmSpec:
    """How alarms are defined: the threshold and the episode rules (see the module docstring)."""

    threshold: float  # newtons, on |F|
    min_frames: int = 2
    merge_gap: int = 2
    tolerance: int = 0

    def __post_init__(self) -> None:
        if not np.isfinite(self.threshold) or self.threshold <= 0:
            raise ValueError(f"alarm.threshold must be a positive number of newtons, got {self.threshold}")
        for key in ("min_frames", "merge_gap", "tolerance"):
            if int(getattr(self, key)) < 0:
                raise ValueError(f"alarm.{key} must be >= 0 frames, got {getattr(self, key)}")


def resolve_threshold(threshold: float | str, max_abs_force: float) -> float:
    """``threshold``: newtons (a number) or a fraction of the training max as ``"0.3max"``."""
    if isinstance(threshold, str):
        text = threshold.strip().lower()
        if text.endswith("max"):
            try:
                return float(text[:-3]) * float(max_abs_force)
            except ValueError:
                pass
        raise ValueError(
            f"alarm.threshold: '{threshold}' is neither newtons (e.g. 20) nor a fraction of the training "
            "max (e.g. 0.3max)"
        )
    return float(threshold)


def episodes(over: np.ndarray, min_frames: int = 1, merge_gap: int = 0) -> list[Episode]:
    """Runs of True in ``over``: runs at most ``merge_gap`` frames apart joined, then shorter ones dropped."""
    over = np.asarray(over, dtype=bool)
    if over.ndim != 1:
        raise ValueError(f"episodes: expected a 1-d sequence, got shape {over.shape}")
    edges = np.diff(np.concatenate([[0], over.astype(np.int8), [0]]))
    runs = [
        Episode(int(a), int(b))
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True)
    ]
    merged: list[Episode] = []
    for run in runs:
        if merged and run.start - merged[-1].stop <= merge_gap:
            merged[-1] = Episode(merged[-1].start, run.stop)
        else:
            merged.append(run)
    return [e for e in merged if e.stop - e.start >= max(1, min_frames)]


def match_episodes(reference: np.ndarray, prediction: np.ndarray, spec: AlarmSpec) -> Match:
    """True and predicted episodes of one contiguous sequence, matched as the module docstring says.

    The reference's episodes are not debounced (``min_frames`` and ``merge_gap`` apply to the alarm,
    i.e. the prediction): a short true excess still has to be caught."""
    reference, prediction = np.abs(np.asarray(reference, float)), np.abs(np.asarray(prediction, float))
    if reference.shape != prediction.shape:
        raise ValueError(
            f"match_episodes: reference {reference.shape} and prediction {prediction.shape} differ"
        )
    true = episodes(reference >= spec.threshold)
    predicted = episodes(prediction >= spec.threshold, spec.min_frames, spec.merge_gap)
    detected, missed = [], []
    for episode in true:
        hits = [p for p in predicted if episode.overlaps(p, spec.tolerance)]
        if hits:
            detected.append((episode, hits[0].start))
        else:
            missed.append(episode)
    false_alarms = [p for p in predicted if not any(t.overlaps(p, spec.tolerance) for t in true)]
    return Match(tuple(true), tuple(predicted), tuple(detected), tuple(missed), tuple(false_alarms))


def _segments(frames: np.ndarray) -> list[slice]:
    """Contiguous runs of frame indices (a random split leaves gaps; episodes never cross one)."""
    if len(frames) == 0:
        return []
    cuts = np.flatnonzero(np.diff(frames) != 1) + 1
    bounds = [0, *cuts.tolist(), len(frames)]
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _percentile(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def alarm_report(
    rows: Iterable[Mapping[str, Any]],
    spec: AlarmSpec,
    lookahead: int = 0,
    frame_period_ms: float | None = None,
) -> dict[str, dict[str, Any]]:
    """Alarm metrics per split from prediction rows (split, recording, frame, t [ns], reference, prediction).

    Per split: true episodes, detected, missed, false alarms and their rate per minute of evaluated
    frames, onset latency (ms; median and p90 over detected episodes) and the decision latency, which adds
    the head's ``lookahead`` wait (frames × the median frame period, or ``frame_period_ms``)."""
    by_sequence: dict[tuple[str, str], list[tuple[int, int, float, float]]] = {}
    for row in rows:
        key = (str(row["split"]), str(row["recording"]))
        by_sequence.setdefault(key, []).append(
            (int(row["frame"]), int(row["t"]), float(row["reference"]), float(row["prediction"]))
        )
    out: dict[str, dict[str, Any]] = {}
    for (split, _), items in sorted(by_sequence.items()):
        items.sort()
        frames = np.array([i[0] for i in items])
        t_ms = np.array([i[1] for i in items], dtype=np.float64) / 1e6
        ref = np.array([i[2] for i in items])
        pred = np.array([i[3] for i in items])
        acc = out.setdefault(
            split,
            {
                "episodes": 0,
                "detected": 0,
                "missed": 0,
                "false_alarms": 0,
                "minutes": 0.0,
                "_lat": [],
                "_dt": [],
            },
        )
        for seg in _segments(frames):
            match = match_episodes(ref[seg], pred[seg], spec)
            times = t_ms[seg]
            if len(times) > 1:
                steps = np.diff(times)
                acc["_dt"].extend(steps.tolist())
                acc["minutes"] += float((times[-1] - times[0] + np.median(steps)) / 60_000)
            acc["episodes"] += len(match.true)
            acc["detected"] += len(match.detected)
            acc["missed"] += len(match.missed)
            acc["false_alarms"] += len(match.false_alarms)
            acc["_lat"].extend(float(times[onset] - times[e.start]) for e, onset in match.detected)
    for acc in out.values():
        latencies, steps = acc.pop("_lat"), acc.pop("_dt")
        period = (
            frame_period_ms if frame_period_ms is not None else (float(np.median(steps)) if steps else 0.0)
        )
        wait = lookahead * period
        acc.update(
            threshold_n=spec.threshold,
            lookahead_frames=int(lookahead),
            false_alarms_per_min=acc["false_alarms"] / acc["minutes"] if acc["minutes"] > 0 else None,
            onset_latency_ms={"median": _percentile(latencies, 50), "p90": _percentile(latencies, 90)},
            decision_latency_ms={
                "median": None if not latencies else _percentile(latencies, 50) + wait,
                "p90": None if not latencies else _percentile(latencies, 90) + wait,
            },
            minutes=round(acc["minutes"], 4),
        )
    return out
