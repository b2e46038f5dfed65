"""Train and evaluate one composition: ``python -m forcevision experiment=rpctcn_liver [overrides]``.

A thin app over :func:`forcevision.runner.pipeline.run` (assemble, fit, evaluate, report). The value
returned to Hydra (what a sweeper minimises) is ``optimized_metric``, a validation metric.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from omegaconf import DictConfig

from forcevision.config.app import run_app
from forcevision.runner import pipeline

__all__ = ["main", "run", "train_entry"]


def run(cfg: DictConfig) -> dict[str, Any]:
    """Train, evaluate and report one run (see :func:`forcevision.runner.pipeline.run`); its metrics."""
    return pipeline.run(cfg)


def train_entry(cfg: DictConfig) -> float | None:
    """Hydra task: run, then return the configured validation metric (never a test metric)."""
    metrics = run(cfg)
    return (metrics.get("optimized_metric") or {}).get("value")


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry: plugins (those named on the command line too) become config options, then Hydra;
    a config that cannot run is one line naming the key (exit 1)."""
    return run_app("train", train_entry, argv, pipeline.CONFIG_ERRORS, components=True, sweep_value=True)


if __name__ == "__main__":
    raise SystemExit(main())
