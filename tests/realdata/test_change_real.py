"""Real data: both slots read against the recording's rest state (EfficientNet-Lite0 of frame − rest image ⊕
the histogram of depth − rest depth → attention fusion → TCN) on the shared liver sample, blocked split,
seeds 0–2 (slow: `make test-slow`).

Measured (docs/results.md, "The image against its rest state"): seeds 0–5 score 5.112 / 3.135 / 3.085 /
5.016 / 3.561 / 4.323 N (r 0.79–0.94) against the median's 6.128 N: every seed below it, 0.66 × over six
seeds, short of the issue's 0.5 ×. Asserted with a margin: every seed below the median, the mean of seeds
0–2 below 0.8 × it (measured 0.62 ×), and the rest state fitted on the training frames.
"""

from __future__ import annotations

import statistics

import pytest

from tests.conftest import requires_shared, train_on_liver_sample

pytestmark = [requires_shared, pytest.mark.realdata]


@pytest.mark.slow
def test_both_slots_against_the_rest_state_beat_the_median_on_the_held_out_block(tmp_path):
    mae, median, r = [], [], []
    for seed in (0, 1, 2):
        overrides = ["experiment=change_dh_tcn_lite_liver", "model/fusion=attention"]
        metrics, written = train_on_liver_sample(tmp_path, overrides, seed)
        assert written["pretrained"] == {"rgb": True, "deformation": False}
        assert set(written["rest_depth"].values()) == {"train"}
        mae.append(metrics["test"]["mae"])
        median.append(written["baselines"]["median"]["test"]["mae"])
        r.append(metrics["test"]["pearson_r"])
    print(f"change_dh_tcn_lite (attention) real test MAE {mae}, r {r}, median baseline {median}")
    assert all(m < b for m, b in zip(mae, median, strict=True))
    assert statistics.mean(mae) < 0.8 * statistics.mean(median)
