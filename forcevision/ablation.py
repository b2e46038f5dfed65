"""Ablation tables like the paper's Table 1, from the jobs of a Hydra multirun.

``experiment=ablation_liver`` sweeps the four models × seeds; when the sweep ends, the
``ResultsTable`` Hydra callback writes ``results.md``, ``results.csv`` and ``mae_against_epoch.png``
into the sweep dir. ``python -m forcevision.ablation <sweep dir>`` rebuilds them from any sweep.
"""

from __future__ import annotations

import csv
import io
import json
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from forcevision.outputs import atomic_write_text

MODEL_ORDER = (
    "single_frame_rgb",
    "single_frame_rgb_lite",
    "rgb_tcn",
    "rgb_tcn_lite",
    "pc_tcn",
    "rpctcn",
    "rpctcn_lite",
)


def collect(sweep_dir: str | Path, split: str = "test") -> list[dict[str, Any]]:
    """One record per finished job: model (config-group choice), seed, metrics of ``split``, baselines."""
    records = []
    for metrics_path in sorted(Path(sweep_dir).glob("*/metrics.json")):
        job = metrics_path.parent
        hydra_cfg = (
            OmegaConf.load(job / ".hydra" / "hydra.yaml")
            if (job / ".hydra" / "hydra.yaml").exists()
            else None
        )
        choices = hydra_cfg.hydra.runtime.choices if hydra_cfg is not None else {}
        config = (
            OmegaConf.load(job / "config.yaml") if (job / "config.yaml").exists() else OmegaConf.create({})
        )
        overrides_path = job / ".hydra" / "overrides.yaml"
        overrides = [str(o) for o in OmegaConf.load(overrides_path)] if overrides_path.exists() else []
        metrics = json.loads(metrics_path.read_text())
        if split not in metrics:
            continue
        records.append(
            {
                "job": job.name,
                "model": str(choices.get("model", "?")),
                "temporal": str(choices.get("model/temporal", "")),
                "seed": config.get("seed"),
                "split_method": (metrics.get("split") or {}).get("method"),
                "overrides": overrides,
                "metrics": metrics[split],
                "baselines": {k: v.get(split) for k, v in metrics.get("baselines", {}).items()},
                "curves": job / "curves.csv",
            }
        )
    return records


def _mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    vals = [v for v in values if v is not None]
    if not vals:
        return None, None
    return statistics.fmean(vals), (statistics.stdev(vals) if len(vals) > 1 else 0.0)


def _variant_axes(records: Sequence[dict[str, Any]]) -> set[str]:
    """Override keys (other than model and seed) whose value differs between the sweep's jobs."""
    values: dict[str, set[str]] = {}
    for rec in records:
        for o in rec.get("overrides", []):
            key, _, value = o.partition("=")
            values.setdefault(key.lstrip("+~"), set()).add(value)
    present = [{o.partition("=")[0].lstrip("+~") for o in r.get("overrides", [])} for r in records]
    return {
        k
        for k, v in values.items()
        if k not in ("model", "seed") and (len(v) > 1 or not all(k in p for p in present))
    }


def summarise(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows of the table: per model (and per baseline) mean and std over seeds of MAE, % of max and r."""
    methods = sorted({str(r.get("split_method")) for r in records})
    axes = _variant_axes(records)

    def label(name: str, rec: dict[str, Any]) -> str:
        """One row per model and per value of every other sweep axis (e.g. a data variant, a protocol)."""
        tags = [o for o in rec.get("overrides", []) if o.split("=", 1)[0].lstrip("+~") in axes]
        if len(methods) > 1 and not any(t.startswith("data.split.method=") for t in tags):
            tags.append(f"{rec.get('split_method')} split")
        return f"{name} [{', '.join(tags)}]" if tags else name

    groups: dict[str, list[dict[str, Any]]] = {}
    for rec in records:
        groups.setdefault(label(rec["model"], rec), []).append(rec["metrics"])
    for rec in records:
        for name, block in rec["baselines"].items():
            if block:
                groups.setdefault(label(f"baseline: {name}", rec), []).append(block)
    base = [*MODEL_ORDER, *sorted({r["model"] for r in records} - set(MODEL_ORDER))]
    base += sorted({f"baseline: {n}" for r in records for n in r["baselines"]})
    variants = list(dict.fromkeys(label("", r) for r in records))  # first-seen order of the other axes
    order = [b + v for v in variants for b in base]
    order = [k for k in order if k in groups] + sorted(k for k in groups if k not in order)
    rows = []
    for name in order:
        blocks = groups[name]
        mae, mae_std = _mean_std([b.get("mae") for b in blocks])
        pom, pom_std = _mean_std([b.get("percent_of_max") for b in blocks])
        r, _ = _mean_std([b.get("pearson_r") for b in blocks])
        rows.append(
            {
                "model": name,
                "runs": len(blocks),
                "mae": mae,
                "mae_std": mae_std,
                "percent_of_max": pom,
                "percent_of_max_std": pom_std,
                "pearson_r": r,
            }
        )
    return rows


def to_markdown(rows: Sequence[dict[str, Any]], title: str = "") -> str:
    """The table as markdown (MAE in N, mean ± std over seeds)."""

    def f(x: float | None, spec: str) -> str:
        return "—" if x is None else format(x, spec)

    lines = [f"### {title}", ""] if title else []
    lines += ["| model | runs | MAE (N) | % of max | Pearson r |", "| --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['runs']} | {f(r['mae'], '.3f')} ± {f(r['mae_std'], '.3f')} | "
            f"{f(r['percent_of_max'], '.2f')} ± {f(r['percent_of_max_std'], '.2f')} | {f(r['pearson_r'], '.3f')} |"
        )
    return "\n".join(lines) + "\n"


def write_results(sweep_dir: str | Path, split: str = "test") -> dict[str, Path]:
    """results.md, results.csv and mae_against_epoch.png in ``sweep_dir``; returns their paths."""
    from forcevision import plots

    sweep_dir = Path(sweep_dir)
    records = collect(sweep_dir, split)
    rows = summarise(records)
    out = {
        "markdown": atomic_write_text(
            sweep_dir / "results.md", to_markdown(rows, f"{sweep_dir.name} ({split})")
        )
    }
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["model"], lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    out["csv"] = atomic_write_text(sweep_dir / "results.csv", buf.getvalue())
    curves: dict[str, list[tuple[int, float]]] = {}
    for rec in records:
        if rec["curves"].is_file() and (rec["seed"] in (0, None)):
            with open(rec["curves"]) as fh:
                curves[rec["model"]] = [
                    (int(r["epoch"]), float(r["test_mae"])) for r in csv.DictReader(fh) if r["test_mae"]
                ]
    if curves:
        out["figure"] = plots.save(
            plots.mae_against_epoch(curves, split), sweep_dir / "mae_against_epoch.png"
        )
    return out


try:
    from hydra.experimental.callback import Callback
except ImportError:  # pragma: no cover - hydra always ships it from 1.1
    Callback = object  # type: ignore[misc,assignment]


class ResultsTable(Callback):
    """Hydra callback: at the end of a multirun, write and print the ablation table of its jobs."""

    def __init__(self, split: str = "test") -> None:
        self.split = split

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        paths = write_results(config.hydra.sweep.dir, self.split)
        print(Path(paths["markdown"]).read_text())
        for name, path in paths.items():
            print(f"results {name}: {path}")


def main(argv: list[str] | None = None) -> int:
    """``python -m forcevision.ablation <sweep dir> [split]``."""
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print(__doc__)
        return 2
    paths = write_results(args[0], args[1] if len(args) > 1 else "test")
    print(Path(paths["markdown"]).read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
