"""Calibrated intervals on a synthetic liver benchmark whose val block holds enough presses, over three draws
of it: ``python -m forcevision -m experiment=calibration_liver seed=0,1,2 'data.synthetic.seed=${seed}'``
(contact_tcn, 24 recordings × 400 frames, 40 epochs with nothing selected on val; seed k also draws the data).

Acceptance (issue 14): nominal 90 % intervals cover 88–92 % of the test frames, mean over three seeds, with
the spread and the mean width reported. The calibration is the default (split conformal on val, the Mondrian
score: one threshold for the frames predicted at rest and one for those in contact), fitted on val only; the
test frames are never read for it, and val picks neither the epoch nor when to stop, so the model does not
depend on the frames that calibrate it. Each seed is its own draw of the benchmark, so the mean is over the
data as well as the initial weights: 0.907 / 0.876 / 0.933 (2026-12-24, docs/results.md, "Intervals that hold
in contact"; 0.903 / 0.873 / 0.921 with the magnitude score, the default before). The intervals hold in
contact too: the test frames at or above 20 N are covered 0.85 or more on the mean (0.898 / 0.905 / 0.921;
the magnitude score gave 0.773 / 0.708 / 0.776).
"""

from __future__ import annotations

import csv
import statistics
from pathlib import Path

import pytest

from tests.conftest import run_multirun


def _coverage_at_or_above(per_bin: list[dict], force_n: float) -> float:
    """The share of test frames with |F| >= ``force_n`` inside their interval (from metrics.json's per-bin
    coverage, bins of 20 N)."""
    bins = [b for b in per_bin if b["lo"] >= force_n]
    return sum(b["coverage"] * b["n"] for b in bins) / sum(b["n"] for b in bins)


@pytest.mark.slow
def test_nominal_90_percent_intervals_cover_88_to_92_percent_of_test(tmp_path: Path) -> None:
    runs = run_multirun(
        tmp_path, ["experiment=calibration_liver", "seed=0,1,2", "data.synthetic.seed=${seed}"]
    )
    assert len(runs) == 3
    for job in range(3):  # every epoch ran: no early stopping on val
        with open(tmp_path / "sweep" / str(job) / "curves.csv") as f:
            assert len(list(csv.DictReader(f))) == 40
    intervals = [r["intervals"] for r in runs]
    assert all(
        i["coverage"] == 0.9 and i["calibrate_on"] == "val" and i["kind"] == "mondrian" for i in intervals
    )
    assert all(i["n_calibration"] == i["n_val"] >= 800 for i in intervals)  # 24 recordings' val blocks
    coverage = [i["test"]["coverage"] for i in intervals]
    width = [i["test"]["mean_width"] for i in intervals]
    print(
        f"test coverage {coverage}: {statistics.mean(coverage):.3f} ± {statistics.stdev(coverage):.3f}, "
        f"mean width {statistics.mean(width):.1f} N"
    )
    assert 0.88 <= statistics.mean(coverage) <= 0.92
    in_contact = [_coverage_at_or_above(i["test"]["per_bin"], 20.0) for i in intervals]
    print(f"test coverage at or above 20 N {in_contact}: {statistics.mean(in_contact):.3f}")
    assert statistics.mean(in_contact) >= 0.85
    # and the model it bounds sees forces: below the training median in every seed
    assert all(r["test"]["mae"] < r["baselines"]["median"]["test"]["mae"] for r in runs)
