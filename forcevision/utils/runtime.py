"""Process-wide CPU settings for training: keep freed activation memory in the heap, pick thread counts.

glibc serves allocations above ``M_MMAP_THRESHOLD`` (≤ 32 MB, adapting) with fresh ``mmap`` calls and gives
them back on ``free``; a training step's large activations are then re-mapped every step, and each new page
faults on first touch (measured: ~1 M page faults per PointNet fine-tuning step at batch 16, system time
equal to user time). Raising the mmap and trim thresholds keeps those blocks in the heap for the next step.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys

__all__ = ["keep_freed_memory", "page_faults"]

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: blocks up to this size come from the heap and stay there once freed (glibc caps the mmap threshold at
#: HEAP_MAX/2, 32 MiB on 64-bit, for *dynamic* adjustment only; an explicit value may be larger)
MMAP_THRESHOLD_BYTES = 1 << 30
TRIM_THRESHOLD_BYTES = 4 << 30
_applied = False


def keep_freed_memory(enabled: bool = True) -> bool:
    """Make glibc keep freed large blocks for reuse (no re-mapping, no page-fault storm); idempotent.

    Returns whether the setting is in force. A no-op (False) off Linux/glibc or when
    ``FORCEVISION_KEEP_FREED_MEMORY=0``.
    """
    global _applied
    if _applied:
        return True
    if not enabled or os.environ.get("FORCEVISION_KEEP_FREED_MEMORY", "1") == "0":
        return False
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
    ok = ok and mallopt(_M_TRIM_THRESHOLD, min(TRIM_THRESHOLD_BYTES, 2**31 - 1)) == 1
    _applied = bool(ok)
    if not ok:
        log.debug("mallopt refused the thresholds; freed memory goes back to the OS as usual")
    return _applied


def page_faults() -> int:
    """Minor page faults of this process so far (for benchmarks)."""
    import resource

    return int(resource.getrusage(resource.RUSAGE_SELF).ru_minflt)
