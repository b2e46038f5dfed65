"""Train and evaluate one composition: ``python -m forcevision experiment=rpctcn_liver [overrides]``.

A thin Hydra entry: the pipeline (:mod:`forcevision.runner.pipeline`) assembles, fits, evaluates and reports.
The value returned to Hydra (what a sweeper minimises) is ``optimized_metric``, a validation metric.
"""

from __future__ import annotations

import sys
from typing import Any

from omegaconf import DictConfig

from forcevision.runner import pipeline

__all__ = ["main", "run", "train_entry"]


def run(cfg: DictConfig) -> dict[str, Any]:
    """Train, evaluate and report one run (see :func:`forcevision.runner.pipeline.run`); its metrics."""
    return pipeline.run(cfg)


def train_entry(cfg: DictConfig) -> float | None:
    """Hydra task: run, then return the configured validation metric (never a test metric)."""
    try:
        metrics = run(cfg)
    except pipeline.CONFIG_ERRORS as exc:  # the message names the key and the fix
        print(f"train failed: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
    return (metrics.get("optimized_metric") or {}).get("value")


def main() -> None:
    """Console entry: plugins (those named on the command line too) become config options, then Hydra."""
    import hydra

    from forcevision.config.components import prepare_composition
    from forcevision.utils.paths import config_dir

    try:  # a mistyped key fails here (validation.ConfigKeyError), with its full name and suggestions
        prepare_composition(sys.argv[1:], config_name="train")
    except ValueError as exc:
        raise SystemExit(f"train failed: {exc}") from None
    hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="train")(train_entry)()


if __name__ == "__main__":
    main()
