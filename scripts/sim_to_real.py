"""Sim-to-real on a recording: pretrained on the synthetic benchmark only, fine-tuned from it, from scratch.

Issue 28, step 2. One composition, three arms, the same seeds, the recording's blocked split:

- ``pretrained``: trained on the synthetic liver (``python -m forcevision experiment=E seed=S``; the benchmark
  renders the reference code's Kinect-style intrinsics and 151 px depth crop, as the real sample has) and
  evaluated on the recording as it is (``python -m forcevision eval ckpt_path=…``: its standardisers and
  target scaling are the synthetic ones);
- ``fine-tuned``: trained on the recording starting from that checkpoint (``init_from=…``, every part
  trainable; standardisers and target scaling from the recording's training frames);
- ``scratch``: trained on the recording from the usual initialisation.

    python scripts/sim_to_real.py --out DIR [--seeds 0 1 2 3 4 5] [--root ../shared/data/gao2018-liver-1-1] \
        [--pretrain data.synthetic.force_scale=0.35 ...]

``--pretrain`` overrides go to the pretraining runs only (e.g. a synthetic force range like the recording's).

Prints each arm's test MAE per seed, mean ± std, the median baseline and Pearson r as a markdown table and
JSON; every run's folder stays under DIR (``pre/``, ``pretrained/``, ``finetuned/``, ``scratch/``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
MODEL = ["experiment=change_dh_tcn_lite_liver", "model=change_dh_attention_tcn_lite", "encoder_seed=0"]
COMMON = ["quiet=true"]


def _run(args: list[str]) -> None:
    local = [] if args[0] == "eval" else ["logger=none"]  # eval has no logger option
    subprocess.run([sys.executable, "-m", "forcevision", *args, *COMMON, *local], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL)  # fmt: skip


def _metrics(run: Path) -> dict[str, Any]:
    return json.loads((run / "metrics.json").read_text())


def arms(
    out: Path, seeds: list[int], root: str, pretrain: list[str] | None = None
) -> dict[str, list[dict[str, Any]]]:
    """Run (or reuse, where a run's metrics.json exists) every arm for every seed; their test metrics.
    ``pretrain``: extra overrides of the pretraining runs."""
    real = ["data=gao2018", f"data.root={root}"]
    result: dict[str, list[dict[str, Any]]] = {"pretrained": [], "fine-tuned": [], "scratch": []}
    for seed in seeds:
        pre = out / "pre" / str(seed)
        if not (pre / "metrics.json").is_file():
            _run([*MODEL, *(pretrain or []), f"seed={seed}", f"hydra.run.dir={pre}"])
        ckpt, synthetic_mae = pre / "checkpoints" / "best.ckpt", _metrics(pre)["test"]["mae"]
        runs = {
            "pretrained": (["eval", f"ckpt_path={ckpt}", *real], out / "pretrained" / str(seed)),
            "fine-tuned": (
                [*MODEL, *real, f"seed={seed}", f"init_from={ckpt}"],
                out / "finetuned" / str(seed),
            ),
            "scratch": ([*MODEL, *real, f"seed={seed}"], out / "scratch" / str(seed)),
        }
        for arm, (args, run) in runs.items():
            if not (run / "metrics.json").is_file():
                _run([*args, f"hydra.run.dir={run}"])
            metrics = _metrics(run)
            result[arm].append(
                {
                    "seed": seed,
                    "test_mae": metrics["test"]["mae"],
                    "pearson_r": metrics["test"]["pearson_r"],
                    "median_baseline": (metrics.get("baselines", {}).get("median") or {})
                    .get("test", {})
                    .get("mae"),
                    "synthetic_test_mae": synthetic_mae,
                }
            )
        print(
            json.dumps({"seed": seed, **{a: r[-1]["test_mae"] for a, r in result.items()}}), file=sys.stderr
        )
    return result


def table(result: dict[str, list[dict[str, Any]]]) -> str:
    """The arms side by side: per-seed test MAE, mean ± std, × the median baseline, r."""
    lines = ["| arm | test MAE per seed (N) | mean ± std | × median | r |", "| --- | --- | --- | --- | --- |"]
    for arm, rows in result.items():
        mae = [r["test_mae"] for r in rows]
        medians = [r["median_baseline"] for r in rows if r["median_baseline"]]
        ratio = statistics.mean(mae) / statistics.mean(medians) if medians else float("nan")
        r = [r["pearson_r"] for r in rows]
        std = statistics.stdev(mae) if len(mae) > 1 else 0.0
        lines.append(
            f"| {arm} | {' / '.join(f'{m:.3f}' for m in mae)} | {statistics.mean(mae):.3f} ± {std:.3f} | "
            f"{ratio:.2f} | {min(r):.2f}–{max(r):.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the three arms over the seeds and print the table and the rows."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    parser.add_argument("--root", default=str(ROOT.parent / "shared" / "data" / "gao2018-liver-1-1"))
    parser.add_argument("--pretrain", nargs="*", default=[], help="overrides of the pretraining runs only")
    args = parser.parse_args(argv)
    result = arms(args.out.resolve(), args.seeds, args.root, args.pretrain)
    print(table(result))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
