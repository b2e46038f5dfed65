"""The CPU's practical peak: the rate of a large matmul, the yardstick VGG16's extraction rate is read against."""

from __future__ import annotations

import torch

from forcevision.benchmarks.machine import median_ms

__all__ = ["matmul_gflops"]


def matmul_gflops(dtype: torch.dtype, n: int = 2048, repeats: int = 5) -> float:
    """Rate of an ``n × n`` matmul in GFLOP/s (2n³ flops), median of ``repeats``: the CPU's practical peak."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    ms = median_ms(lambda: a @ b, repeats, warmup=2)
    return 2 * n**3 / (ms * 1e-3) / 1e9
