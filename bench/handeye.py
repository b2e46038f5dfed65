"""Hand-eye calibration estimated from the recording (forcevision/data/handeye.py) on the synthetic benchmark,
and what the main job makes of it.

    python bench/handeye.py calibrate [--out DIR]
    python bench/handeye.py train --stores DIR [--seeds 0 1 2] [--in-memory-check]

``calibrate``: the default synthetic liver benchmark (conf/synthetic/benchmark.yaml's options, the data of
``python -m forcevision experiment=contact_tcn_ensemble_liver``); per recording the locator's error (mm, vs
the tip truth), the estimate's rotation (degrees) and translation (mm) error against the true
meta.camera_from_specimen, its residual and inliers, and the time. With ``--out``, DIR/true holds the stores
as generated and DIR/estimate the same stores with the estimated calibration in their meta.

``train``: the main job (``python -m forcevision experiment=contact_tcn_ensemble_liver seed=S``) on
``data.root=DIR/true`` and ``data.root=DIR/estimate`` for each seed, one run at a time, and their test MAE;
``--in-memory-check`` first runs seed 0 on the in-memory data, which DIR/true must match. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from forcevision.benchmarks.machine import machine_record
from forcevision.data.handeye import attach_estimated_calibration, calibration_error, estimate_calibration
from forcevision.data.store import write_store
from forcevision.data.tool_tip import locate_tool_tips, locator_error_mm
from forcevision.synth.generate import generate_recordings

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENT = "contact_tcn_ensemble_liver"


def benchmark_options() -> dict[str, Any]:
    """The synthetic benchmark's generator options (conf/synthetic/benchmark.yaml), liver preset."""
    opts = yaml.safe_load((ROOT / "conf/synthetic/benchmark.yaml").read_text())
    opts["preset"] = "liver"
    return opts


def calibrate(out: Path | None) -> dict[str, Any]:
    """Per recording of the benchmark: locator error, estimate error, residual, inliers, seconds."""
    recs = generate_recordings(**benchmark_options(), progress=lambda n: None)
    rows = []
    for rec in recs:
        start = time.perf_counter()
        track = locate_tool_tips(rec)
        located_s = time.perf_counter() - start
        est = estimate_calibration(rec, track=track)
        total_s = time.perf_counter() - start
        err = calibration_error(est, rec.meta["camera_from_specimen"])
        rows.append(
            {
                "recording": rec.name,
                "view": rec.meta["view"],
                "tool": rec.meta["tool"],
                "locator": {k: round(v, 3) for k, v in locator_error_mm(rec, track).items()},
                "rotation_error_deg": round(err["rotation_deg"], 4),
                "translation_error_mm": round(err["translation_mm"], 3),
                **{k: v for k, v in est.summary().items() if k != "method"},
                "locate_s": round(located_s, 2),
                "total_s": round(total_s, 2),
            }
        )
        if out is not None:
            write_store(rec, out / "true" / rec.name)
            write_store(attach_estimated_calibration(rec, track=track), out / "estimate" / rec.name)
    return {
        "recordings": rows,
        "max_rotation_error_deg": max(r["rotation_error_deg"] for r in rows),
        "max_translation_error_mm": max(r["translation_error_mm"] for r in rows),
        "median_locator_error_mm": float(np.median([r["locator"]["median_mm"] for r in rows])),
    }


def _train(seed: int, root: Path | None, run_dir: Path) -> dict[str, Any]:
    """One run of the main job; its test MAE read back from metrics.json."""
    cmd = [sys.executable, "-m", "forcevision", f"experiment={EXPERIMENT}", f"seed={seed}", "quiet=true"]
    cmd += [f"hydra.run.dir={run_dir}"] + ([f"data.root={root}"] if root is not None else [])
    start = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    return {
        "command": " ".join(cmd[1:]),
        "test_mae": metrics["test"]["mae"],
        "val_mae": metrics["val"]["mae"],
        "wall_s": round(time.perf_counter() - start, 1),
    }


def train(stores: Path, seeds: list[int], in_memory_check: bool, runs: Path) -> dict[str, Any]:
    """The main job on the true and the estimated calibration, per seed; mean test MAE and their ratio."""
    out: dict[str, Any] = {}
    if in_memory_check:
        out["in_memory_seed0"] = _train(0, None, runs / "in_memory-0")
    for kind in ("true", "estimate"):
        out[kind] = {str(s): _train(s, stores / kind, runs / f"{kind}-{s}") for s in seeds}
        # progress on stderr, in case a later run fails
        print(json.dumps({kind: out[kind]}), file=sys.stderr, flush=True)
    mean = {k: float(np.mean([r["test_mae"] for r in out[k].values()])) for k in ("true", "estimate")}
    out["mean_test_mae"] = mean
    out["estimate_over_true"] = mean["estimate"] / mean["true"]
    return out


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, run the chosen measurement, print its JSON with the machine record."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    cal = sub.add_parser("calibrate")
    cal.add_argument("--out", type=Path, default=None)
    tr = sub.add_parser("train")
    tr.add_argument("--stores", type=Path, required=True)
    tr.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    tr.add_argument("--in-memory-check", action="store_true")
    tr.add_argument("--runs", type=Path, default=ROOT / "outputs/bench_handeye")
    args = parser.parse_args(argv)
    if args.command == "calibrate":
        result = calibrate(args.out)
    else:
        result = train(args.stores.resolve(), args.seeds, args.in_memory_check, args.runs.resolve())
    print(json.dumps({"machine": machine_record(), **result}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
