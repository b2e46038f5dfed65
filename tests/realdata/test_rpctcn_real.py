"""The first vertical slice on real data: staged RPC-TCN on the shared liver sample, blocked split."""

from __future__ import annotations

import json

import pytest

from tests.conftest import LIVER_SAMPLE, requires_shared

pytestmark = [requires_shared, pytest.mark.realdata]


def test_staged_rpctcn_beats_the_median_baseline_on_the_held_out_block(compose, tmp_path):
    from forcevision.train import run

    cfg = compose(["experiment=rpctcn_liver", "data=gao2018", f"data.root={LIVER_SAMPLE}", "logger=none"])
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
    print(f"real sample, blocked test block: RPC-TCN MAE {model:.3f} N vs median baseline {median:.3f} N")
    assert model < median
