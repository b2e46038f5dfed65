"""Staged feature extraction vs the reference code's per-window encoding, and fp32 vs bf16 autocast.

Prints medians of repeated runs and their ratios, measured side by side in one process:
    python bench/extract_features.py [--windows 32] [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import warnings

import numpy as np
import torch

os.environ.setdefault("FORCEVISION_OFFLINE", "1")
warnings.filterwarnings("ignore")

from forcevision.benchmarks.inputs import RPCTCN  # noqa: E402
from forcevision.benchmarks.machine import machine_line, median_ms  # noqa: E402
from forcevision.data.frames import PointCloudSpec, frame_inputs  # noqa: E402
from forcevision.data.windows import WindowSpec  # noqa: E402
from forcevision.models.estimator import ForceEstimator  # noqa: E402
from forcevision.synth.generate import generate_recordings  # noqa: E402


def main() -> None:
    """Time the encoders staged (each frame once) in fp32 and bf16, and per window in bf16; print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--windows", type=int, default=32, help="consecutive target windows to encode")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--batch", type=int, default=8)
    args = parser.parse_args()

    rec = generate_recordings("liver", n_recordings=1, frames=args.windows + 14 + 2, seed=0)[0]
    est = ForceEstimator(**RPCTCN).eval()
    targets = np.arange(7, 7 + args.windows)
    frames = WindowSpec(7, 7).frames_needed([(0, targets)])[0]
    spec = PointCloudSpec()

    def encode(frame_idx: np.ndarray, precision: str) -> None:
        ctx = torch.autocast("cpu", dtype=torch.bfloat16) if precision == "bf16" else contextlib.nullcontext()
        with torch.no_grad(), ctx:
            for start in range(0, len(frame_idx), args.batch):
                idx = frame_idx[start : start + args.batch]
                inputs = frame_inputs(rec, idx, ("points", "rgb"), spec)
                for enc in est.encoders.values():
                    enc(torch.from_numpy(inputs[enc.input_key]))

    per_window = np.concatenate([np.arange(t - 7, t + 8) for t in targets])  # every frame 15×
    encode(frames[:8], "32")  # warm-up
    results = {}  # median seconds of each (mode, precision)
    for precision in ("32", "bf16"):
        ms = median_ms(lambda p=precision: encode(frames, p), args.repeats, warmup=0)
        results[("staged", precision)] = ms / 1e3
    ms = median_ms(lambda: encode(per_window, "bf16"), max(1, args.repeats - 2), warmup=0)
    results[("per_window", "bf16")] = ms / 1e3

    print(machine_line())
    print(
        f"RPC-TCN encoders (VGG16 + PointNet), {args.windows} windows, {len(frames)} distinct frames, "
        f"torch threads {torch.get_num_threads()}"
    )
    print("| mode | precision | frames encoded | median s | ms per window |")
    print("| --- | --- | --- | --- | --- |")
    for (mode, precision), sec in results.items():
        n = len(frames) if mode == "staged" else len(per_window)
        print(f"| {mode} | {precision} | {n} | {sec:.2f} | {1000 * sec / args.windows:.0f} |")
    print(
        f"ratio per_window/staged (bf16): {results[('per_window', 'bf16')] / results[('staged', 'bf16')]:.1f}x"
    )
    print(f"ratio fp32/bf16 (staged): {results[('staged', '32')] / results[('staged', 'bf16')]:.2f}x")


if __name__ == "__main__":
    main()
