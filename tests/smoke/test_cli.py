"""The command line as users type it: the main job's Hydra multirun over temporal heads, the ablation."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow  # ~50 s; tests/smoke/test_entry_points.py keeps a Hydra multirun in the default suite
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


@pytest.mark.slow  # ~60 s; tests/smoke/test_entry_points.py keeps a Hydra multirun of the entry point in the default suite
def test_ablation_multirun_ends_with_a_results_table(tmp_path):
    sweep = tmp_path / "ablation"
    cmd = [
        sys.executable,
        "-m",
        "forcevision.cli.ablation",
        "sweep=ablation_liver",
        f"hydra.run.dir={sweep}",  # the ablation's run folder is the sweep
        "--",  # the rest goes to every training job
        "debug=fast",
        "seed=0,1",
        "logger=none",
        f"paths.cache_dir={tmp_path / 'cache'}",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCEVISION_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(list(sweep.glob("*/metrics.json"))) == 8  # 4 models × 2 seeds
    # one margin (the TCN's half-window) for every job, so all heads are scored on the same target frames
    overrides = [p.read_text() for p in sweep.glob("*/.hydra/overrides.yaml")]
    assert len(overrides) == 8 and all("++data.margin=7" in o for o in overrides)
    table = (sweep / "results.md").read_text()
    lines = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert [line.split(" | ")[0][2:] for line in lines] == [
        "single_frame_rgb",
        "rgb_tcn",
        "pc_tcn",
        "rpctcn",
        "baseline: median",
        "baseline: nearest_frame",
    ]
    assert all(line.split(" | ")[1] == "2" for line in lines[:4])  # two seeds per model
    assert (sweep / "results.csv").read_text().startswith("model,runs,mae,mae_std,")
    assert "results markdown:" in proc.stdout
