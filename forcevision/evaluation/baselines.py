"""Vision-free baselines scored by the same metric code as every model.

``median`` predicts the training median; ``nearest_frame`` copies the force of the training target
nearest in time in the same recording — the rule that shows how much a random split of a 30 fps video
measures interpolation in time rather than seeing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from forcevision.data.recording import Recording


def median_predictions(train_forces: np.ndarray, n: int) -> np.ndarray:
    """The training median, ``n`` times."""
    return np.full(n, float(np.median(train_forces)), dtype=np.float32)


def nearest_frame_predictions(
    recordings: Sequence[Recording],
    train: Sequence[tuple[int, np.ndarray]],
    evaluated: Sequence[tuple[int, np.ndarray]],
    fallback: float,
    values: Sequence[np.ndarray] | None = None,
) -> np.ndarray:
    """For each evaluated target, the force of the nearest-in-time training target of its recording.

    ``values`` (one array per recording, e.g. a force column other than the target's) replaces the copied
    ``recording.target``."""
    train_by_rec: dict[int, np.ndarray] = {}
    for rec, idx in train:
        train_by_rec[rec] = np.sort(np.concatenate([train_by_rec.get(rec, np.zeros(0, np.int64)), idx]))
    out = []
    for rec, idx in evaluated:
        tr = train_by_rec.get(rec)
        if tr is None or len(tr) == 0:
            out.append(np.full(len(idx), fallback, dtype=np.float32))
            continue
        t = recordings[rec].t
        tt = t[tr]
        pos = np.clip(np.searchsorted(tt, t[idx]), 1, len(tr) - 1) if len(tr) > 1 else np.zeros(len(idx), int)
        if len(tr) > 1:
            left, right = tr[pos - 1], tr[pos]
            nearest = np.where(np.abs(t[idx] - t[left]) <= np.abs(t[right] - t[idx]), left, right)
        else:
            nearest = np.full(len(idx), tr[0])
        out.append((recordings[rec].target if values is None else values[rec])[nearest])
    return np.concatenate(out).astype(np.float32) if out else np.zeros(0, np.float32)
