"""Depth from a synthetic stereo endoscope (forcevision/synth/stereo.py, forcevision/data/stereo_depth.py) on the
default synthetic liver benchmark, and what depth-reading models make of it.

    python bench/stereo.py depth [--baselines 0.005 0.02 0.04] [--every 5]
    python bench/stereo.py stores --out DIR [--baselines 0.04 0.005]
    python bench/stereo.py train --stores DIR [--experiments dh_tcn_liver contact_tcn_ensemble_liver] [--seeds 0]
    python bench/stereo.py resolution [--scales 1 2 4 6] [--baseline 0.04]

``depth``: per baseline and recording, the median |stereo − true| depth over the tissue's valid pixels (mm),
the share of tissue pixels with a depth, the dimple's error (median |(stereo − stereo rest) − (true − true
rest)| where the tissue is pushed > 1 mm below its rest depth and no tool hovered at rest, on frames with
≥ 20 such pixels: what a deformation reader sees; ``dimple_depth_mm`` is the median push there, the error of
a depth that shows no dimple at all), and the matcher's frames/s (one thread; median over the frames of
the time of :meth:`StereoRig.depth`), on every ``--every``-th frame of the benchmark (conf/synthetic/
benchmark.yaml, liver, 6 × 400 frames, 224² RGB). ``stores``: DIR/sensor holds the benchmark as generated
(the Kinect-style depth camera, 151²), DIR/true the same recordings with the noise-free depth on the left RGB
grid, DIR/stereo-<mm>mm with the stereo depth (the RGB grid, the RGB camera's intrinsics); everything else
is the same. ``train``: each experiment (``python -m forcevision experiment=E seed=S data.root=DIR/<kind>``)
on every kind of store, one run at a time; test MAE and its ratio to the sensor's. ``resolution``: is the
depth error the camera's or the scene's? Each of the benchmark's six scenes (field and viewpoint; no tool,
no press: the rest surface the main job reads) seen by the stereo pair rendered at ``scale`` × the 224 px
grid (focal length × scale, same field of view and baseline): the median |stereo − true| depth over the
tissue on that grid and after a block median back onto the 224 px grid, the signed median, the valid
share and the matcher's seconds per pair (``depth_range`` 0.6–1.0 m). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import yaml

from forcevision.benchmarks.machine import machine_record
from forcevision.data.stereo_depth import StereoCalibration, StereoRig
from forcevision.data.store import write_store
from forcevision.synth.generate import generate_recordings
from forcevision.synth.render import Camera, Pose, SurfaceView
from forcevision.synth.stereo import (
    SPECIMEN_HEIGHT,
    generate_stereo_recordings,
    with_stereo_depth,
    with_true_depth,
)

ROOT = Path(__file__).resolve().parents[1]


def benchmark_options() -> dict[str, Any]:
    """The synthetic benchmark's generator options (conf/synthetic/benchmark.yaml), liver preset."""
    opts = yaml.safe_load((ROOT / "conf/synthetic/benchmark.yaml").read_text())
    opts["preset"] = "liver"
    return opts


def depth(baselines: list[float], every: int) -> dict[str, Any]:
    """Per baseline and recording: median tissue depth error (mm), valid share, frames/s; medians over all."""
    out: dict[str, Any] = {}
    for baseline in baselines:
        rows = []
        for pair in generate_stereo_recordings(baseline, **benchmark_options(), progress=lambda n: None):
            rig, rec = StereoRig(pair.calibration), pair.recording
            rest = range(0, int(rec.meta["rest_frames"]), every)  # before the first press
            rest_stereo = np.median([rig.depth(rec.rgb[i], pair.right[i])[0] for i in rest], axis=0)
            rest_true = np.median(pair.true_depth[list(rest)], axis=0)
            clear = pair.tissue[list(rest)].all(axis=0)  # tissue in every rest frame: no tool hovered there
            errors, shares, seconds, dimple, pushed_mm = [], [], [], [], []
            for i in range(0, len(rec), every):
                start = time.perf_counter()
                d, ok = rig.depth(rec.rgb[i], pair.right[i])
                seconds.append(time.perf_counter() - start)
                seen = ok & pair.tissue[i]
                errors.append(float(np.median(np.abs(d[seen] - pair.true_depth[i][seen]))) * 1e3)
                shares.append(float(seen.sum() / pair.tissue[i].sum()))
                # the dimple: tissue pushed > 1 mm below its rest depth; is depth − rest right there?
                pushed = pair.true_depth[i] - rest_true
                pit = (pushed > 1e-3) & pair.tissue[i] & clear & ok & (rest_stereo > 0)
                if pit.sum() >= 20:
                    dimple.append(float(np.median(np.abs(d - rest_stereo - pushed)[pit])) * 1e3)
                    pushed_mm.append(float(np.median(pushed[pit])) * 1e3)
            rows.append(
                {
                    "recording": rec.name,
                    "view": rec.meta["view"],
                    "median_error_mm": round(float(np.median(errors)), 3),
                    "tissue_valid_share": round(float(np.median(shares)), 3),
                    "dimple_error_mm": round(float(np.median(dimple)), 3) if dimple else None,
                    "dimple_depth_mm": round(float(np.median(pushed_mm)), 3) if dimple else None,
                    "dimple_frames": len(dimple),
                    "frames_per_s": round(1.0 / float(np.median(seconds)), 1),
                }
            )
        out[f"{baseline * 1e3:g}mm"] = {
            "recordings": rows,
            "median_error_mm": float(np.median([r["median_error_mm"] for r in rows])),
            "tissue_valid_share": float(np.median([r["tissue_valid_share"] for r in rows])),
            "dimple_error_mm": float(np.median([r["dimple_error_mm"] for r in rows if r["dimple_error_mm"]])),
            "dimple_depth_mm": float(np.median([r["dimple_depth_mm"] for r in rows if r["dimple_depth_mm"]])),
            "frames_per_s": float(np.median([r["frames_per_s"] for r in rows])),
            "params": StereoRig(pair.calibration).report()["params"],
        }
        print(
            json.dumps({k: v for k, v in out[f"{baseline * 1e3:g}mm"].items() if k != "recordings"}),
            file=sys.stderr,
        )
    return out


def _scaled(cam: Camera, scale: int) -> Camera:
    """``cam``'s field of view on a grid ``scale`` × finer (pixel centres kept where they were)."""
    return Camera(
        cam.size * scale,
        cam.fx * scale,
        cam.fy * scale,
        (cam.cx + 0.5) * scale - 0.5,
        (cam.cy + 0.5) * scale - 0.5,
    )


def resolution(scales: list[int], baseline: float) -> dict[str, Any]:
    """Per scale: the rest surface's stereo depth error on that grid and back on the 224 px one (module
    docstring), medians over the benchmark's six scenes."""
    scenes: list[Any] = []
    options = {**benchmark_options(), "frames": 40}  # the scenes only: field and viewpoint of each recording
    generate_recordings(**options, on_scene=lambda scene, *_: scenes.append(scene), progress=lambda n: None)
    out: dict[str, Any] = {"baseline_m": baseline, "scales": {}}
    for scale in scales:
        rows = []
        for index, scene in enumerate(scenes):
            cam, preset = _scaled(scene.cam_c, scale), scene.preset
            left = SurfaceView(cam, scene.pose, scene.field, preset.specular, preset.shininess)
            right_pose = Pose(scene.pose.origin - np.array([baseline, 0.0, 0.0]), scene.pose.axes)
            right = SurfaceView(cam, right_pose, scene.field, preset.specular, preset.shininess)
            k = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
            calib = StereoCalibration(
                k,
                np.zeros(5),
                k.copy(),
                np.zeros(5),
                np.eye(3),
                np.array([-baseline, 0.0, 0.0]),
                (cam.size,) * 2,
            )
            rig = StereoRig(calib, depth_range=[0.6, 1.0])
            start = time.perf_counter()
            d, ok = rig.depth(left.rgb0, right.rgb0)
            seconds = time.perf_counter() - start
            tissue = scene.field.sample(scene.field.height, left.x, left.y) > SPECIMEN_HEIGHT
            seen = ok & tissue
            error = (d - left.z)[seen] * 1e3
            n = scene.cam_c.size  # back onto the 224 px grid: the median of each block's valid depths
            blocks = (
                np.where(ok, d, np.nan).reshape(n, scale, n, scale).transpose(0, 2, 1, 3).reshape(n, n, -1)
            )
            with warnings.catch_warnings():  # a block with no valid depth stays NaN, silently
                warnings.simplefilter("ignore", RuntimeWarning)
                coarse = np.nanmedian(blocks, axis=-1) if scale > 1 else blocks[..., 0]
            v = scene.vc
            coarse_tissue = scene.field.sample(scene.field.height, v.x, v.y) > SPECIMEN_HEIGHT
            coarse_seen = np.isfinite(coarse) & coarse_tissue
            rows.append(
                {
                    "recording": index,
                    "median_error_mm": round(float(np.median(np.abs(error))), 3),
                    "signed_median_mm": round(float(np.median(error)), 3),
                    "median_error_224_mm": round(
                        float(np.median(np.abs(coarse - v.z)[coarse_seen])) * 1e3, 3
                    ),
                    "tissue_valid_share": round(float(seen.sum() / tissue.sum()), 3),
                    "seconds_per_pair": round(seconds, 3),
                }
            )
        summary = {
            key: float(np.median([r[key] for r in rows]))
            for key in ("median_error_mm", "median_error_224_mm", "tissue_valid_share", "seconds_per_pair")
        }
        out["scales"][str(scale)] = {"pixels": scenes[0].cam_c.size * scale, **summary, "scenes": rows}
        print(json.dumps({"scale": scale, **summary}), file=sys.stderr, flush=True)
    return out


def stores(out: Path, baselines: list[float]) -> dict[str, Any]:
    """DIR/sensor, DIR/true and DIR/stereo-<mm>mm stores of the benchmark (see the module docstring)."""
    kinds: dict[str, list[str]] = {}
    for k, baseline in enumerate(baselines):
        pairs = generate_stereo_recordings(baseline, **benchmark_options(), progress=lambda n: None)
        variants = {f"stereo-{baseline * 1e3:g}mm": with_stereo_depth}
        if k == 0:
            variants = {"sensor": lambda p: p.recording, "true": with_true_depth, **variants}
        for kind, make in variants.items():
            for pair in pairs:
                write_store(make(pair), out / kind / pair.recording.name)
            kinds[kind] = sorted(p.name for p in (out / kind).iterdir())
    return {"stores": str(out), "kinds": kinds}


def _train(experiment: str, seed: int, root: Path, run_dir: Path) -> dict[str, Any]:
    """One training run; its test and val MAE and the median baseline read back from metrics.json."""
    cmd = [sys.executable, "-m", "forcevision", f"experiment={experiment}", f"seed={seed}", "quiet=true"]
    cmd += ["logger=none", f"hydra.run.dir={run_dir}", f"data.root={root}"]
    start = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    return {
        "command": " ".join(["python", *cmd[1:]]),
        "test_mae": metrics["test"]["mae"],
        "val_mae": metrics["val"]["mae"],
        "test_pearson_r": metrics["test"]["pearson_r"],
        "median_baseline_test_mae": metrics["baselines"]["median"]["test"]["mae"],
        "wall_s": round(time.perf_counter() - start, 1),
    }


def train(store_root: Path, experiments: list[str], seeds: list[int], runs: Path) -> dict[str, Any]:
    """Every experiment on every kind of store under ``store_root``; test MAE over the sensor's."""
    kinds = sorted(p.name for p in store_root.iterdir() if p.is_dir())
    kinds = ["sensor", *[k for k in kinds if k != "sensor"]] if "sensor" in kinds else kinds
    out: dict[str, Any] = {}
    for experiment in experiments:
        result: dict[str, Any] = {}
        for kind in kinds:
            result[kind] = {
                str(s): _train(experiment, s, store_root / kind, runs / f"{experiment}-{kind}-{s}")
                for s in seeds
            }
            print(json.dumps({experiment: {kind: result[kind]}}), file=sys.stderr, flush=True)
        mean = {k: float(np.mean([r["test_mae"] for r in result[k].values()])) for k in kinds}
        result["mean_test_mae"] = mean
        if "sensor" in mean:
            result["over_sensor"] = {k: mean[k] / mean["sensor"] for k in kinds}
        out[experiment] = result
    return out


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, run the chosen measurement, print its JSON with the machine record."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    dp = sub.add_parser("depth")
    dp.add_argument("--baselines", type=float, nargs="+", default=[0.005, 0.02, 0.04])
    dp.add_argument("--every", type=int, default=5)
    st = sub.add_parser("stores")
    st.add_argument("--out", type=Path, required=True)
    st.add_argument("--baselines", type=float, nargs="+", default=[0.04, 0.005])
    tr = sub.add_parser("train")
    tr.add_argument("--stores", type=Path, required=True)
    tr.add_argument("--experiments", nargs="+", default=["dh_tcn_liver", "contact_tcn_ensemble_liver"])
    tr.add_argument("--seeds", type=int, nargs="+", default=[0])
    tr.add_argument("--runs", type=Path, default=ROOT / "outputs/bench_stereo")
    rs = sub.add_parser("resolution")
    rs.add_argument("--scales", type=int, nargs="+", default=[1, 2, 4, 6])
    rs.add_argument("--baseline", type=float, default=0.04)
    args = parser.parse_args(argv)
    if args.command in ("depth", "resolution"):
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        cv2.setNumThreads(1)
        torch.set_num_threads(1)
    if args.command == "resolution":
        result = resolution(args.scales, args.baseline)
    elif args.command == "depth":
        result = depth(args.baselines, args.every)
    elif args.command == "stores":
        result = stores(args.out.resolve(), args.baselines)
    else:
        result = train(args.stores.resolve(), args.experiments, args.seeds, args.runs.resolve())
    print(
        json.dumps({"machine": {**machine_record(), "cv2_threads": cv2.getNumThreads()}, **result}, indent=2)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
