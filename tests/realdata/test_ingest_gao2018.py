"""Ingest of the shared 700-frame liver sample into a store: speed, completeness, labels, loading."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from forcevision.data.ingest import ingest
from forcevision.data.loading import load_recordings
from forcevision.data.store import open_store

SAMPLE = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "gao2018-liver-1-1"
if not SAMPLE.is_dir():
    pytest.skip(f"real sample not found at {SAMPLE}", allow_module_level=True)

pytestmark = pytest.mark.realdata


def test_ingest_shared_sample(tmp_path: Path) -> None:
    t0 = time.perf_counter()
    out, summary = ingest("gao2018", SAMPLE, tmp_path / "liver-1-1", show=False)
    seconds = time.perf_counter() - t0
    print(f"ingest of the 700-frame sample: {seconds:.2f} s")
    assert seconds < 15
    assert summary["frames_in"] == summary["frames_kept"] == 700
    rec = open_store(out)
    assert len(rec) == 700 and rec.rgb.shape == (700, 224, 224, 3) and rec.depth.shape == (700, 151, 151)
    z = np.loadtxt(SAMPLE / "Force_ori" / "data1-1-z.txt", dtype=np.float64)
    np.testing.assert_allclose(rec.force[:, 2], z, atol=1e-5)
    assert rec.meta["sync"]["method"] == "by_index"
    loaded = load_recordings({"root": str(out), "format": "auto"})
    assert len(loaded) == 1 and loaded[0].name == "1-1" and isinstance(loaded[0].rgb, np.memmap)
    np.testing.assert_array_equal(loaded[0].depth[::97], rec.depth[::97])
