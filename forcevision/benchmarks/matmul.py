"""The device's practical peak: the rate of a large matmul in fp32 and in bf16, the yardstick VGG16's
extraction rate is read against (at the precision the extraction ran at; int8's GEMM rate, in
onnxruntime, is :func:`forcevision.benchmarks.int8.int8_matmul_rate`)."""

from __future__ import annotations

from typing import Any

import torch

from forcevision.benchmarks.machine import Timing, budgeted_ms

__all__ = ["MATMUL_DTYPES", "matmul_gflops", "matmul_rates", "rate_key", "synchronised"]

#: the precisions whose matmul rates are measured, canonical name → dtype
MATMUL_DTYPES = {"32": torch.float32, "bf16": torch.bfloat16}


def rate_key(precision: str) -> str:
    """The key of ``precision``'s rate in :func:`matmul_rates`' result (``fp32_gflops``, ``bf16_gflops``;
    ``int8_gops`` for the int8 GEMM rate the suite adds, :func:`forcevision.benchmarks.int8.int8_matmul_rate`)."""
    if precision == "int8":
        return "int8_gops"
    return f"{'fp32' if precision == '32' else precision}_gflops"


def synchronised(fn: Any, device: str) -> Any:
    """``fn`` followed by a CUDA synchronisation on a CUDA ``device`` (so a timer sees the kernels' end)."""
    if not str(device).startswith("cuda"):
        return fn

    def run() -> Any:
        out = fn()
        torch.cuda.synchronize()
        return out

    return run


def _matmul_timing(dtype: torch.dtype, n: int, repeats: int, budget_s: float | None, device: str) -> Timing:
    a, b = (torch.randn(n, n).to(device=device, dtype=dtype) for _ in range(2))
    return budgeted_ms(synchronised(lambda: a @ b, device), repeats, budget_s, warmup=2)


def matmul_gflops(
    dtype: torch.dtype, n: int = 2048, repeats: int = 5, budget_s: float | None = None, device: str = "cpu"
) -> float:
    """Rate of an ``n × n`` matmul in GFLOP/s (2n³ flops), median of ``repeats`` (fewer past ``budget_s``)."""
    return 2 * n**3 / (_matmul_timing(dtype, n, repeats, budget_s, device).ms * 1e-3) / 1e9


def matmul_rates(
    n: int = 2048, repeats: int = 5, budget_s: float | None = None, device: str = "cpu"
) -> dict[str, Any]:
    """The fp32 and bf16 matmul rates of ``device`` (GFLOP/s, ``<precision>_gflops``), the faster one
    (``fastest``: ``"32"`` or ``"bf16"``) and each one's timed runs: on a CPU that emulates bf16 the bf16
    matmul is ~150× slower, and ``budget_s`` keeps it to one run."""
    out: dict[str, Any] = {"n": n, "runs": {}}
    for name, dtype in MATMUL_DTYPES.items():
        timing = _matmul_timing(dtype, n, repeats, budget_s, device)
        out[rate_key(name)] = 2 * n**3 / (timing.ms * 1e-3) / 1e9
        out["runs"][name] = timing.record()
    out["fastest"] = "bf16" if out["bf16_gflops"] > out["fp32_gflops"] else "32"
    return out
