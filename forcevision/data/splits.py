"""Train/val/test splits of window targets: blocks with gaps, random (paper), or held-out recordings.

``by_recording`` and ``by_meta`` test on whole recordings that training never saw (another specimen,
camera view or material), which measures generalisation rather than interpolation in time.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from forcevision.data.recording import Recording
from forcevision.data.windows import WindowSpec

SPLITS = ("train", "val", "test")
#: the split held out of every val part for calibrating prediction intervals (data.split.calibration)
CALIBRATION_SPLIT = "calib"
METHODS = ("blocked", "random", "by_recording", "by_meta")
BLOCKED_FRACTIONS = (0.7, 0.1, 0.2)
RANDOM_FRACTIONS = (0.8, 0.05, 0.15)
#: N: a frame is in a press where the force's magnitude exceeds this (data.split.press_contact)
PRESS_CONTACT = 3.0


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


def press_spans(magnitude: np.ndarray, contact: float = PRESS_CONTACT) -> list[tuple[int, int]]:
    """(first, last) position of every contiguous stretch of ``magnitude`` above ``contact``."""
    inside = np.asarray(magnitude) > float(contact)
    edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(np.int8), 0]))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def keep_last_presses(
    targets: np.ndarray, force: np.ndarray, n: int, contact: float = PRESS_CONTACT, name: str = "?"
) -> np.ndarray:
    """The training targets from just after the press before the last ``n`` on: a training block of ``n``
    presses (and the rest frames among them), the ones nearest to val and test, for a learning curve
    (data.split.train_presses). Val, test and the gaps stay as they were. ``force`` is the recording's
    [T, 3] (or [T]) force; a press is a stretch of consecutive targets whose |F| exceeds ``contact`` N, and
    one the block's end cuts short is not counted (its frames, after the last counted press, are kept).
    Fewer than ``n`` presses is a ValueError naming the recording."""
    try:
        whole_number = not isinstance(n, bool) and int(n) == n and n >= 1
    except (TypeError, ValueError):
        whole_number = False
    if not whole_number:
        raise ValueError(f"data.split.train_presses: expected a number of presses >= 1, got {n!r}")
    t = np.sort(np.asarray(targets, dtype=np.int64))
    f = np.asarray(force, dtype=np.float64)[t]
    magnitude = np.linalg.norm(f, axis=1) if f.ndim == 2 else np.abs(f)
    runs = _consecutive_press_runs(t, magnitude, contact)
    if runs and runs[-1][1] == len(t) - 1:  # cut short by the block's end: kept, but not a press to count
        runs = runs[:-1]
    if len(runs) < n:
        raise ValueError(
            f"data.split.train_presses={int(n)}: recording '{name}' has {len(runs)} press(es) with |F| > "
            f"{contact:g} N completed in its training block; lower it (or data.split.press_contact)"
        )
    cut = runs[-int(n) - 1][1] + 1 if len(runs) > n else 0
    return t[cut:]


def _consecutive_press_runs(t: np.ndarray, magnitude: np.ndarray, contact: float) -> list[tuple[int, int]]:
    """:func:`press_spans` over the positions of ``t``, a press also ending where the frames jump."""
    runs = []
    breaks = np.flatnonzero(np.diff(t) != 1) + 1
    for lo, hi in zip(np.r_[0, breaks], np.r_[breaks, len(t)], strict=True):
        runs += [(lo + a, lo + b) for a, b in press_spans(magnitude[lo:hi], contact)]
    return runs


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


def hold_out_calibration(
    splits: dict[str, list[tuple[int, np.ndarray]]], share: float, names: Sequence[str]
) -> dict[str, list[tuple[int, np.ndarray]]]:
    """Move the last ``share`` of every val part (per recording, in time order) into a ``calib`` split.

    Prediction intervals calibrated on the frames that also picked the checkpoint and stopped training
    are optimistic: the checkpoint kept is the one whose val error happened to be smallest. The calib
    frames are never monitored; they only calibrate. No gap is spent between the two: neither is trained
    on, and a window that reads frames of both leaks no label into training. ``share`` 0 gives an empty
    calib split; a val part too short to keep a frame on each side raises ValueError naming its
    recording (``names``: the recordings' names, by index).
    """
    if not 0.0 <= share < 1.0:
        raise ValueError(f"data.split.calibration must be in [0, 1) (a share of each val block), got {share}")
    out = {k: list(v) for k, v in splits.items()}
    out[CALIBRATION_SPLIT] = []
    if share == 0.0:
        return out
    kept = []
    for rec, idx in splits["val"]:
        n_calib = int(round(share * len(idx)))
        if n_calib == 0 or n_calib == len(idx):
            raise ValueError(
                f"data.split.calibration={share}: the val block of recording '{names[rec]}' has {len(idx)} target "
                "frames, too few to keep some for val and hold some out for calibration; use a larger val "
                "fraction or data.split.calibration=0"
            )
        kept.append((rec, idx[: len(idx) - n_calib]))
        out[CALIBRATION_SPLIT].append((rec, idx[len(idx) - n_calib :]))
    out["val"] = kept
    return out


def _as_list(value: Any) -> list[Any]:
    """A config value that may be one item or a list of items, as a list (None → [])."""
    if value is None:
        return []
    if isinstance(value, (str, int, float)):
        return [value]
    return list(value)


def _matches(value: Any, wanted: Sequence[Any]) -> bool:
    """True if a meta value equals one of ``wanted`` (also by string form: CLI overrides give 0 or "0")."""
    return any(value == w or str(value) == str(w) for w in wanted)


def _held_out_by_recording(
    recordings: list[Recording], test: Any, val: Any, leave_out: Any
) -> tuple[list[int], list[int]]:
    """Indices of the test and val recordings named by split.test / split.val / split.leave_out."""
    names = [r.name for r in recordings]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"by_recording split needs unique recording names; duplicated: {dup}")
    available = f"available recordings: {names}"

    def lookup(items: list[Any], option: str) -> list[int]:
        unknown = [x for x in items if str(x) not in names]
        if unknown:
            raise ValueError(f"data.split.{option}: unknown recording name(s) {unknown}; {available}")
        return sorted({names.index(str(x)) for x in items})

    if leave_out is not None:
        if test is not None:
            raise ValueError("data.split: give either test (recording names) or leave_out, not both")
        if isinstance(leave_out, bool) or not isinstance(leave_out, (int, np.integer, str)):
            raise ValueError(f"data.split.leave_out must be a recording index or name, got {leave_out!r}")
        if isinstance(leave_out, str):
            test_idx = lookup([leave_out], "leave_out")
        elif not 0 <= int(leave_out) < len(recordings):
            raise ValueError(
                f"data.split.leave_out: index {leave_out} out of range for {len(recordings)} recordings; "
                f"{available}"
            )
        else:
            test_idx = [int(leave_out)]
    else:
        test_idx = lookup(_as_list(test), "test")
        if not test_idx:
            raise ValueError(
                "by_recording split: test is empty because neither data.split.test nor data.split.leave_out "
                f"names a recording; {available}"
            )
    val_idx = lookup(_as_list(val), "val")
    both = sorted(set(test_idx) & set(val_idx))
    if both:
        raise ValueError(
            f"by_recording split: recording(s) {[names[i] for i in both]} are in both test and val"
        )
    return test_idx, val_idx


def _held_out_by_meta(
    recordings: list[Recording], key: Any, test_values: Any, val_values: Any
) -> tuple[list[int], list[int]]:
    """Indices of the recordings whose meta[key] is in split.test_values / split.val_values."""
    if not key:
        raise ValueError(
            "by_meta split needs data.split.key, the Recording.meta key to hold out by (e.g. view)"
        )
    missing = [r.name for r in recordings if key not in r.meta]
    if missing:
        keys = sorted(set.intersection(*(set(r.meta) for r in recordings))) if recordings else []
        raise ValueError(
            f"by_meta split: recording(s) {missing} have no meta key {key!r}; keys all recordings have: {keys}"
        )
    values = [r.meta[key] for r in recordings]
    available = sorted({str(v) for v in values})

    def lookup(items: list[Any], option: str) -> list[int]:
        unknown = [w for w in items if not any(_matches(v, [w]) for v in values)]
        if unknown:
            raise ValueError(
                f"data.split.{option}: unknown value(s) {unknown} of meta key {key!r}; available values: "
                f"{available}"
            )
        return [i for i, v in enumerate(values) if items and _matches(v, items)]

    tests = _as_list(test_values)
    if not tests:
        raise ValueError(
            f"by_meta split: test is empty because data.split.test_values is empty; available values of "
            f"{key!r}: {available}"
        )
    test_idx = lookup(tests, "test_values")
    val_idx = lookup(_as_list(val_values), "val_values")
    both = sorted(set(test_idx) & set(val_idx))
    if both:
        raise ValueError(
            f"by_meta split: recording(s) {[recordings[i].name for i in both]} match both test_values and "
            "val_values"
        )
    return test_idx, val_idx


def held_out_recordings(recordings: Sequence[Recording], held_out: Any) -> set[int]:
    """The indices ``data.split.held_out`` names: null → none, N → the last N recordings, names → those.

    At least one recording must stay for training; an unknown name is refused with the recordings' names."""
    if held_out is None:
        return set()
    n = len(recordings)
    if isinstance(held_out, int) and not isinstance(held_out, bool):
        if not 0 <= held_out < n:
            raise ValueError(
                f"data.split.held_out: {held_out} recordings held out of {n}; keep at least one for training"
            )
        return set(range(n - held_out, n))
    names = [r.name for r in recordings]
    wanted = [str(v) for v in _as_list(held_out)]
    unknown = [w for w in wanted if w not in names]
    if unknown:
        raise ValueError(f"data.split.held_out: no recording named {unknown}; the recordings are {names}")
    idx = {names.index(w) for w in wanted}
    if len(idx) == n:
        raise ValueError("data.split.held_out: every recording is held out; keep at least one for training")
    return idx


def split_recordings(
    recordings: list[Recording],
    spec: WindowSpec,
    method: str = "blocked",
    margin: int = 0,
    fractions: Sequence[float] | None = None,
    seed: int = 0,
    gap: int | None = None,
    *,
    test: Any = None,
    val: Any = None,
    leave_out: int | str | None = None,
    key: str | None = None,
    test_values: Any = None,
    val_values: Any = None,
    calibration: float = 0.0,
    held_out: Any = None,
    train_presses: int | None = None,
    press_contact: float = PRESS_CONTACT,
) -> dict[str, list[tuple[int, np.ndarray]]]:
    """Split the recordings' window targets; returns per split (train, val, calib, test) a list of
    (recording index, targets).

    ``method``:

    - "blocked" (default): per recording train | gap | val | gap | test (default gap = max(window length - 1, 2·margin),
      so windows of different splits share no frame; default fractions 0.7/0.1/0.2); ``held_out`` (a count: the
      last N recordings, or names) adds whole recordings to test, so that test holds presses no training
      recording made as well as the later blocks of those it did;
    - "random": the paper's seeded random split per recording (seed combined with the recording index;
      default fractions 0.8/0.05/0.15);
    - "by_recording": whole recordings are test — ``test`` (names) or ``leave_out`` (one index or name,
      leave-one-recording-out) — and val is ``val`` (names) if given; train is the rest;
    - "by_meta": recordings whose ``meta[key]`` is in ``test_values`` are test, in ``val_values`` val.

    For the last two, without named val recordings val is the last block of every training recording
    (share fractions[1] / (fractions[0] + fractions[1]), after ``gap``), so early stopping never sees a
    test recording. Unknown names or values, and a train or test set left empty, raise ValueError.

    ``train_presses`` (blocked only): each recording's training block keeps only its last N presses
    (:func:`keep_last_presses`, |F| > ``press_contact`` N), for a learning curve over the amount of data.

    ``calibration`` > 0 then moves that share of the end of every val part into the ``calib`` split
    (:func:`hold_out_calibration`): frames for calibrating prediction intervals that no checkpoint
    selection saw.
    """
    if method not in METHODS:
        raise ValueError(f"unknown split method {method!r}; expected one of {', '.join(METHODS)}")
    by_recording = {"test": test, "val": val, "leave_out": leave_out}
    by_meta = {"key": key, "test_values": test_values, "val_values": val_values}
    for owner, options in (("by_recording", by_recording), ("by_meta", by_meta)):
        given = [k for k, v in options.items() if v is not None]
        if given and method != owner:
            raise ValueError(f"data.split.{given[0]} is only used by method {owner!r}, not {method!r}")
    # the default gap covers this head's window and the longest window any head is scored with
    # (2·margin + 1, data.margin), so no window of one split shares a frame with another's and every head
    # of an ablation gets the same train/val/test frames
    g = max(spec.length - 1, 2 * margin) if gap is None else gap
    out: dict[str, list[tuple[int, np.ndarray]]] = {k: [] for k in SPLITS}
    targets = [spec.targets(len(rec), margin) for rec in recordings]
    if held_out is not None and method != "blocked":
        raise ValueError(f"data.split.held_out is only used by method 'blocked', not {method!r}")
    if train_presses is not None and method != "blocked":
        raise ValueError(f"data.split.train_presses is only used by method 'blocked', not {method!r}")
    whole = held_out_recordings(recordings, held_out)
    if method in ("blocked", "random"):
        for i, rec in enumerate(recordings):
            if i in whole:
                if len(targets[i]):
                    out["test"].append((i, targets[i]))
                continue
            if method == "blocked":
                parts = blocked_split(targets[i], fractions or BLOCKED_FRACTIONS, gap=g, name=rec.name)
                if train_presses is not None and len(parts["train"]):
                    parts["train"] = keep_last_presses(
                        parts["train"], rec.force, train_presses, press_contact, rec.name
                    )
            else:
                parts = random_split(
                    targets[i], fractions or RANDOM_FRACTIONS, seed=seed * 100003 + i, name=rec.name
                )
            for k in SPLITS:
                if len(parts[k]):
                    out[k].append((i, parts[k]))
        return hold_out_calibration(out, calibration, [r.name for r in recordings])

    if method == "by_recording":
        test_idx, val_idx = _held_out_by_recording(recordings, test, val, leave_out)
    else:
        test_idx, val_idx = _held_out_by_meta(recordings, key, test_values, val_values)
    train_idx = [i for i in range(len(recordings)) if i not in test_idx and i not in val_idx]
    if not train_idx:
        held = {"test": [recordings[i].name for i in test_idx], "val": [recordings[i].name for i in val_idx]}
        raise ValueError(
            f"{method} split: train is empty because every one of the {len(recordings)} recordings is held "
            f"out ({held})"
        )
    f = _check_fractions(fractions or BLOCKED_FRACTIONS)
    for i in sorted({*train_idx, *val_idx, *test_idx}):
        if i in test_idx or i in val_idx:
            if len(targets[i]):
                out["test" if i in test_idx else "val"].append((i, targets[i]))
        elif val_idx:
            out["train"].append((i, targets[i]))
        else:
            parts = blocked_split(targets[i], (f[0], f[1], 0.0), gap=g, name=recordings[i].name)
            for k in ("train", "val"):
                if len(parts[k]):
                    out[k].append((i, parts[k]))
    for k, idx in (("train", train_idx), ("test", test_idx), ("val", val_idx)):
        if idx and not out[k]:
            raise ValueError(
                f"{method} split: {k} is empty because its recordings {[recordings[i].name for i in idx]} "
                f"have no target frame (window {spec.length}, margin {margin})"
            )
    return hold_out_calibration(out, calibration, [r.name for r in recordings])
