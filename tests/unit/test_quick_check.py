"""trainer.fast_dev_run reads and encodes only the windows of the batches it runs (issue 13)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from forcevision.lit.datamodule import ForceDataModule
from forcevision.runner import assemble, pipeline

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(("value", "expected"), [(True, 32), (False, 0), (None, 0), (0, 0), (1, 32), (3, 96)])
def test_quick_check_targets_follow_lightnings_meaning(value, expected):
    assert assemble.quick_check_targets(value, 32) == expected


@pytest.mark.parametrize("value", [-1, "yes", 1.5])
def test_quick_check_targets_refuse_what_lightning_refuses(value):
    with pytest.raises(ValueError, match="trainer.fast_dev_run"):
        assemble.quick_check_targets(value, 32)


def test_quick_check_data_keeps_one_synthetic_recording_for_per_recording_splits():
    data = {"root": None, "split": {"method": "blocked"}, "synthetic": {"n_recordings": 6, "frames": 400}}
    assert assemble.quick_check_data(data)["synthetic"] == {"n_recordings": 1, "frames": 400, "held_out": 0}
    assert data["synthetic"]["n_recordings"] == 6  # the caller's config is not mutated
    for kept in (
        {"root": None, "split": {"method": "by_recording"}, "synthetic": {"n_recordings": 6}},
        {"root": "/some/recording", "split": {"method": "blocked"}},
        {"root": None, "split": "all", "synthetic": {"n_recordings": 6}},
    ):
        assert assemble.quick_check_data(kept) == kept


def test_first_recording_does_not_depend_on_how_many_follow():
    from forcevision.synth.generate import generate_recordings

    one = generate_recordings(n_recordings=1, frames=24, rgb_size=32, depth_size=24)[0]
    three = generate_recordings(n_recordings=3, frames=24, rgb_size=32, depth_size=24)[0]
    assert one.name == three.name
    np.testing.assert_array_equal(one.target, three.target)
    np.testing.assert_array_equal(one.depth, three.depth)


def test_keep_first_targets_cuts_every_split_to_its_first_frames(tmp_path):
    from tests.conftest import tiny_recording

    recs = [tiny_recording(200, "a"), tiny_recording(200, "b")]
    dm = ForceDataModule({"batch_size": 8, "split": {"method": "blocked"}}, 7, 7, ["rgb"], recordings=recs)
    dm.setup()
    before = {s: [(r, idx.copy()) for r, idx in pairs] for s, pairs in dm.splits.items()}
    dm.keep_first_targets(20)
    for split in ("train", "val", "test"):
        kept = np.concatenate([idx for _, idx in dm.splits[split]])
        whole = np.concatenate([idx for _, idx in before[split]])
        assert len(kept) == 20
        np.testing.assert_array_equal(kept, whole[:20])  # the first ones, in dataset order
        frames = sum(len(f) for f in dm.frames_needed((split,)).values())
        assert frames <= 20 + 14 * len(dm.splits[split])  # per recording, one contiguous run of targets
    with pytest.raises(ValueError, match="n must be >= 1"):
        dm.keep_first_targets(0)


def test_fast_dev_run_encodes_only_the_frames_its_batches_read(compose, monkeypatch):
    """rpctcn composition at small sizes: frames encoded ≤ 3 splits × (batch + window − 1), one recording."""
    seen = {}
    real = assemble.extract_features

    def counting(estimator, recordings, frames, *args, **kwargs):
        seen["recordings"] = len(recordings)
        seen["frames"] = sum(len(v) for v in frames.values())
        return real(estimator, recordings, frames, *args, **kwargs)

    monkeypatch.setattr(assemble, "extract_features", counting)
    cfg = compose(
        [
            "experiment=rpctcn_liver",
            "trainer.fast_dev_run=true",
            "trainer.accelerator=cpu",
            "data.synthetic.frames=200",
            "data.synthetic.rgb_size=64",
            "data.synthetic.depth_size=48",
            "data.points.n=256",
            "data.batch_size=8",
            "model/encoder@model.encoders.rgb=resnet18",
            "model.encoders.rgb.pretrained=false",
        ]
    )
    metrics = pipeline.run(cfg)
    assert seen["recordings"] == 1  # 6 recordings in the config; the blocked split needs the first only
    assert seen["frames"] <= 3 * (8 + 14)
    assert metrics["quick_check"] == {"targets_per_split": 8, "recordings": 1}
    assert metrics["test"]["n"] == 8
    machine = metrics["machine"]  # metrics.json names the CPU the numbers came from, and what auto is there
    assert machine["cpu"] and machine["cpu_capability"] and machine["precision_auto"] in ("32", "bf16")


def test_quickstart_quotes_the_current_defaults_and_results():
    """docs/quickstart.md's numbers: the benchmark's size and split from the config, the main job's
    result from docs/results.md (so neither drifts silently)."""
    text = (ROOT / "docs/quickstart.md").read_text()
    bench = yaml.safe_load((ROOT / "conf/synthetic/benchmark.yaml").read_text())
    size = re.search(r"(\d+) recordings × (\d+) frames", text)
    assert size and (int(size[1]), int(size[2])) == (bench["n_recordings"], bench["frames"])
    data = yaml.safe_load((ROOT / "conf/data/synthetic.yaml").read_text())
    quoted = re.search(r"\((\d+)/(\d+)/(\d+) % of the target frames\)", text)
    assert quoted and [int(q) / 100 for q in quoted.groups()] == data["split"]["fractions"]
    assert "experiment=contact_tcn_ensemble_liver" in (ROOT / "Makefile").read_text()
    result = re.search(r"test MAE ([\d.]+) ± ([\d.]+) N against ([\d.]+) N for the median", text)
    results = (ROOT / "docs/results.md").read_text()
    main_row = re.search(r"\| AVX512 \(the CPU's own\) \| 0–4 \| [^|]+ \| \*\*([\d.]+) ± ([\d.]+)\*\*", results)
    median_row = re.search(r"\| baseline: median \| \| ([\d.]+) \|", results)
    assert result and main_row and median_row
    assert result.groups() == (main_row[1], main_row[2], median_row[1])
    frames = re.search(r"encodes (\d+) frames with VGG16 instead of (\d+)", text)
    assert frames and int(frames[2]) == bench["n_recordings"] * bench["frames"]
    assert int(frames[1]) == 3 * (32 + 14)  # data.batch_size 32, a 15-frame window, three splits
