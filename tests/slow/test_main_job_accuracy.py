"""The main job's composition on the default synthetic liver benchmark, three seeds:
``python -m forcevision -m experiment=contact_tcn_ensemble_liver seed=0,1,2`` (five heads, an EMA of the weights;
the test split is the six recordings' blocked test blocks plus four recordings held out whole).

Asserted: a band derived from the spread measured over five seeds on two kinds of CPU (docs/results.md), never the
digits of one machine. Measured 2026-12-24 on a 2-core AMD EPYC: seeds 0–4 gave 3.796 ± 0.114 N with its AVX-512
kernels, seed 0 gave 3.660 N with torch, oneDNN and MKL limited to AVX2 (an AVX2-only CPU's kernels), against a
training median of 18.117 N. Each seed must fall within MEAN ± BAND_STDS · STD, every seed below 0.3 × its median,
r ≥ 0.95, and the signed bias of every |F| > 40 N bin with ≥ 5 test frames within ±BIN_BIAS of the bin's force
(measured: at most 9.4 %, the goal being 10 %; the band leaves room for a CPU whose kernels land differently).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import run_multirun

#: test MAE (N) over seeds 0–4, five members, 2-core AMD EPYC with AVX-512 kernels (docs/results.md)
MEAN, STD = 3.796, 0.114
#: how many measured stds a seed may land from the mean: the seed-to-seed and CPU-to-CPU spread both fit
BAND_STDS = 4.0
#: the largest signed bias of a > 40 N bin, as a share of its mean force
BIN_BIAS = 0.15


@pytest.mark.slow
def test_contact_tcn_sees_forces_within_the_measured_band(tmp_path: Path) -> None:
    runs = run_multirun(tmp_path, ["experiment=contact_tcn_ensemble_liver", "seed=0,1,2"])
    assert len(runs) == 3
    mae = [r["test"]["mae"] for r in runs]
    median = [r["baselines"]["median"]["test"]["mae"] for r in runs]
    print(f"contact_tcn test MAE {mae}, median baseline {median}")
    for m, b, run in zip(mae, median, runs, strict=True):
        assert abs(m - MEAN) <= BAND_STDS * STD, (m, MEAN, STD)
        assert m <= 0.3 * b
        assert run["test"]["pearson_r"] >= 0.95
        assert run["split"]["test"] > 1500  # the held-out recordings are in the test split
        for b_ in run["test"]["per_bin"]:
            if b_["lo"] is not None and b_["lo"] >= 40.0 and b_["n"] >= 5:
                assert abs(b_["relative_bias"]) <= BIN_BIAS, b_
