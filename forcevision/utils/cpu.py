"""What this machine's CPU does natively, and the record of the machine every result carries.

A number is only as good as its machine, and a precision only as good as the CPU's kernels for it: bf16 is
3.4× faster than fp32 on an AVX-512-bf16 EPYC (1 thread, 1024² matmul) and ~150× slower on an AVX2-only
one, where torch emulates it. :func:`native_bf16` says which case this is (the flags of ``/proc/cpuinfo``,
the instruction set torch dispatches to, and a oneDNN ISA limit); :func:`machine_record` goes into every
result (``bench.json``, a training run's ``metrics.json``) and :func:`machine_line` heads a printout.
"""

from __future__ import annotations

import os
import platform
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "BF16_FLAGS",
    "REPORTED_FLAGS",
    "cpu_auto_precision",
    "cpu_capability",
    "cpu_flags",
    "cpu_model",
    "kernel_limits",
    "machine_kind",
    "machine_line",
    "machine_record",
    "native_bf16",
    "onednn_isa_limit",
]

#: the /proc/cpuinfo keys that name the CPU model (x86: model name; some ARM kernels: Processor, cpu model)
_MODEL_KEYS = ("model name", "Processor", "cpu model", "Model")
#: the /proc/cpuinfo flags a result records: what the CPU computes natively for bf16, int8 and fp32
REPORTED_FLAGS = ("amx_bf16", "amx_int8", "avx512_bf16", "avx512_vnni", "avx_vnni", "avx2", "avx512f")
#: the flags of bf16 dot products in hardware (AMX tiles, AVX-512 VDPBF16PS)
BF16_FLAGS = ("amx_bf16", "avx512_bf16")
#: oneDNN ISA limits (``ONEDNN_MAX_CPU_ISA``) that still allow bf16 dot products; AVX10 names all do
_BF16_ISAS = (
    "ALL",
    "DEFAULT",
    "AVX512_CORE_BF16",
    "AVX512_CORE_AMX",
    "AVX512_CORE_FP16",
    "AVX512_CORE_AMX_FP16",
)


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name from ``cpuinfo`` (Linux), else what :mod:`platform` knows, else ``"unknown"``."""
    for line in _read(cpuinfo).splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() in _MODEL_KEYS and value.strip():
            return value.strip()
    return platform.processor() or platform.machine() or "unknown"


def cpu_flags(cpuinfo: Path = Path("/proc/cpuinfo")) -> list[str]:
    """The :data:`REPORTED_FLAGS` the CPU has (the first ``flags`` line of ``cpuinfo``; [] where none)."""
    for line in _read(cpuinfo).splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() == "flags":
            present = set(value.split())
            return [flag for flag in REPORTED_FLAGS if flag in present]
    return []


def cpu_capability() -> str | None:
    """The instruction set torch's CPU kernels dispatch to (``AVX512``, ``AVX2``, …; ``ATEN_CPU_CAPABILITY``
    lowers it); None if this torch cannot say."""
    probe = getattr(torch.backends.cpu, "get_cpu_capability", None)
    return str(probe()) if probe is not None else None


def onednn_isa_limit() -> str | None:
    """The ISA oneDNN is limited to (``ONEDNN_MAX_CPU_ISA``, or its older name ``DNNL_MAX_CPU_ISA``), upper
    case; None where neither is set."""
    value = os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA")
    return value.strip().upper() if value and value.strip() else None


def _onednn_allows_bf16(limit: str | None) -> bool:
    return limit is None or limit in _BF16_ISAS or limit.startswith("AVX10")


def native_bf16() -> bool:
    """Whether this CPU runs bf16 matmuls and convolutions in hardware, so bf16 is faster than fp32.

    True iff the CPU has a bf16 dot product (:data:`BF16_FLAGS`), torch dispatches to AVX-512 (with
    ``ATEN_CPU_CAPABILITY=avx2`` it reports AVX2 and emulates bf16) and oneDNN is not limited below
    AVX512_CORE_BF16 (``ONEDNN_MAX_CPU_ISA=AVX2``). Elsewhere, ARM included, bf16 is treated as emulated.
    """
    capability = (cpu_capability() or "").upper()
    has_dot = any(flag in BF16_FLAGS for flag in cpu_flags())
    return has_dot and capability.startswith("AVX512") and _onednn_allows_bf16(onednn_isa_limit())


def cpu_auto_precision() -> str:
    """What ``precision: auto`` runs at on this CPU: ``"bf16"`` where :func:`native_bf16`, else ``"32"``."""
    return "bf16" if native_bf16() else "32"


def machine_record() -> dict[str, Any]:
    """What every result records of its machine: platform, CPU model, the capability torch dispatches to,
    the CPU's native-precision flags, whether bf16 is native and what ``auto`` resolves to, CPUs, torch
    threads, torch version and the GPU (None without one). Read it after setting the thread count."""
    return {
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "cpu_capability": cpu_capability(),
        "cpu_flags": cpu_flags(),
        "native_bf16": native_bf16(),
        "precision_auto": cpu_auto_precision(),
        "cpus": os.cpu_count(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "kernel_limits": kernel_limits(),
    }


#: the environment variables that limit the kernels torch, oneDNN and MKL dispatch to (an AVX2 CPU's, on a newer one)
KERNEL_LIMIT_VARS = (
    "ATEN_CPU_CAPABILITY",
    "ONEDNN_MAX_CPU_ISA",
    "DNNL_MAX_CPU_ISA",
    "MKL_ENABLE_INSTRUCTIONS",
)


def kernel_limits() -> dict[str, str]:
    """The :data:`KERNEL_LIMIT_VARS` set in this process: a result made with them is the limited CPU's, not this one's."""
    return {k: os.environ[k] for k in KERNEL_LIMIT_VARS if os.environ.get(k)}


def machine_kind(record: Mapping[str, Any]) -> str:
    """The CPU kind of a record, ``<model> (<capability>)``: what tables measured on one machine are keyed by."""
    return f"{record.get('cpu', 'unknown')} ({record.get('cpu_capability')})"


def machine_line(record: Mapping[str, Any] | None = None) -> str:
    """:func:`machine_record` in one line, to head a printout (a record without the newer keys still reads)."""
    r = record if record is not None else machine_record()
    gpu = f", GPU {r['gpu']}" if r.get("gpu") else ""
    bf16 = ""
    if "native_bf16" in r:
        bf16 = f", bf16 {'native' if r['native_bf16'] else 'emulated'} (auto → {r.get('precision_auto')})"
    limits = r.get("kernel_limits") or {}
    limited = (
        f", torch/oneDNN/MKL kernels limited by {' '.join(f'{k}={v}' for k, v in limits.items())} "
        "(onnxruntime not: it reads the CPU's flags)"
        if limits
        else ""
    )
    return (
        f"machine: {machine_kind(r)}{bf16}{limited}, {r['cpus']} CPUs, {r['threads']} torch threads, "
        f"torch {r['torch']}, {r['platform']}{gpu}"
    )
