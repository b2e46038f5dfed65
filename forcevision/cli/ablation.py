"""Ablation tables like the paper's Table 1, from the jobs of a Hydra multirun.

``python -m forcevision ablation sweep=ablation_liver`` runs the multirun of ``forcevision.cli.train``
that the experiment declares (the four models × seeds) with one ``data.margin`` for every job: the
largest lookbehind or lookahead of the heads it trains (:func:`forcevision.runner.ablation_sweep.common_margin`), so a single-frame and a
15-frame head are scored on the same target frames. When the sweep ends, the ``ResultsTable`` Hydra
callback writes ``results.md``, ``results.csv`` and ``mae_against_epoch.png`` into the sweep dir;
``python -m forcevision ablation sweep_dir=<dir>`` rebuilds them from any finished sweep. The command
line is a Hydra app on ``conf/ablation.yaml``; overrides after ``--`` go to every training job.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from forcevision.config.app import run_app
from forcevision.runner.ablation_sweep import run, split_argv


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/ablation.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    own, train = split_argv(sys.argv[1:] if argv is None else argv)
    return run_app("ablation", lambda cfg: run(cfg, train), own, components=True)


if __name__ == "__main__":
    sys.exit(main())
