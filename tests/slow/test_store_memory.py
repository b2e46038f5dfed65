"""Peak RSS while iterating every window of a store does not grow with the store's size (10× frames)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.store import write_store

SMALL, BIG = 120, 1200  # frames; the big store is ~235 MB of 224×224 RGB + 151×151 depth

# run in a fresh interpreter so ru_maxrss is this iteration's peak only
ITERATE = """
import json, resource, sys, time
import numpy as np
from torch.utils.data import DataLoader
from forcevision.data.datasets import WindowDataset
from forcevision.data.frames import PointCloudSpec
from forcevision.data.loading import load_recordings
from forcevision.data.windows import WindowSpec

recs = load_recordings({"root": sys.argv[1], "format": "store"})
n = len(recs[0])
ds = WindowDataset(
    recs, [(0, np.arange(7, n - 7))], WindowSpec(7, 7), keys=("rgb", "points"), points=PointCloudSpec()
)
start, windows = time.perf_counter(), 0
for batch in DataLoader(ds, batch_size=32):
    assert batch["points"].shape[1:] == (15, 2048, 3) and batch["rgb"].shape[1:] == (15, 3, 224, 224)
    windows += len(batch["force"])
rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"windows": windows, "rss_mb": rss_mb, "seconds": time.perf_counter() - start}))
"""


def generated_store(n: int, out: Path) -> Path:
    """A store of ``n`` frames built with numpy (16 distinct RGB frames tiled; depth varies per frame)."""
    rng = np.random.default_rng(0)
    tile = rng.integers(0, 256, (16, 224, 224, 3), dtype=np.uint8)
    rgb = np.resize(tile, (n, 224, 224, 3))
    depth = 700 + (np.arange(n, dtype=np.uint16) % 300)[:, None, None] + np.zeros((1, 151, 151), np.uint16)
    rec = Recording(
        name=f"gen{n}",
        rgb=rgb,
        depth=depth.astype(np.uint16),
        force=rng.normal(size=(n, 3)).astype(np.float32),
        t=np.arange(n, dtype=np.int64) * 33_333_333,
        intrinsics=Intrinsics(582.62, 582.69, 313.04, 238.44),
    )
    return write_store(rec, out)


def peak_rss(store: Path) -> dict[str, float]:
    proc = subprocess.run(
        [sys.executable, "-c", ITERATE, str(store)], capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_peak_rss_independent_of_store_size(tmp_path: Path) -> None:
    small = peak_rss(generated_store(SMALL, tmp_path / "small"))
    big = peak_rss(generated_store(BIG, tmp_path / "big"))
    print(
        f"\npeak RSS iterating every window (rgb + 2048 points, batch 32): "
        f"{SMALL} frames {small['rss_mb']:.0f} MB ({small['windows']} windows, {small['seconds']:.1f} s); "
        f"{BIG} frames {big['rss_mb']:.0f} MB ({big['windows']} windows, {big['seconds']:.1f} s); "
        f"ratio {big['rss_mb'] / small['rss_mb']:.3f}"
    )
    assert small["windows"] == SMALL - 14 and big["windows"] == BIG - 14
    assert big["rss_mb"] <= 1.2 * small["rss_mb"], (small, big)
