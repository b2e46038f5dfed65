"""CLI: ``python -m forcevision.synth preset=liver out=<dir> n_recordings=6 frames=400 seed=0`` writes stores."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from omegaconf import OmegaConf

from forcevision.data.store import write_store
from forcevision.synth.generate import generate_recordings

DEFAULTS = {
    "preset": "liver",
    "out": None,
    "n_recordings": 6,  # the built-in benchmark's size (conf/data/synthetic_*.yaml)
    "frames": 400,
    "seed": 0,
    "rgb_size": 224,
    "depth_size": 151,
    "views": None,
    "n_tools": 1,
    "force_scale": 1.0,
    "noise": True,
    "rest_fraction": 0.1,
    "elastic": False,
}


def main(argv: list[str] | None = None) -> int:
    """Parse key=value arguments, generate the recordings, write one store per recording under ``out``."""
    from rich.progress import Progress

    args = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in args):
        print(__doc__ + "\nkeys (default): " + ", ".join(f"{k}={v}" for k, v in DEFAULTS.items()))
        return 0
    cfg = OmegaConf.merge(OmegaConf.create(DEFAULTS), OmegaConf.from_dotlist(args))
    unknown = set(cfg) - set(DEFAULTS)
    if unknown:
        raise SystemExit(f"unknown key(s) {sorted(unknown)}; valid: {', '.join(DEFAULTS)}")
    if cfg.out is None:
        raise SystemExit("out=<dir> is required")
    opts = OmegaConf.to_container(cfg, resolve=True)
    out = Path(str(opts.pop("out")))
    total = int(opts["n_recordings"]) * int(opts["frames"])
    start = time.perf_counter()
    with Progress(transient=True) as bar:
        task = bar.add_task(f"synth {opts['preset']}", total=total)
        recs = generate_recordings(**opts, progress=lambda k: bar.advance(task, k))
    elapsed = time.perf_counter() - start
    for rec in recs:
        print(write_store(rec, out / rec.name))
    print(f"{total} frames in {elapsed:.1f} s: {total / max(elapsed, 1e-9):.0f} frames/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
