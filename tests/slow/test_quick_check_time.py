"""`trainer.fast_dev_run=true` on rpctcn_liver with a cold feature cache finishes in under 60 s (issue 13).

Timed from a subprocess, as a user runs it; on a quiet 2-core machine (another heavy job beside it
slows it down, so this test is in the slow suite, run by hand)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def test_rpctcn_liver_quick_check_cold_cache_under_a_minute(tmp_path):
    run_dir = tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "forcevision",
        "experiment=rpctcn_liver",
        "trainer.fast_dev_run=true",
        f"paths.cache_dir={tmp_path / 'cache'}",  # cold: nothing encoded yet
        f"hydra.run.dir={run_dir}",
    ]
    started = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - started
    assert done.returncode == 0, done.stderr[-3000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    print(f"rpctcn_liver fast_dev_run, cold cache: {wall:.1f} s wall, run {metrics['wall_time_s']} s")
    assert metrics["quick_check"] == {"targets_per_split": 32, "recordings": 1}
    assert "the numbers below are not results" in done.stdout
    assert wall < 60.0
