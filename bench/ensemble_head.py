"""What ``model.members`` costs a live stream and a training step, with 1, 3 and 5 members side by side in one
run, for two heads: change_dh_attention_tcn_lite's (attention fusion over EfficientNet-Lite0's 1280 features and
the 13-bin histogram, then the TCN) and the main job's, contact_tcn's (the 3 indentation features, concat, TCN).

    python bench/ensemble_head.py [--repeats 50] [--threads 1] [--heads change_dh_attention contact_tcn]

Stream: one 15-frame window per call, as ``StreamingPredictor`` calls the head once per frame. Train: a
forward and backward of a 32-window batch through every member's own loss. Medians of ``repeats`` timed
calls after a warm-up; the encoders are not timed (they run once per frame whatever the member count).
"""

from __future__ import annotations

import argparse
import json

import torch

from forcevision.benchmarks.machine import machine_record, median_ms
from forcevision.models.estimator import ForceEstimator

#: the heads measured: (encoders, fusion, temporal head) of the composition
HEADS = {
    "change_dh_attention": (
        {
            "rgb": {"name": "efficientnet_lite0", "pretrained": False, "input": "rgb_change"},
            "deformation": {"name": "deformation_histogram"},
        },
        {"name": "attention"},
        {"name": "tcn"},
    ),
    "contact_tcn": ({"indentation": {"name": "indentation"}}, {"name": "concat"}, {"name": "tcn"}),
}


def _cost(members: int, repeats: int, head: str = "change_dh_attention") -> dict[str, float]:
    """One member count: the stream's head call (ms, one window) and a training step (ms, batch 32)."""
    torch.manual_seed(0)
    encoders, fusion, temporal = HEADS[head]
    est = ForceEstimator(encoders, fusion, temporal, seed=0, members=members)
    window = {slot: torch.randn(1, 15, d) for slot, d in est.out_dims.items()}
    batch = {"features": {slot: torch.randn(32, 15, d) for slot, d in est.out_dims.items()}}
    heads = [p for pair in est.member_pairs() for part in pair for p in part.parameters()]
    est.eval()
    with torch.inference_mode():
        stream_ms = median_ms(lambda: est.head(window), repeats)
    est.train()

    def step() -> None:
        est.member_outputs(batch).square().mean().backward()
        for p in heads:
            p.grad = None

    return {"stream_head_ms": stream_ms, "train_step_ms": median_ms(step, max(5, repeats // 5))}


def ensemble_head_cost(
    members: tuple[int, ...] = (1, 3, 5), repeats: int = 50, head: str = "change_dh_attention"
) -> dict[str, dict[str, float]]:
    """Per member count: :func:`_cost` of ``head`` (a key of :data:`HEADS`), and its ratio to the first count's."""
    out = {str(k): _cost(k, repeats, head) for k in members}
    base = out[str(members[0])]
    for row in out.values():
        row["stream_ratio"] = row["stream_head_ms"] / base["stream_head_ms"]
        row["train_ratio"] = row["train_step_ms"] / base["train_step_ms"]
    return out


def main() -> None:
    """Command line: print :func:`ensemble_head_cost` and the machine as JSON."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    parser.add_argument("--heads", nargs="+", choices=sorted(HEADS), default=list(HEADS))
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    result = {head: ensemble_head_cost(repeats=args.repeats, head=head) for head in args.heads}
    out = {"threads": torch.get_num_threads(), "machine": machine_record(), "members": result}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
