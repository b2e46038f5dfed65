"""Ingest a raw recording into the store: ``python -m forcevision ingest format=… source=… out=…``.

The command line is a Hydra app on ``conf/ingest.yaml`` (its options, defaults and meanings; ``--help``
lists them); :func:`forcevision.data.ingest.ingest` is the same from Python.
"""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig, OmegaConf

from forcevision.config.app import drop_unset, run_app
from forcevision.data.ingest import ingest


def run(cfg: DictConfig) -> int:
    """Hydra task: ``ingest`` with the composed options (those left at null are not passed)."""
    opts = drop_unset(OmegaConf.to_container(cfg, resolve=True))
    ingest(str(opts.pop("format")), str(opts.pop("source")), str(opts.pop("out")), **opts)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/ingest.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("ingest", run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
