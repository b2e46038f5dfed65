"""Feature-cache building shared by the ranks of a multi-process run: each encodes a share, all read all.

The ranks assemble their run before any process group exists (Lightning's launcher, torchrun and SLURM
start them; ``Trainer.fit`` sets the group up), so they meet through files in the cache folder, which
must be shared by every rank (one machine, or a shared file system across nodes), not through
collectives. Rank ``r > 0`` writes the frames it encoded as a part file beside the entry; rank 0 waits
for the parts, merges them into the entry (one atomic write) and removes them; the other ranks wait for
the complete entry. A rank that waits longer than ``timeout_s`` raises :class:`ShardTimeoutError`
naming the files it waited for.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["DEFAULT_TIMEOUT_S", "TIMEOUT_ENV", "Shard", "ShardTimeoutError", "exchange", "timeout_s"]

#: how long a rank waits for the other ranks' shares (they encode as many frames as it did, but may start
#: later: Lightning's launcher starts the other local ranks only once the first one built its trainer)
DEFAULT_TIMEOUT_S = 600.0
#: ``FORCEVISION_SHARD_TIMEOUT_S=<seconds>`` overrides it (a slow shared file system, a slow start)
TIMEOUT_ENV = "FORCEVISION_SHARD_TIMEOUT_S"


def timeout_s() -> float:
    """The wait for the other ranks: ``$FORCEVISION_SHARD_TIMEOUT_S`` seconds, else the default (600)."""
    text = os.environ.get(TIMEOUT_ENV, "").strip()
    if not text:
        return DEFAULT_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise ValueError(f"{TIMEOUT_ENV}: expected a positive number of seconds, got {text!r}")
    return value


class ShardTimeoutError(TimeoutError):
    """A rank waited too long for the other ranks' feature-cache shares."""


@dataclass(frozen=True)
class Shard:
    """This process's place among ``world`` ranks that build one feature cache together."""

    rank: int
    world: int
    timeout_s: float = DEFAULT_TIMEOUT_S
    poll_s: float = 0.2

    def __post_init__(self) -> None:
        if not 0 <= int(self.rank) < int(self.world):
            raise ValueError(f"Shard: rank must be in [0, world), got rank={self.rank}, world={self.world}")
        if not self.timeout_s > 0:
            raise ValueError(f"Shard: timeout_s must be a positive number of seconds, got {self.timeout_s}")

    def share(self, frames: np.ndarray) -> np.ndarray:
        """This rank's frames: every ``world``-th from position ``rank`` (disjoint; sizes differ by ≤ 1)."""
        return np.asarray(frames)[self.rank :: self.world]

    def part(self, entry: Path, rank: int) -> Path:
        """Where rank ``rank`` leaves its share of ``entry`` for rank 0."""
        return entry.with_name(f"{entry.stem}.part-{rank}-of-{self.world}.npy")


def _stamp(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return st.st_ino, st.st_mtime_ns


def _read(path: Path, like: np.ndarray) -> np.ndarray | None:
    """An entry or part of ``like``'s shape and dtype, or None (absent, being replaced, damaged)."""
    try:
        arr = np.load(path, allow_pickle=False)
    except Exception:  # noqa: BLE001 - absent or unreadable: not there yet
        return None
    return arr if arr.shape == like.shape and arr.dtype == like.dtype else None


def _covered(array: np.ndarray | None, frames: np.ndarray) -> bool:
    return array is not None and bool(np.isfinite(array[frames, 0]).all())


def _fill(into: np.ndarray, source: np.ndarray | None, frames: np.ndarray) -> None:
    if source is None:
        return
    take = frames[np.isnan(into[frames, 0]) & np.isfinite(source[frames, 0])]
    into[take] = source[take]


def exchange(
    shard: Shard,
    entries: Mapping[Path, tuple[np.ndarray, np.ndarray]],
    save: Callable[[Path, np.ndarray], None],
) -> dict[Path, np.ndarray]:
    """Complete each cache entry from every rank's share; the complete arrays, by entry path.

    ``entries`` maps an entry path to ``(array, missing)``: this rank's ``[T, D]`` array (its own share of
    ``missing`` encoded, other frames NaN unless cached) and the frames that were missing from the cache.
    ``save(path, array)`` writes an entry or a part atomically (as :meth:`FeatureCache.save` does).
    """
    pending = {path: (array.copy(), missing) for path, (array, missing) in entries.items() if len(missing)}
    if not pending:
        return {path: array for path, (array, _) in entries.items()}
    if shard.rank > 0:
        for path, (array, _) in pending.items():
            save(shard.part(path, shard.rank), array)
    deadline = time.monotonic() + shard.timeout_s
    done: dict[Path, np.ndarray] = {}
    merged: set[tuple[Path, tuple[int, int]]] = (
        set()
    )  # rank 0: the part files already read (a rewrite is new)
    while True:
        for path, (array, missing) in pending.items():
            if path in done:
                continue
            on_disk = _read(path, array)  # complete already (rank 0's merge, or another run)?
            if _covered(on_disk, missing):
                _fill(array, on_disk, missing)
            elif shard.rank == 0:
                for rank in range(1, shard.world):
                    part_path = shard.part(path, rank)
                    stamp = _stamp(part_path)
                    if stamp is None or (part_path, stamp) in merged:
                        continue
                    _fill(array, _read(part_path, array), missing)
                    merged.add((part_path, stamp))
            if _covered(array, missing):
                if shard.rank == 0 and not _covered(on_disk, missing):
                    save(path, array)
                parts = range(1, shard.world) if shard.rank == 0 else [shard.rank]
                for rank in parts:  # rank 0 merged them, or the entry is complete without them
                    shard.part(path, rank).unlink(missing_ok=True)
                done[path] = array
        if len(done) == len(pending):
            break
        if time.monotonic() > deadline:
            waiting = sorted(str(p) for p in pending if p not in done)
            what = (
                f"the part files of ranks 1..{shard.world - 1}"
                if shard.rank == 0
                else "rank 0 to merge the complete entries"
            )
            raise ShardTimeoutError(
                f"feature cache: rank {shard.rank} of {shard.world} waited {shard.timeout_s:.0f} s for "
                f"{what} of {len(waiting)} entr{'y' if len(waiting) == 1 else 'ies'} (first: {waiting[0]}). "
                "Every rank must see the same paths.cache_dir (across nodes: a shared file system) and "
                f"build the same encoders (same seed); a slow start needs a longer {TIMEOUT_ENV}=<seconds>"
            )
        time.sleep(shard.poll_s)
    return {path: done.get(path, array) for path, (array, _) in entries.items()}
