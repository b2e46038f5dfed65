"""Cached-feature windows: the staged head step reads them without encoding; both collations agree.

The speed ratio of the cache loader against the head step is a benchmark: ``python bench/loader.py``.
"""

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
from forcevision.data.windows import WindowSpec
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


def test_a_staged_head_step_reads_cached_features_only(cached_rgb: str) -> None:
    """The bench's staged step (what bench/loader.py times against the cache loader) never encodes a
    frame and feeds the RPC-TCN head its 4608-d input. Speed itself is measured in bench/, not here:
    a wall-clock ratio in the default suite fails on a busy machine."""
    bench = load_bench()
    rec = bench.generated_recording(n=14 + 2 * BATCH)
    ds = bench.cache_dataset(rec, bench.cached_features(len(rec)))
    model = {**bench.RPCTCN, "encoders": {"rgb": {"name": cached_rgb}, "points": {"name": "pointnet"}}}
    step, module = bench.head_step(model)
    assert module.estimator.fusion.out_dim == 4608  # the RPC-TCN head's input, as with VGG16
    batch = collate_windows([ds[i] for i in range(BATCH)])
    features = batch["features"]
    assert features["rgb"].shape == (BATCH, 15, 4096) and features["points"].shape == (BATCH, 15, 512)
    step(batch)  # CachedRGB.forward raises if the step tried to encode


def test_collate_windows_matches_default_collate() -> None:
    bench = load_bench()
    rec = bench.generated_recording(n=20)
    feats = bench.cached_features(len(rec), {"rgb": 8, "points": 4})
    for ds in (
        bench.cache_dataset(rec, feats),
        WindowDataset(
            [rec],
            [(0, np.arange(7, 13))],
            WindowSpec(7, 7),
            keys=("rgb", "points"),
            points=PointCloudSpec(n=16),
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
