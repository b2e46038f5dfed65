"""Train/val/test splits of window targets per recording: contiguous blocks with gaps, or random (paper)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from forcevision.data.recording import Recording
from forcevision.data.windows import WindowSpec, target_indices

SPLITS = ("train", "val", "test")
BLOCKED_FRACTIONS = (0.7, 0.1, 0.2)
RANDOM_FRACTIONS = (0.8, 0.05, 0.15)


def _check_fractions(fractions: Sequence[float]) -> np.ndarray:
    f = np.asarray(fractions, dtype=np.float64)
    if f.shape != (3,) or np.any(f < 0) or f.sum() <= 0:
        raise ValueError(f"fractions must be three non-negative numbers (train, val, test), got {fractions}")
    return f / f.sum()


def _sizes(n: int, f: np.ndarray) -> list[int]:
    n_train = int(round(f[0] * n))
    n_val = int(round(f[1] * n))
    n_val = min(n_val, n - n_train)
    return [n_train, n_val, n - n_train - n_val]


def _check_nonempty(
    out: dict[str, np.ndarray],
    f: np.ndarray,
    kind: str,
    name: str,
    n: int,
    fractions: Sequence[float],
    extra: str,
) -> None:
    for key, frac in zip(SPLITS, f, strict=True):
        if frac > 0 and len(out[key]) == 0:
            raise ValueError(
                f"{kind} split of recording '{name}': {key} is empty ({n} targets, fractions "
                f"{tuple(fractions)}{extra}); the recording is too short for this split"
            )


def blocked_split(
    targets: np.ndarray,
    fractions: Sequence[float] = BLOCKED_FRACTIONS,
    gap: int = 0,
    name: str = "?",
) -> dict[str, np.ndarray]:
    """Split targets (consecutive frames, time order) into blocks train | gap | val | gap | test.

    ``gap`` targets are dropped between adjacent non-empty blocks; with gap >= window length - 1, no window
    of one split shares a frame with a window of another. Test is the last block. A set with a positive
    fraction that ends empty raises ValueError naming the recording and the set; a zero fraction gives an
    empty set and no gap is spent on it.
    """
    t = np.sort(np.asarray(targets, dtype=np.int64))
    f = _check_fractions(fractions)
    if gap < 0:
        raise ValueError(f"gap must be >= 0, got {gap}")
    n_gaps = max(int(np.count_nonzero(f > 0)) - 1, 0)
    usable = max(len(t) - n_gaps * gap, 0)
    sizes = _sizes(usable, f)
    out: dict[str, np.ndarray] = {}
    pos = 0
    first = True
    for key, size, frac in zip(SPLITS, sizes, f, strict=True):
        if frac > 0 and not first:
            pos += gap
        if frac > 0:
            first = False
        out[key] = t[pos : pos + size]
        pos += size
    _check_nonempty(out, f, "blocked", name, len(t), fractions, f", gap {gap}")
    return out


def random_split(
    targets: np.ndarray,
    fractions: Sequence[float] = RANDOM_FRACTIONS,
    seed: int = 0,
    name: str = "?",
) -> dict[str, np.ndarray]:
    """The paper's protocol: a seeded random split of window targets (windows of different sets overlap).

    Each returned set is sorted. A set with a positive fraction that ends empty raises ValueError.
    """
    t = np.asarray(targets, dtype=np.int64)
    f = _check_fractions(fractions)
    perm = np.random.default_rng(seed).permutation(len(t))
    sizes = _sizes(len(t), f)
    bounds = np.cumsum([0, *sizes])
    out = {key: np.sort(t[perm[bounds[i] : bounds[i + 1]]]) for i, key in enumerate(SPLITS)}
    _check_nonempty(out, f, "random", name, len(t), fractions, f", seed {seed}")
    return out


def split_recordings(
    recordings: list[Recording],
    spec: WindowSpec,
    method: str = "blocked",
    margin: int = 0,
    fractions: Sequence[float] | None = None,
    seed: int = 0,
    gap: int | None = None,
) -> dict[str, list[tuple[int, np.ndarray]]]:
    """Split each recording's window targets; returns per split a list of (recording index, targets).

    ``method`` is "blocked" (default gap = window length - 1, so windows of different splits share no
    frame) or "random" (seed combined with the recording index). Default fractions: blocked 0.7/0.1/0.2,
    random 0.8/0.05/0.15.
    """
    if method not in ("blocked", "random"):
        raise ValueError(f"unknown split method {method!r}; expected 'blocked' or 'random'")
    out: dict[str, list[tuple[int, np.ndarray]]] = {key: [] for key in SPLITS}
    for i, rec in enumerate(recordings):
        targets = target_indices(len(rec), spec.lookbehind, spec.lookahead, margin)
        if method == "blocked":
            g = spec.length - 1 if gap is None else gap
            parts = blocked_split(targets, fractions or BLOCKED_FRACTIONS, gap=g, name=rec.name)
        else:
            parts = random_split(
                targets, fractions or RANDOM_FRACTIONS, seed=seed * 100003 + i, name=rec.name
            )
        for key in SPLITS:
            if len(parts[key]):
                out[key].append((i, parts[key]))
    return out
