"""Real data: staged RPC-TCN with the pretrained EfficientNet-Lite0 image slot on the shared liver sample,
blocked split.

Over seeds 0 / 1 / 2 (``python -m forcevision experiment=ablation_lite_liver data=gao2018 data.root=...``) it
scored 4.451 / 4.755 / 4.191 N against the median's 6.128 N (docs/results.md), and this test's run (seed 0,
fresh cache, so the frames are batched differently at extraction) 5.031 N; the assertion, < 0.9 × median
(5.52 N), sits 0.48 N above the worst of these, more than the seeds' spread (std 0.28 N). The random-VGG16
RPC-TCN this test used before scored 7.10 N with fp32 features: with random backbones the margin was never
robust.
"""

from __future__ import annotations

import json

import pytest

from tests.conftest import LIVER_SAMPLE, requires_shared

pytestmark = [requires_shared, pytest.mark.realdata]


def test_staged_rpctcn_lite_beats_the_median_baseline_on_the_held_out_block(compose, tmp_path):
    from forcevision.train import run

    cfg = compose(
        [
            "experiment=rpctcn_lite_liver",
            "data=gao2018",
            f"data.root={LIVER_SAMPLE}",
            "logger=none",
            "encoder_seed=0",
        ]
    )
    metrics = run(cfg)
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert written["test"]["mae"] == pytest.approx(metrics["test"]["mae"])
    # the test block is the last 20 % of targets, after a gap of one window
    assert metrics["split"]["method"] == "blocked"
    frames = [
        int(line.split(",")[2])
        for line in (tmp_path / "run" / "predictions.csv").read_text().splitlines()[1:]
        if line.startswith("test,")
    ]
    train_max = max(
        int(line.split(",")[2])
        for line in (tmp_path / "run" / "predictions.csv").read_text().splitlines()[1:]
        if line.startswith("val,")
    )
    assert min(frames) > train_max + 14  # val and test windows share no frame
    assert max(frames) == 700 - 1 - 7
    model, median = metrics["test"]["mae"], metrics["baselines"]["median"]["test"]["mae"]
    print(
        f"real sample, blocked test block: RPC-TCN-lite MAE {model:.3f} N vs median baseline {median:.3f} N"
    )
    assert metrics["pretrained"] == {"rgb": True, "points": False}
    assert model < 0.9 * median
