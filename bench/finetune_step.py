"""Fine-tuning step vs forward pass, frames/s, with glibc's default allocator settings and with
``forcevision.utils.runtime.keep_freed_memory`` (freed activations kept in the heap), side by side in one run.

Each (encoder, allocator) pair runs in its own subprocess (mallopt is process-wide), one after another:
    python bench/finetune_step.py [--steps 6] [--threads 2]
Prints per pair: forward frames/s (eval, no grad), train-step frames/s (forward + backward + Adam) and minor
page faults per train step; then the ratios keep/default.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

CASES = {
    # name: (encoder config, modality shape per frame, batch size)
    "pointnet": ({"name": "pointnet"}, ("points", (2048, 3)), 16),
    "depth_cnn_deformation": (
        {"name": "depth_cnn", "input": "deformation", "pool": "max", "out_dim": 64, "width": 16},
        ("deformation", (2, 151, 151)),
        16,
    ),
    "efficientnet_lite0@128": ({"name": "efficientnet_lite0", "freeze": False}, ("rgb", (3, 128, 128)), 16),
}


def child(case: str, keep: bool, steps: int, threads: int) -> dict:
    """Time one case in this process."""
    os.environ["FORCEVISION_OFFLINE"] = "1"
    import torch

    from forcevision.benchmarks.machine import elapsed_s, machine_record
    from forcevision.registry import ENCODERS, discovery
    from forcevision.utils.runtime import keep_freed_memory, page_faults

    torch.set_num_threads(threads)
    applied = keep_freed_memory(keep) if keep else False
    discovery.discover()
    cfg, (key, shape), batch = CASES[case]
    torch.manual_seed(0)
    enc = ENCODERS.build(cfg, config_key="bench")
    enc.requires_grad_(True)
    head = torch.nn.Linear(enc.out_dim, 1)
    params = [p for p in [*enc.parameters(), *head.parameters()] if p.requires_grad]
    opt = torch.optim.Adam(params, 1e-4)
    if key == "rgb":
        x = torch.randint(0, 256, (batch, *shape), dtype=torch.uint8)
    else:
        x = torch.randn(batch, *shape)
        if key == "deformation":
            x[:, 1] = 1.0
    y = torch.randn(batch)

    def train_step() -> None:
        loss = torch.nn.functional.mse_loss(head(enc(x)).squeeze(-1), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    enc.eval()
    with torch.no_grad():
        fwd = [elapsed_s(lambda: enc(x)) for _ in range(steps + 1)][1:]  # the first call warms up
    enc.train()
    step, faults = [], []
    for i in range(steps + 1):
        f0 = page_faults()
        seconds = elapsed_s(train_step)
        if i:
            step.append(seconds)
            faults.append(page_faults() - f0)
    return {
        "case": case,
        "keep_freed_memory": applied,
        "batch": batch,
        "forward_fps": batch / statistics.median(fwd),
        "step_fps": batch / statistics.median(step),
        "faults_per_step": statistics.median(faults),
        "machine": machine_record(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    ap.add_argument("--child", nargs=2, metavar=("CASE", "KEEP"))
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0], args.child[1] == "1", args.steps, args.threads)))
        return
    rows = {}
    for case in args.cases:
        for keep in (False, True):
            out = subprocess.run(
                [
                    sys.executable,
                    __file__,
                    "--child",
                    case,
                    "1" if keep else "0",
                    "--steps",
                    str(args.steps),
                    "--threads",
                    str(args.threads),
                ],
                capture_output=True,
                text=True,
                check=True,
                env={**os.environ, "FORCEVISION_KEEP_FREED_MEMORY": "1"},
            )
            rows[(case, keep)] = json.loads(out.stdout.strip().splitlines()[-1])
    from forcevision.benchmarks.machine import machine_line

    print(machine_line(next(iter(rows.values()))["machine"]))
    print(
        f"{'encoder':28s} {'allocator':9s} {'batch':>5s} {'forward f/s':>12s} {'step f/s':>9s} {'faults/step':>12s}"
    )
    for (case, keep), r in rows.items():
        print(
            f"{case:28s} {'keep' if keep else 'default':9s} {r['batch']:5d} {r['forward_fps']:12.1f} "
            f"{r['step_fps']:9.1f} {r['faults_per_step']:12.0f}"
        )
    print("\nratios (keep / default): step frames/s, page faults per step; step / forward frames/s (keep)")
    for case in args.cases:
        d, k = rows[(case, False)], rows[(case, True)]
        print(
            f"{case:28s} step ×{k['step_fps'] / d['step_fps']:.2f}  faults ×"
            f"{k['faults_per_step'] / max(d['faults_per_step'], 1):.3f}  step/forward {k['step_fps'] / k['forward_fps']:.2f}"
        )


if __name__ == "__main__":
    main()
