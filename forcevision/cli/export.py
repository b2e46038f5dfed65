"""Export a checkpoint: ``python -m forcevision export ckpt_path=<file> format=onnx out=<dir>``.

A Hydra app on ``conf/export.yaml``: one ONNX graph per encoder slot, one head graph and ``manifest.json``,
each graph checked against torch and timed with ``check=true``. The library is
:func:`forcevision.inference.export.export_checkpoint`; :class:`forcevision.inference.onnx_backend.OnnxBackend`
runs an export.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from forcevision.config.app import REPORTED_ERRORS, run_app
from forcevision.inference.export import ExportError, export_checkpoint
from forcevision.inference.onnx_backend import MANIFEST

__all__ = ["main", "run"]


def run(cfg: DictConfig) -> int:
    """Hydra task: discover plugins (``plugins.dirs``), export ``ckpt_path`` to ``out``, print the check."""
    from forcevision.registry import discovery

    opts = OmegaConf.to_container(cfg, resolve=True)
    discovery.discover(plugin_dirs=[str(d) for d in (opts.get("plugins") or {}).get("dirs") or []])
    manifest = export_checkpoint(
        str(opts["ckpt_path"]),
        str(opts["out"]),
        format=str(opts["format"]),
        opset=opts["opset"],
        check=bool(opts["check"]),
        tolerance=float(opts["tolerance"]),
        runs=opts["runs"],
        threads=opts.get("threads"),
        seed=int(opts["seed"]),
        shapes=opts.get("shapes") or {},
        log=print,
    )
    files = [i["file"] for i in manifest["slots"].values()] + [manifest["head"]["file"], MANIFEST]
    print(f"exported {', '.join(files)} to {Path(str(opts['out'])).resolve()}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/export.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("export", run, argv, errors=(*REPORTED_ERRORS, ExportError, ImportError, KeyError))


if __name__ == "__main__":
    raise SystemExit(main())
