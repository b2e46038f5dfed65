"""The machine a number was measured on, and the timing helpers every benchmark uses (medians of repeats).

A number is only as good as its machine: :func:`machine_record` goes into every result (CPU model and the
instruction set torch's kernels use, thread count, torch version), :func:`machine_line` heads a script's
printout with the same facts.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

__all__ = ["cpu_model", "elapsed_s", "machine_line", "machine_record", "median_ms", "median_of"]

#: the /proc/cpuinfo keys that name the CPU model (x86: model name; some ARM kernels: Processor, cpu model)
_MODEL_KEYS = ("model name", "Processor", "cpu model", "Model")


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name from ``cpuinfo`` (Linux), else what :mod:`platform` knows, else ``"unknown"``."""
    try:
        text = cpuinfo.read_text(errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() in _MODEL_KEYS and value.strip():
            return value.strip()
    return platform.processor() or platform.machine() or "unknown"


def _cpu_capability() -> str | None:
    """The instruction set torch's CPU kernels dispatch to (``AVX512``, ``AVX2``, …); None if unknown."""
    probe = getattr(torch.backends.cpu, "get_cpu_capability", None)
    return str(probe()) if probe is not None else None


def machine_record() -> dict[str, Any]:
    """What every result records of its machine: platform, CPU model and capability, CPUs, torch threads,
    torch version and the GPU (None without one). Read it after setting the thread count."""
    return {
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "cpu_capability": _cpu_capability(),
        "cpus": os.cpu_count(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


def machine_line(record: dict[str, Any] | None = None) -> str:
    """:func:`machine_record` in one line, to head a benchmark's printout."""
    r = record if record is not None else machine_record()
    gpu = f", GPU {r['gpu']}" if r.get("gpu") else ""
    return (
        f"machine: {r['cpu']} ({r['cpu_capability']}), {r['cpus']} CPUs, {r['threads']} torch threads, "
        f"torch {r['torch']}, {r['platform']}{gpu}"
    )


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
