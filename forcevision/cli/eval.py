"""Evaluate a checkpoint on any data: ``python -m forcevision eval ckpt_path=<file> data=... [data.split=all]``.

Needs nothing but the checkpoint and the data; writes metrics.json and predictions.csv like a training
run (:func:`forcevision.runner.evaluate_checkpoint.run`, re-exported here as ``run``).
"""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig

from forcevision.config.app import run_app
from forcevision.runner.assemble import CONFIG_ERRORS
from forcevision.runner.evaluate_checkpoint import run

__all__ = ["main", "run"]


def _task(cfg: DictConfig) -> None:
    run(cfg)


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry (conf/eval.yaml); plugins are discovered and become options before composition."""
    return run_app("eval", _task, argv, (*CONFIG_ERRORS, FileNotFoundError), components=True)


if __name__ == "__main__":
    raise SystemExit(main())
