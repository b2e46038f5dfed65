"""The main job's composition on the default synthetic liver benchmark, blocked split, three seeds:
``python -m forcevision -m experiment=contact_tcn_ensemble_liver seed=0,1,2`` (five heads, ``model.members=5``).

Acceptance (issue 9): mean test MAE ≤ 0.35 × the training-median baseline with Pearson r ≥ 0.95, every seed
below the median, and the signed bias of every |F| > 40 N bin (with ≥ 5 test frames) within ±25 % of the
bin's mean force.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from tests.conftest import run_multirun


@pytest.mark.slow
def test_contact_tcn_sees_forces_on_held_out_blocks(tmp_path: Path) -> None:
    runs = run_multirun(tmp_path, ["experiment=contact_tcn_ensemble_liver", "seed=0,1,2"])
    assert len(runs) == 3
    mae = [r["test"]["mae"] for r in runs]
    median = [r["baselines"]["median"]["test"]["mae"] for r in runs]
    r = [r["test"]["pearson_r"] for r in runs]
    print(f"contact_tcn test MAE {mae}, r {r}, median baseline {median}")
    assert all(m < b for m, b in zip(mae, median, strict=True))
    assert statistics.mean(mae) <= 0.35 * statistics.mean(median)
    assert statistics.mean(r) >= 0.95
    for run in runs:
        for b in run["test"]["per_bin"]:
            if b["lo"] is not None and b["lo"] >= 40.0 and b["n"] >= 5:
                assert abs(b["relative_bias"]) <= 0.25, b
