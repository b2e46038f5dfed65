"""The image slot alone beats the constant on held-out blocks once it reads the frame against its rest image:
Change-TCN (EfficientNet-Lite0 of frame − rest image → TCN) and the same with the deformation histogram in
the depth slot, default synthetic liver benchmark, blocked split, three seeds
(``python -m forcevision -m experiment=change_tcn_lite_liver model=change_tcn_lite,change_dh_tcn_lite seed=0,1,2``).

Measured (docs/results.md, "The image against its rest state"): Change-TCN 6.05 / 6.69 / 7.27 N, with the
histogram 7.01 / 6.65 / 7.09 N, against the median's 12.18 N (0.50–0.60 ×); float-level differences of the
cached features move single seeds by ~1 N. Asserted with a margin: every run below 0.8 × the median, each
model's mean below 0.7 × it, r > 0.7 in every run, and the rest image fitted on the training frames.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from tests.conftest import run_multirun


@pytest.mark.slow
def test_the_image_read_against_its_rest_state_beats_the_median_on_held_out_blocks(tmp_path: Path) -> None:
    runs = run_multirun(
        tmp_path,
        [
            "experiment=change_tcn_lite_liver",
            "model=change_tcn_lite,change_dh_tcn_lite",
            "seed=0,1,2",
            "encoder_seed=0",
        ],
    )
    assert len(runs) == 6
    assert all(run["pretrained"]["rgb"] is True for run in runs)  # ImageNet Lite0 from the wheel
    assert all(set(run["rest_depth"].values()) == {"train"} for run in runs)  # fitted on training frames
    by_slots = {
        "change_tcn_lite": [r for r in runs if set(r["pretrained"]) == {"rgb"}],
        "change_dh_tcn_lite": [r for r in runs if set(r["pretrained"]) == {"rgb", "deformation"}],
    }
    for name, group in by_slots.items():
        assert len(group) == 3, name
        mae = [r["test"]["mae"] for r in group]
        median = [r["baselines"]["median"]["test"]["mae"] for r in group]
        r = [r["test"]["pearson_r"] for r in group]
        print(f"{name} test MAE {mae}, r {r}, median baseline {median}")
        assert all(m < 0.8 * b for m, b in zip(mae, median, strict=True)), name
        assert statistics.mean(mae) < 0.7 * statistics.mean(median), name
        assert min(r) > 0.7, name
