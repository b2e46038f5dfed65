"""Export point clouds to PLY: ``python -m forcevision ply source=<store or recording> out=<dir> [frames=[0,10]]``.

A Hydra app on ``conf/ply.yaml`` (``--help`` lists its options); :func:`forcevision.data.ply.export_clouds`
is the same from Python.
One ``<recording>_<frame>.ply`` per frame (see :mod:`forcevision.data.ply` for the two kinds of cloud).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from forcevision.config.app import REPORTED_ERRORS, run_app
from forcevision.data.ply import PlyError, export_clouds
from forcevision.utils.progress import quiet_mode

__all__ = ["main", "run"]


def run(cfg: DictConfig) -> int:
    """Hydra task: ``export_clouds`` with the composed options; the last line says where the files are."""
    opts = OmegaConf.to_container(cfg, resolve=True)
    with quiet_mode(opts.get("quiet")):
        paths = export_clouds(
            str(opts["source"]),
            str(opts["out"]),
            frames=opts.get("frames"),
            recording=opts.get("recording"),
            cloud=str(opts.get("cloud", "encoder")),
            points=opts.get("points"),
            show=bool(opts.get("show", True)),
        )
    shown = ", ".join(p.name for p in paths[:3]) + (", …" if len(paths) > 3 else "")
    print(f"wrote {len(paths)} PLY file(s) ({opts.get('cloud')} cloud): {shown}")
    print(f"ply: {Path(str(opts['out'])).resolve()}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/ply.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("ply", run, argv, errors=(*REPORTED_ERRORS, PlyError))


if __name__ == "__main__":
    raise SystemExit(main())
