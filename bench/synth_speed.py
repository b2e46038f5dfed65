"""Synthetic benchmark generation speed at the paper's sizes (224 RGB, 151 depth), one recording per preset.

Run single-threaded: ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python bench/synth_speed.py --frames 300``.
"""

from __future__ import annotations

import argparse
from functools import partial

import cv2

from forcevision.benchmarks.machine import elapsed_s, machine_line
from forcevision.synth.generate import generate_recordings


def main() -> None:
    """Print frames/s of generate_recordings per preset and tool count (best of ``--repeat``)."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    generate_recordings(n_recordings=1, frames=8)  # warm up imports and caches
    print(machine_line())
    for preset in ("liver", "phantom"):
        for n_tools in (1, 2):
            generate = partial(
                generate_recordings, preset, n_recordings=1, frames=args.frames, n_tools=n_tools
            )
            best = min(elapsed_s(partial(generate, seed=rep)) for rep in range(args.repeat))
            print(
                f"{preset:8s} n_tools={n_tools}: {args.frames / best:6.0f} frames/s (224x224 RGB + 151x151 depth)"
            )


if __name__ == "__main__":
    main()
