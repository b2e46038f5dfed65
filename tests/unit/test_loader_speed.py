"""The feature-cache loader serves windows ≥ 5× faster than the staged RPC-TCN head step consumes them."""

from __future__ import annotations

import importlib.util
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import Tensor
from torch.utils.data import default_collate

from forcevision.data.datasets import WindowDataset, collate_windows
from forcevision.data.frames import PointCloudSpec
from forcevision.models.base import Encoder
from forcevision.registry import ENCODERS

BENCH = Path(__file__).resolve().parents[2] / "bench" / "loader.py"
BATCH = 32


def load_bench():
    spec = importlib.util.spec_from_file_location("bench_loader", BENCH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class CachedRGB(Encoder):
    """Stands in for VGG16 (out_dim 4096, never run): staged steps only see cached features."""

    input_key = "rgb"

    def __init__(self) -> None:
        super().__init__()
        self.out_dim = 4096

    def forward(self, x: Tensor) -> Tensor:
        raise AssertionError("a staged step must not encode frames")


@pytest.fixture
def cached_rgb() -> Iterator[str]:
    """The stand-in registered for this test only (building VGG16 takes ~10 s here)."""
    ENCODERS.register("test_cached_rgb", CachedRGB)
    yield "test_cached_rgb"
    ENCODERS.unregister("test_cached_rgb")


def test_cache_loader_outpaces_head_step(cached_rgb: str) -> None:
    bench = load_bench()
    rec = bench.generated_recording(n=14 + 4 * BATCH)
    ds = bench.cache_dataset(rec, bench.cached_features(len(rec)))
    model = {**bench.RPCTCN, "encoders": {"rgb": {"name": cached_rgb}, "points": {"name": "pointnet"}}}
    step, module = bench.head_step(model)
    assert module.estimator.fusion.out_dim == 4608  # the RPC-TCN head's input, as with VGG16
    rates = bench.cache_vs_step(ds, step, BATCH, batches=1, rounds=3)
    print(
        f"\ncache loader {rates['default']:.0f} windows/s (ForceDataModule loader), {rates['numpy']:.0f} "
        f"(collate_windows); head step {rates['step']:.0f} windows/s (batch {BATCH})"
    )
    assert rates["numpy"] >= 5 * rates["step"], rates


def test_collate_windows_matches_default_collate() -> None:
    bench = load_bench()
    rec = bench.generated_recording(n=20)
    feats = bench.cached_features(len(rec), {"rgb": 8, "points": 4})
    for ds in (
        bench.cache_dataset(rec, feats),
        WindowDataset(
            [rec], [(0, np.arange(7, 13))], 7, 7, keys=("rgb", "points"), points=PointCloudSpec(n=16)
        ),
    ):
        items = [ds[i] for i in range(4)]
        want, got = default_collate(items), collate_windows(items)
        flat_w, flat_g = _flatten(want), _flatten(got)
        assert flat_w.keys() == flat_g.keys()
        for k, w in flat_w.items():
            assert w.dtype == flat_g[k].dtype and torch.equal(w, flat_g[k]), k


def _flatten(batch: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in batch.items():
        out.update(_flatten(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out
