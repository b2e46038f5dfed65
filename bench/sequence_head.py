"""TCN sequence mode vs per-window forward on one long sequence: speed-up and the largest difference.

    python bench/sequence_head.py [--frames 1000] [--in-dim 1792] [--repeats 5] [--threads 1]

The head is the reference TCN (defaults: window 15, channels 64-128-256, kernels 7-3-3) in eval mode on
``in_dim``-wide fused features (1792 = EfficientNet-Lite0's 1280 ⊕ PointNet's 512, the rpctcn_lite
composition). Per window: every window of the sequence unfolded and run through ``forward`` in one batch;
sequence: ``forward_sequence`` once. Each is timed as the median of ``repeats`` runs after a warm-up, on
one thread by default (on a loaded machine, small multi-threaded kernels wait on each other erratically).
The measurement is the package's (:mod:`forcevision.benchmarks.sequence_head`), as ``python -m forcevision
bench`` runs it; this script runs it alone, with the machine's record.
"""

from __future__ import annotations

import argparse
import json

import torch

from forcevision.benchmarks.machine import machine_record
from forcevision.benchmarks.sequence_head import sequence_head_speed as measure


def sequence_head_speed(
    frames: int = 1000, in_dim: int = 1792, repeats: int = 5, threads: int | None = 1
) -> dict[str, float]:
    """:func:`forcevision.benchmarks.sequence_head.sequence_head_speed` on ``threads`` torch threads
    (None: torch's default)."""
    if threads is not None:
        torch.set_num_threads(threads)
    return {**measure(frames, in_dim, repeats), "threads": torch.get_num_threads()}


def main() -> None:
    """Command line: print the timing of :func:`sequence_head_speed` and the machine as JSON."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--in-dim", type=int, default=1792)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    args = parser.parse_args()
    result = sequence_head_speed(args.frames, args.in_dim, args.repeats, args.threads or None)
    print(json.dumps({**result, "machine": machine_record()}, indent=2))
    print(f"sequence mode is {result['speedup']:.1f}x faster than per-window on {args.frames} frames")


if __name__ == "__main__":
    main()
