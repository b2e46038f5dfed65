"""The machine a number was measured on, and the timing helpers every benchmark uses (medians of repeats).

A number is only as good as its machine: :func:`machine_record` goes into every result (CPU model and the
instruction set torch's kernels use, the CPU's native-precision flags, thread count, torch version),
:func:`machine_line` heads a script's printout with the same facts (both from :mod:`forcevision.utils.cpu`,
which training runs use too).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from forcevision.utils.cpu import cpu_model, machine_kind, machine_line, machine_record, native_bf16

__all__ = [
    "Timing",
    "budgeted_ms",
    "cpu_model",
    "elapsed_s",
    "machine_kind",
    "machine_line",
    "machine_record",
    "median_ms",
    "median_of",
    "native_bf16",
]


def elapsed_s(fn: Callable[[], Any]) -> float:
    """Wall time of one call of ``fn`` in seconds."""
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def median_of(measure: Callable[[], float], repeats: int) -> float:
    """Median of ``repeats`` values of ``measure()`` (a time, a rate: whatever one timed pass returns)."""
    return statistics.median(measure() for _ in range(repeats))


def median_ms(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``fn`` in milliseconds over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    return median_of(lambda: elapsed_s(fn), repeats) * 1e3


@dataclass(frozen=True)
class Timing:
    """A budgeted measurement: the median wall time in ms, how many runs it is the median of, and whether
    a warm-up run preceded them (False: the warm-up run alone took the whole budget and is the measurement)."""

    ms: float
    runs: int
    warm: bool

    def record(self) -> dict[str, Any]:
        """The timing as a result records it."""
        return {"ms": self.ms, "runs": self.runs, "warm": self.warm}


def budgeted_ms(
    fn: Callable[[], Any],
    repeats: int,
    budget_s: float | None = None,
    warmup: int = 1,
    min_repeats: int = 1,
) -> Timing:
    """Median wall time of ``fn`` over up to ``repeats`` runs after ``warmup`` runs, stopping once
    ``budget_s`` seconds (warm-up included) are spent, after at least ``min_repeats`` timed runs.

    A slow measurement takes fewer repeats of the same work, never other work: on a CPU that emulates
    bf16 one 2048² matmul takes tens of seconds. A warm-up run that alone takes ``budget_s`` or more is
    the measurement (what a warm-up saves is small beside it). ``budget_s=None``: no limit.
    """
    budget = float("inf") if budget_s is None else float(budget_s)
    spent = 0.0
    for _ in range(warmup):
        took = elapsed_s(fn)
        spent += took
        if took >= budget:
            return Timing(took * 1e3, 1, False)
    times: list[float] = []
    while len(times) < max(repeats, min_repeats) and (len(times) < min_repeats or spent < budget):
        times.append(elapsed_s(fn))
        spent += times[-1]
    return Timing(statistics.median(times) * 1e3, len(times), warmup > 0)
