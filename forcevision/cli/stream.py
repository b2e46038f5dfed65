"""Live force estimation: ``python -m forcevision stream ckpt_path=<file> source=<dir>``.

A Hydra app on ``conf/stream.yaml``: replays a recording frame by frame through a checkpoint, prints
latency percentiles and the frame rate, and writes ``stream.csv`` to its run folder
(:func:`forcevision.inference.replay.run`; the streaming library is :mod:`forcevision.inference.stream`).
"""

from __future__ import annotations

from collections.abc import Sequence

from forcevision.config.app import run_app
from forcevision.inference.replay import run

__all__ = ["main", "run"]


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/stream.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("stream", run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
