"""Calibrated intervals on a synthetic liver benchmark whose val block holds enough presses:
``python -m forcevision -m experiment=calibration_liver seed=0,1,2`` (contact_tcn, 24 recordings × 400 frames).

Acceptance (issue 14): nominal 90 % intervals cover 88–92 % of the test frames, mean over three seeds, with
the spread and the mean width reported. The calibration is the default (split conformal on val, the magnitude
score), fitted on val only; the test frames are never read for it. This is the draw the check was made on
(0.899 ± 0.013 on 2026-12-21); a fresh draw, ``data.synthetic.seed=1``, gave 0.875 ± 0.029, below the band
(docs/results.md), so the line holds here and not on every draw.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from tests.conftest import run_multirun


@pytest.mark.slow
def test_nominal_90_percent_intervals_cover_88_to_92_percent_of_test(tmp_path: Path) -> None:
    runs = run_multirun(tmp_path, ["experiment=calibration_liver", "seed=0,1,2"])
    assert len(runs) == 3
    intervals = [r["intervals"] for r in runs]
    assert all(
        i["coverage"] == 0.9 and i["calibrate_on"] == "val" and i["kind"] == "magnitude" for i in intervals
    )
    assert all(i["n_calibration"] == i["n_val"] >= 800 for i in intervals)  # 24 recordings' val blocks
    coverage = [i["test"]["coverage"] for i in intervals]
    width = [i["test"]["mean_width"] for i in intervals]
    print(
        f"test coverage {coverage}: {statistics.mean(coverage):.3f} ± {statistics.stdev(coverage):.3f}, "
        f"mean width {statistics.mean(width):.1f} N"
    )
    assert 0.88 <= statistics.mean(coverage) <= 0.92
    # and the model it bounds sees forces: below the training median in every seed
    assert all(r["test"]["mae"] < r["baselines"]["median"]["test"]["mae"] for r in runs)
