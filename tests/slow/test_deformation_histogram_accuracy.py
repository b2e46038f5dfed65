"""Vision alone beats the constant on held-out blocks: the deformation-histogram TCN on the default synthetic
liver benchmark, blocked split, three seeds (``python -m forcevision -m experiment=dh_tcn_liver seed=0,1,2``).

Measured (docs/results.md, "The depth slot as a deformation histogram"): 9.79 / 6.89 / 5.38 N in the ablation
sweep and 9.42 / 6.04 / 6.09 N in this test's first run (a fresh cache), against the median's 12.18 N
(0.44–0.80 ×). Asserted with a margin: every seed below 0.9 × the median, their mean below 0.75 × it, and
r > 0.5 in every seed.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from tests.conftest import run_multirun


@pytest.mark.slow
def test_a_vision_only_model_beats_the_median_on_held_out_blocks(tmp_path: Path) -> None:
    runs = run_multirun(tmp_path, ["experiment=dh_tcn_liver", "seed=0,1,2"])
    assert len(runs) == 3
    assert all(run["pretrained"] == {"deformation": False} for run in runs)  # the histogram, nothing else
    assert all(set(run["rest_depth"].values()) == {"train"} for run in runs)  # rest fitted on training frames
    mae = [r["test"]["mae"] for r in runs]
    median = [r["baselines"]["median"]["test"]["mae"] for r in runs]
    r = [r["test"]["pearson_r"] for r in runs]
    print(f"dh_tcn test MAE {mae}, r {r}, median baseline {median}")
    assert all(m < 0.9 * b for m, b in zip(mae, median, strict=True))
    assert statistics.mean(mae) < 0.75 * statistics.mean(median)
    assert min(r) > 0.5
