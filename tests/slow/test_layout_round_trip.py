"""The round trip of issue 27 at full size: the default synthetic liver benchmark written in each raw layout
as a lab records it (``python -m forcevision synth layout=…``), ingested, and trained on.

The lossless layouts (store, folder, rosbag) give the main job (``experiment=contact_tcn_ensemble_liver``,
seed 0) the in-memory run's metrics to 1e-6; the MP4 of video_csv (RGB only, so an RGB composition,
``experiment=change_tcn_lite_liver``) gives its test MAE within ``VIDEO_MAE_TOLERANCE`` of the in-memory
run's on the same frames (a large cost: mp4v doubles that model's test MAE).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from forcevision.data.ingest import ingest
from forcevision.synth.generate import generate_recordings
from forcevision.synth.layouts import ingest_options, write_layout
from tests.conftest import compose_train

MAIN = ["experiment=contact_tcn_ensemble_liver", "seed=0", "logger=none"]
RGB = ["experiment=change_tcn_lite_liver", "seed=0", "logger=none"]
#: relative test-MAE difference the mp4v codec may cause. Measured 2026-12-24 (first full-size run, AMD EPYC,
#: AVX512): 12.665 N against 6.362 N in memory, 1.99 ×: mp4v's mean error of 2.8 / 255 per pixel doubles the
#: error of a model that reads the frame against its rest image (docs/own-recordings.md). The bound keeps that
#: measured cost from growing unnoticed; it is no claim that MP4 is harmless
VIDEO_MAE_TOLERANCE = 1.25


def _train(tmp_path: Path, name: str, overrides: list[str]) -> dict:
    from forcevision.cli.train import run

    out = tmp_path / name
    run(compose_train([*overrides, f"paths.cache_dir={out / 'cache'}"], out))
    return json.loads((out / "metrics.json").read_text())


def benchmark() -> dict:
    """The default synthetic benchmark's generator options (conf/synthetic/benchmark.yaml, liver)."""
    from omegaconf import OmegaConf

    from forcevision.utils.paths import config_dir

    options = OmegaConf.to_container(OmegaConf.load(config_dir() / "synthetic" / "benchmark.yaml"))
    return {**options, "preset": "liver"}


def _stores(tmp_path: Path, layout: str) -> Path:
    root = tmp_path / layout
    for rec in generate_recordings(**benchmark()):
        if layout == "store":
            write_layout(rec, root / "store", "store")
            continue
        options = ingest_options(layout, rec, write_layout(rec, root / "raw", layout))
        fmt, source = options.pop("format"), options.pop("source")
        ingest(fmt, source, root / "store" / rec.name, show=False, **options)
    return root / "store"


@pytest.mark.slow
def test_every_layout_at_full_size_ingests_back_to_the_benchmark(tmp_path: Path) -> None:
    """The arrays the models read, for the whole default benchmark: exact for store, folder and rosbag (ROS 2
    and ROS 1), within the codec's error for video_csv (RGB only)."""
    from tests.unit.test_synth_layouts import VIDEO_MEAN_ABS_RGB, _assert_same_recording, _ingest_layout

    layouts = ["folder", "video_csv"]
    try:
        import rosbags  # noqa: F401

        layouts += ["rosbag-2", "rosbag-1"]
    except ImportError:
        pass
    for rec in generate_recordings(**benchmark()):
        for layout in layouts:
            name, _, version = layout.partition("-")
            got = _ingest_layout(
                rec, name, tmp_path / layout, **({"ros_version": int(version)} if version else {})
            )
            if name == "video_csv":
                err = np.abs(got.rgb.astype(np.int16) - rec.rgb.astype(np.int16)).mean()
                print(f"{rec.name} video_csv mean |RGB error| {err:.2f}")
                assert err <= VIDEO_MEAN_ABS_RGB and np.array_equal(got.force, rec.force)
            else:
                _assert_same_recording(got, rec)


@pytest.mark.slow
def test_every_lossless_layout_trains_the_main_job_to_the_in_memory_metrics(tmp_path: Path) -> None:
    # the stores hold the benchmark's six recordings; in memory, none generated to be held out either
    reference = _train(tmp_path, "memory", [*MAIN, "data.synthetic.held_out=0"])
    layouts = ["store", "folder"]
    try:
        import rosbags  # noqa: F401

        layouts.append("rosbag")
    except ImportError:
        pass
    for layout in layouts:
        got = _train(tmp_path, f"run_{layout}", [*MAIN, f"data.root={_stores(tmp_path, layout)}"])
        print(layout, got["test"]["mae"], reference["test"]["mae"])
        for split in ("val", "test"):
            for key in ("mae", "pearson_r"):
                assert got[split][key] == pytest.approx(reference[split][key], rel=1e-6), (layout, split, key)


@pytest.mark.slow
def test_video_csv_trains_an_rgb_composition_within_the_codec_tolerance(tmp_path: Path) -> None:
    reference = _train(tmp_path, "memory", RGB)
    got = _train(tmp_path, "run_video", [*RGB, f"data.root={_stores(tmp_path, 'video_csv')}"])
    ratio = got["test"]["mae"] / reference["test"]["mae"]
    print(
        f"video_csv test MAE {got['test']['mae']:.3f} N vs in memory {reference['test']['mae']:.3f} N ({ratio:.3f} x)"
    )
    assert abs(ratio - 1.0) <= VIDEO_MAE_TOLERANCE
