"""The paper's ordering with a pretrained image backbone offline (issue 9), as the ablation checks it:
``python -m forcevision ablation sweep=ablation_lite_change_liver`` (5 models × seeds 0–2, synthetic liver,
blocked split, both slots read against the rest state, the two-slot model's fusion chosen on val MAE).

Measured (docs/results.md, "The paper's ordering, checked by the ablation"): single frame 9.195, Change-TCN
7.728, DH-TCN 7.031, both slots with attention (chosen on val: 12.2 against 20.5 N) 5.447 N, against the
median's 12.177 N. Asserted: the check's three claims, from the sweep's own ordering.json, and that the choice
of the two-slot model read val, not test.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO


@pytest.mark.slow
def test_the_paper_ordering_holds_on_held_out_blocks(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    cmd = [
        sys.executable, "-m", "forcevision.cli.ablation", "sweep=ablation_lite_change_liver", f"hydra.run.dir={sweep}",
        "--", "logger=none", f"paths.cache_dir={tmp_path / 'cache'}",
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCEVISION_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(list(sweep.glob("*/metrics.json"))) == 15
    check = json.loads((sweep / "ordering.json").read_text())
    print(json.dumps(check, indent=2))
    chosen = min(check["chosen_on_val"], key=check["chosen_on_val"].get)
    assert check["parts"]["both"] == chosen  # the val MAE picked it
    assert check["checks"] == {
        "single_frame_worst": True,
        "both_slots_best": True,
        "temporal_below_median": True,
    }
    assert "- the ordering holds" in (sweep / "results.md").read_text()
