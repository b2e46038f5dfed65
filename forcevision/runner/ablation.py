"""Ablation tables like the paper's Table 1, from the jobs of a Hydra multirun.

The ``ResultsTable`` Hydra callback (``conf/hydra/default.yaml``) writes ``results.md``, ``results.csv`` and
``mae_against_epoch.png`` into the sweep dir when a multirun ends; :func:`tabulate` rebuilds them from any
finished sweep. Running the ablation's multirun is :mod:`forcevision.runner.ablation_sweep`.
"""

from __future__ import annotations

import csv
import io
import json
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from forcevision.evaluation.paper_ordering import (
    MissingModels,
    check_ordering,
    ordering_markdown,
    roles_from_config,
)
from forcevision.runner.report import curve_points
from forcevision.utils.outputs import atomic_write_text

__all__ = [
    "MODEL_ORDER",
    "ResultsTable",
    "collect",
    "summarise",
    "sweep_ordering",
    "tabulate",
    "to_markdown",
    "write_results",
]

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
                "intervals": _interval_block(metrics.get("intervals"), split),
                "baselines": {k: v.get(split) for k, v in metrics.get("baselines", {}).items()},
                "curves": job / "curves.csv",
            }
        )
    return records


def _interval_block(intervals: Mapping[str, Any] | None, split: str) -> dict[str, float] | None:
    """A job's calibrated-interval result on ``split``: nominal coverage, coverage reached, mean width (N)."""
    block = (intervals or {}).get(split) or {}
    if block.get("coverage") is None:
        return None
    return {
        "nominal": intervals.get("coverage"),
        "coverage": block["coverage"],
        "width": block.get("mean_width"),
    }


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
    intervals: dict[str, list[dict[str, float]]] = {}
    for rec in records:
        key = label(rec["model"], rec)
        groups.setdefault(key, []).append(rec["metrics"])
        if rec.get("intervals"):
            intervals.setdefault(key, []).append(rec["intervals"])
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
        bands = intervals.get(name, [])
        coverage, coverage_std = _mean_std([b["coverage"] for b in bands])
        nominal = sorted({b["nominal"] for b in bands if b.get("nominal") is not None})
        rows.append(
            {
                "model": name,
                "runs": len(blocks),
                "mae": mae,
                "mae_std": mae_std,
                "percent_of_max": pom,
                "percent_of_max_std": pom_std,
                "pearson_r": r,
                # the calibrated interval (metrics.json: intervals) over the runs that have one
                "interval_nominal": nominal[0] if len(nominal) == 1 else None,
                "interval_coverage": coverage,
                "interval_coverage_std": coverage_std,
                "interval_width": _mean_std([b.get("width") for b in bands])[0],
            }
        )
    return rows


def to_markdown(rows: Sequence[dict[str, Any]], title: str = "") -> str:
    """The table as markdown (MAE in N, mean ± std over seeds)."""

    def f(x: float | None, spec: str) -> str:
        return "—" if x is None else format(x, spec)

    with_intervals = any(r.get("interval_coverage") is not None for r in rows)
    nominals = {r.get("interval_nominal") for r in rows if r.get("interval_coverage") is not None}
    nominal = f" ({next(iter(nominals)):.0%} nominal)" if len(nominals) == 1 and None not in nominals else ""
    head, rule = "| model | runs | MAE (N) | % of max | Pearson r |", "| --- | --- | --- | --- | --- |"
    if with_intervals:  # the intervals' coverage is quoted beside the error it bounds
        head += f" interval coverage{nominal} | interval width (N) |"
        rule += " --- | --- |"
    lines = [f"### {title}", ""] if title else []
    lines += [head, rule]
    for r in rows:
        line = (
            f"| {r['model']} | {r['runs']} | {f(r['mae'], '.3f')} ± {f(r['mae_std'], '.3f')} | "
            f"{f(r['percent_of_max'], '.2f')} ± {f(r['percent_of_max_std'], '.2f')} | {f(r['pearson_r'], '.3f')} |"
        )
        if with_intervals:
            covered = r.get("interval_coverage")
            line += (
                " — | — |"
                if covered is None
                else f" {covered:.3f} ± {f(r.get('interval_coverage_std'), '.3f')} | {f(r.get('interval_width'), '.1f')} |"
            )
        lines.append(line)
    return "\n".join(lines) + "\n"


def write_results(
    sweep_dir: str | Path, split: str = "test", ordering: Mapping[str, Any] | None = None
) -> dict[str, Path]:
    """results.md, results.csv and mae_against_epoch.png in ``sweep_dir``; returns their paths.

    With ``ordering`` (:func:`forcevision.evaluation.paper_ordering.roles_from_config`) and ``split=test``, results.md
    gains the paper's-ordering check and ``ordering.json`` holds it.
    """
    from forcevision.evaluation import plots

    sweep_dir = Path(sweep_dir)
    records = collect(sweep_dir, split)
    rows = summarise(records)
    markdown = to_markdown(rows, f"{sweep_dir.name} ({split})")
    roles = roles_from_config(ordering)
    check = None
    if roles is not None and split == "test":
        try:
            check = check_ordering(roles, rows, summarise(collect(sweep_dir, "val")))
            markdown += "\n" + ordering_markdown(check)
        except MissingModels as missing:  # a sweep over a subset of the models: no check, and say why
            markdown += f"\nThe paper's ordering is not checked: {missing}.\n"
    out = {"markdown": atomic_write_text(sweep_dir / "results.md", markdown)}
    if check is not None:
        out["ordering"] = atomic_write_text(sweep_dir / "ordering.json", json.dumps(check, indent=2) + "\n")
    else:  # no stale check from an earlier build of the same sweep
        (sweep_dir / "ordering.json").unlink(missing_ok=True)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["model"], lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    out["csv"] = atomic_write_text(sweep_dir / "results.csv", buf.getvalue())
    curves = {
        rec["model"]: curve_points(rec["curves"].parent, f"{split}_mae")
        for rec in records
        if rec["seed"] in (0, None)
    }
    curves = {model: points for model, points in curves.items() if points}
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

    def __init__(self, split: str = "test", ordering: Mapping[str, Any] | None = None) -> None:
        self.split = split
        self.ordering = ordering

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        paths = write_results(config.hydra.sweep.dir, self.split, self.ordering)
        print(Path(paths["markdown"]).read_text())
        for name, path in paths.items():
            print(f"results {name}: {path}")


def sweep_ordering(sweep_dir: Path) -> Mapping[str, Any] | None:
    """The ordering roles the sweep ran with (its ``multirun.yaml``), or ``None``."""
    saved = sweep_dir / "multirun.yaml"
    if not saved.exists():
        return None
    table = OmegaConf.select(OmegaConf.load(saved), "hydra.callbacks.results_table.ordering")
    return None if table is None else OmegaConf.to_container(table)


def tabulate(sweep_dir: str | Path, split: str = "test") -> dict[str, Path]:
    """Rebuild and print the tables of a finished sweep; a clear error naming ``sweep_dir`` if it has no jobs."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"sweep_dir: '{sweep_dir}' is not a folder")
    if not collect(sweep_dir, split):
        raise ValueError(
            f"sweep_dir: no finished job with '{split}' metrics (*/metrics.json) in '{sweep_dir}'"
        )
    paths = write_results(sweep_dir, split, sweep_ordering(sweep_dir))
    print(Path(paths["markdown"]).read_text())
    for name, path in paths.items():
        print(f"results {name}: {path}")
    return paths
