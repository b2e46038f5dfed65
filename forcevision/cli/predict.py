"""Predict force on new data: ``python -m forcevision predict ckpt_path=<file> source=<path> [out=<dir>]``.

A Hydra app on ``conf/predict.yaml`` (``--help`` lists its options). The source needs no force sensor:
a video file (RGB; optional ``depth=`` folder of 16-bit PNGs), a folder of PNG/JPG frames (optional
``depth=``), or a recording (a store, a gao2018 folder, a folder- or video-format recording, or a folder
of them). Each frame is encoded once, the head runs over every full window, and the run writes
predictions.csv (one row per frame; empty force where a frame has no full window), force_over_time.png
and overlay.mp4; where the source has forces, metrics.json too, scored like ``forcevision.cli.eval``.
The library is :func:`forcevision.runner.predict.run` (re-exported here as ``run``).
"""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig

from forcevision.config.app import run_app
from forcevision.runner.predict import run

__all__ = ["main", "run"]


def _task(cfg: DictConfig) -> int:
    """Hydra task: predict, exit code 0."""
    run(cfg)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/predict.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("predict", _task, argv)


if __name__ == "__main__":
    raise SystemExit(main())
