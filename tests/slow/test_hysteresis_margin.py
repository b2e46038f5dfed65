"""On the built-in liver benchmark history pays, and hysteresis is why: ``experiment=hysteresis_liver``.

The temporal head must beat the single-frame head on the same input (the tool-tip position) on the
viscoelastic liver, and by a clearly larger margin than on its elastic control (the same scenes and presses
with relaxation off), where history carries no force information the current frame lacks.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_temporal_beats_single_frame_by_the_hysteresis_margin(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "-m",
        "forcevision",
        "experiment=hysteresis_liver",
        "seed=0,1",
        "logger=none",
        f"hydra.sweep.dir={sweep}",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCEVISION_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with (sweep / "results.csv").open() as f:
        mae = {row["model"].lower(): float(row["mae"]) for row in csv.DictReader(f)}  # False/false
    print(mae)

    def margin(elastic: str) -> float:
        tag = f"[data.synthetic.elastic={elastic}]"
        return mae[f"single_frame_state {tag}"] - mae[f"state_tcn {tag}"]

    visco, elastic = margin("false"), margin("true")
    assert (
        mae["state_tcn [data.synthetic.elastic=false]"]
        < mae["baseline: median [data.synthetic.elastic=false]"]
    )
    assert visco > 0.1 * mae["single_frame_state [data.synthetic.elastic=false]"]  # history pays on liver
    assert (
        visco > elastic + 0.1 * mae["single_frame_state [data.synthetic.elastic=false]"]
    )  # hysteresis is why
