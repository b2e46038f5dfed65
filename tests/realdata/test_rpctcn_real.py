"""Real data: staged RPC-TCN with the pretrained EfficientNet-Lite0 image slot on the shared liver sample,
blocked split: seed 0 in the default suite, seeds 0–2 in the slow one (`make test-slow`).

Since issue 10 (training randomness starts from the seed after assembly, and no test curve draws from the
RNG during training) seeds 0 / 1 / 2 / 3 score 5.519 / 5.634 / 6.541 / 5.278 N against the median's
6.128 N and the nearest-frame baseline's 12.565 N (docs/results.md). Against the median that is inside
the seeds' spread (std 0.55 N), so it is printed, not asserted: an assertion there passes or fails by
luck. What holds with a margin far larger than the spread is asserted: every seed beats the
nearest-frame baseline by more than 3 N (the worst seed is 6.0 N better), and the split keeps val and
test windows apart.
"""

from __future__ import annotations

import pytest

from tests.conftest import requires_shared, train_on_liver_sample

pytestmark = [requires_shared, pytest.mark.realdata]


SEEDS = (0, 1, 2)


def test_staged_rpctcn_lite_on_the_held_out_block(tmp_path):
    """Seed 0 in the default suite (the feature extraction is most of its time)."""
    check_seeds(tmp_path, SEEDS[:1])


@pytest.mark.slow
def test_staged_rpctcn_lite_on_the_held_out_block_over_seeds(tmp_path):
    check_seeds(tmp_path, SEEDS)


def check_seeds(tmp_path, seeds: tuple[int, ...]) -> None:
    """Train each seed on the real sample's blocked split; assert the split and the nearest-frame margin."""
    results = []
    for seed in seeds:
        metrics, written = train_on_liver_sample(tmp_path, ["experiment=rpctcn_lite_liver"], seed)
        assert written["test"]["mae"] == pytest.approx(metrics["test"]["mae"])
        assert metrics["pretrained"] == {"rgb": True, "points": False}
        results.append(metrics)
    # the test block is the last 20 % of targets, after a gap of one window
    assert results[0]["split"]["method"] == "blocked"
    rows = (tmp_path / "seed0" / "predictions.csv").read_text().splitlines()[1:]
    test_frames = [int(line.split(",")[2]) for line in rows if line.startswith("test,")]
    val_last = max(int(line.split(",")[2]) for line in rows if line.startswith("val,"))
    assert min(test_frames) > val_last + 14  # val and test windows share no frame
    assert max(test_frames) == 700 - 1 - 7
    model = [m["test"]["mae"] for m in results]
    median = results[0]["baselines"]["median"]["test"]["mae"]
    nearest = results[0]["baselines"]["nearest_frame"]["test"]["mae"]
    print(
        f"real sample, blocked test block, seeds {seeds}: RPC-TCN-lite MAE "
        f"{' / '.join(f'{m:.3f}' for m in model)} N; median baseline {median:.3f} N, "
        f"nearest-frame baseline {nearest:.3f} N"
    )
    assert all(m < nearest - 3.0 for m in model), model
