"""int8 image encoders against fp32 and bf16 on this CPU, side by side in one process; prints one JSON object.

    python bench/int8.py [--models vgg16,efficientnet_lite0] [--repeats 5] [--threads N] [--mae] [--seeds 0]

Per encoder (synthetic liver frames, 224×224): ms per frame at batch 1 and 8 of torch fp32, torch bf16
autocast, onnxruntime fp32 and onnxruntime int8 (static QDQ, per-channel weights, 32 calibration frames),
timed in interleaved rounds; each one's relative feature difference to torch fp32 (median over held-out
frames). ``--mae``: an EfficientNet-Lite0 RPC-TCN trained on fp32 features of a small synthetic liver set,
evaluated with fp32, bf16 and int8 features (``python -m forcevision eval extract.precision=…``), per seed.
The measurements are :mod:`forcevision.benchmarks.int8`'s; the machine record heads the output.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import warnings

os.environ.setdefault("FORCEVISION_OFFLINE", "1")
warnings.filterwarnings("ignore")

import torch  # noqa: E402

from forcevision.benchmarks.int8 import encoder_precisions, int8_mae, liver_frames  # noqa: E402
from forcevision.benchmarks.machine import machine_record  # noqa: E402


def main() -> None:
    """Command line: time and compare the encoders' precisions (and the MAE with ``--mae``); print JSON."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--models", default="vgg16,efficientnet_lite0", help="registry names, comma-separated"
    )
    parser.add_argument("--repeats", type=int, default=5, help="interleaved timing rounds")
    parser.add_argument("--threads", type=int, default=None, help="torch and onnxruntime threads")
    parser.add_argument("--frames", type=int, default=64, help="frames: half of the first 64 calibrate")
    parser.add_argument("--mae", action="store_true", help="also train and evaluate (a few minutes)")
    parser.add_argument("--seeds", default="0", help="with --mae: training seeds, comma-separated")
    parser.add_argument("--cache", default=None, help="keep the int8 graphs here (default: not kept)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    frames = liver_frames(max(args.frames, 40))
    result = {"machine": machine_record(), "encoders": {}}
    for name in [m for m in args.models.split(",") if m]:
        result["encoders"][name] = encoder_precisions(
            name, frames, calibration=min(32, len(frames) // 2), repeats=args.repeats, cache_dir=args.cache
        )
        print(json.dumps({name: result["encoders"][name]["ms_per_frame"]}), file=sys.stderr, flush=True)
    if args.mae:
        result["mae"] = []
        for seed in [int(s) for s in args.seeds.split(",") if s]:
            with tempfile.TemporaryDirectory(prefix="forcevision-int8-mae-") as root:
                result["mae"].append(int8_mae(root, seed=seed))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
