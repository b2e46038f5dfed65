"""A learning curve on a recording: test MAE against the number of training presses (issue 28, step 5).

A lab asks how much to record for a target error. Train the same composition on fewer and fewer of the
training block's presses (``data.split.train_presses=N``: the last N before val, the rest of the block
dropped; val, test and the gaps unchanged), several seeds each, then read the sweep back::

    python -m forcevision -m experiment=change_dh_tcn_lite_liver model=change_dh_attention_tcn_lite \\
        data=gao2018 data.root=../shared/data/gao2018-liver-1-1 encoder_seed=0 \\
        data.split.train_presses=1,2,3,4,5 seed=0,1,2 hydra.sweep.dir=DIR
    python scripts/learning_curve.py DIR [--figure docs/figures/learning_curve_real.png]

Prints a markdown table (presses, runs, training frames, test MAE mean ± std, the median baseline's test
MAE, whose median is that of the run's own training frames, the ratio to it, Pearson r) and, with ``--figure``, draws MAE against presses with the seeds' spread and the median
baseline. A job without ``data.split.train_presses`` counts as every press of the block ("all").
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from pathlib import Path
from typing import Any

from forcevision.runner.ablation import collect
from forcevision.utils.outputs import sibling_tempfile

KEY = "data.split.train_presses"


def presses_of(overrides: list[str]) -> int | None:
    """The ``data.split.train_presses`` a job was run with (None: not given, every press)."""
    for item in overrides:
        key, _, value = item.lstrip("+~").partition("=")
        if key == KEY and value not in ("null", "None", ""):
            return int(value)
    return None


def curve(sweep: Path) -> list[dict[str, Any]]:
    """Per number of presses (ascending, "all" last): runs, test MAE mean/std, median baseline, r."""
    groups: dict[int | None, list[dict[str, Any]]] = {}
    for record in collect(sweep, "test"):
        groups.setdefault(presses_of(record["overrides"]), []).append(record)
    if not groups:
        raise SystemExit(f"{sweep}: no finished job (no */metrics.json with a test split)")
    rows = []
    for presses in sorted(groups, key=lambda p: (p is None, p or 0)):
        runs = groups[presses]
        mae = [float(r["metrics"]["mae"]) for r in runs]
        median = [float(r["baselines"]["median"]["mae"]) for r in runs if r["baselines"].get("median")]
        frames = [_train_frames(sweep / r["job"]) for r in runs]
        rows.append(
            {
                "presses": "all" if presses is None else presses,
                "runs": len(runs),
                "seeds": sorted(int(r["seed"]) for r in runs if r["seed"] is not None),
                "test_mae": mae,
                "mean": statistics.mean(mae),
                "std": statistics.stdev(mae) if len(mae) > 1 else 0.0,
                "median_baseline": statistics.mean(median) if median else None,
                "pearson_r": statistics.mean(float(r["metrics"]["pearson_r"]) for r in runs),
                "train_frames": frames[0] if len(set(frames)) == 1 else frames,
            }
        )
    return rows


def _train_frames(job: Path) -> int | None:
    """The job's number of training target frames (metrics.json's ``split.train``), None where absent."""
    metrics = json.loads((job / "metrics.json").read_text())
    return (metrics.get("split") or {}).get("train")


def table(rows: list[dict[str, Any]]) -> str:
    """The curve as a markdown table."""
    out = [
        "| training presses | runs | training frames | test MAE (N) | median baseline (N) | × median | r |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        ratio = row["mean"] / row["median_baseline"] if row["median_baseline"] else float("nan")
        out.append(
            f"| {row['presses']} | {row['runs']} | {row['train_frames']} | {row['mean']:.3f} ± {row['std']:.3f} "
            f"| {'—' if row['median_baseline'] is None else format(row['median_baseline'], '.3f')} "
            f"| {ratio:.2f} | {row['pearson_r']:.2f} |"
        )
    return "\n".join(out)


def figure(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """MAE against presses: each seed's point, the mean ± std, and the median baseline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    numbered = [r for r in rows if r["presses"] != "all"]
    if not numbered:
        raise SystemExit("no job with data.split.train_presses: nothing to draw against")
    x = [int(r["presses"]) for r in numbered]
    fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=120)
    for xi, row in zip(x, numbered, strict=True):
        ax.scatter([xi] * len(row["test_mae"]), row["test_mae"], s=12, color="0.6", zorder=2)
    ax.errorbar(x, [r["mean"] for r in numbered], yerr=[r["std"] for r in numbered], marker="o", capsize=3,
                color="C0", label="test MAE, mean ± std over seeds", zorder=3)  # fmt: skip
    medians = [r["median_baseline"] for r in numbered if r["median_baseline"] is not None]
    if medians:
        ax.axhline(statistics.mean(medians), color="C3", linestyle="--", label="median baseline")
    ax.set_xlabel("training presses")
    ax.set_ylabel("test MAE (N)")
    ax.set_xticks(x)
    ax.set_ylim(bottom=0)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = sibling_tempfile(path, ".png")  # written whole, then renamed over the old figure
    os.close(fd)
    try:
        fig.savefig(tmp, format="png")
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        Path(tmp).unlink(missing_ok=True)


def main(argv: list[str] | None = None) -> int:
    """Read a sweep folder, print the table (and the rows as JSON on request), draw the figure if asked."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path, help="the multirun folder (hydra.sweep.dir)")
    parser.add_argument("--figure", type=Path, help="PNG to draw the curve into")
    parser.add_argument("--title", default="learning curve", help="the figure's title")
    parser.add_argument("--json", action="store_true", help="also print the rows as JSON")
    args = parser.parse_args(argv)
    rows = curve(args.sweep)
    print(table(rows))
    if args.json:
        print(json.dumps(rows, indent=2))
    if args.figure:
        figure(rows, args.figure, args.title)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
