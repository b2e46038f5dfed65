"""The command line as users type it: the main job's Hydra multirun over temporal heads."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_multirun_over_temporal_heads_runs_three_jobs(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "-m",
        "forcevision",
        "-m",
        "experiment=rpctcn_liver",
        "model/temporal=tcn,lstm,single_frame",
        "trainer.fast_dev_run=true",
        # tiny data so the three jobs stay fast
        "data.synthetic.n_recordings=1",
        "data.synthetic.frames=100",
        "logger=none",
        f"hydra.sweep.dir={sweep}",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCEVISION_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = sorted(p.parent for p in sweep.glob("*/metrics.json"))
    assert len(jobs) == 3, jobs
    heads = set()
    for job in jobs:
        overrides = (job / ".hydra" / "overrides.yaml").read_text()
        heads |= {h for h in ("tcn", "lstm", "single_frame") if f"model/temporal={h}" in overrides}
        assert (
            f"name: {next(h for h in ('single_frame', 'lstm', 'tcn') if h in overrides)}"
            in (job / "config.yaml").read_text()
        )
    assert heads == {"tcn", "lstm", "single_frame"}
    assert "metrics: " in proc.stdout  # each job ends by saying where its outputs are
