"""Ablation tables like the paper's Table 1, from the jobs of a Hydra multirun.

``python -m forcevision ablation sweep=ablation_liver`` runs the multirun of ``forcevision.cli.train``
that the experiment declares (the four models × seeds) with one ``data.margin`` for every job: the
largest lookbehind or lookahead of the heads it trains (:func:`common_margin`), so a single-frame and a
15-frame head are scored on the same target frames. When the sweep ends, the ``ResultsTable`` Hydra
callback writes ``results.md``, ``results.csv`` and ``mae_against_epoch.png`` into the sweep dir;
``python -m forcevision ablation sweep_dir=<dir>`` rebuilds them from any finished sweep. The command
line is a Hydra app on ``conf/ablation.yaml``; overrides after ``--`` go to every training job.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import shlex
import statistics
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from forcevision.config.app import quoted, run_app
from forcevision.utils.outputs import atomic_write_text
from forcevision.evaluation.paper_ordering import MissingModels, check_ordering, ordering_markdown, roles_from_config
from forcevision.runner.report import curve_points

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


#: the config key of the edge frames no job scores (forcevision.lit.datamodule)
MARGIN_KEY = "data.margin"
#: separates the ablation's own options from the overrides passed to every training job
TRAIN_SEPARATOR = "--"


@contextmanager
def _train_configs() -> Iterator[None]:
    """Hydra's compose API on forcevision's config tree: the running app's, or one opened for the call."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from forcevision.utils.paths import config_dir

    if GlobalHydra.instance().is_initialized():
        yield
        return
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        yield


def job_overrides(experiment: str, overrides: Sequence[str] = ()) -> list[list[str]]:
    """The overrides of every job of the experiment's multirun, split as Hydra's basic sweeper does.

    The sweep is the experiment's ``hydra.sweeper.params`` followed by ``overrides`` (a later value of
    the same key replaces an earlier one).
    """
    from hydra import compose
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    given = [f"experiment={experiment}", *overrides]
    fixed = [o.input_line for o in parser.parse_overrides(given) if not o.is_sweep_override()]
    with _train_configs():
        base = compose(config_name="train", overrides=fixed, return_hydra_config=True)
    params = base.hydra.sweeper.get("params") or {}
    lines = [f"{k}={v}" for k, v in params.items()] + given
    choices: dict[str, list[str]] = {}
    for o in parser.parse_overrides(lines):
        key = o.get_key_element()
        choices[key] = (
            [f"{key}={v}" for v in o.sweep_string_iterator()] if o.is_sweep_override() else [o.input_line]
        )
    return [list(job) for job in itertools.product(*choices.values())]


def head_margin(temporal: Mapping[str, Any]) -> int:
    """How far a temporal head's window reaches from its target frame: max(lookbehind, lookahead).

    Built from its ``model.temporal`` config alone (no encoders): its receptive field is declared there.
    """
    from forcevision.registry import TEMPORAL_HEADS

    head = TEMPORAL_HEADS.build(dict(temporal), config_key="model.temporal", in_dim=8)
    return max(int(head.lookbehind), int(head.lookahead))


def common_margin(experiment: str, overrides: Sequence[str] = ()) -> int:
    """The ``data.margin`` that scores every job of the multirun on the same target frames.

    The largest lookbehind or lookahead over the temporal heads of the compositions it runs (each job's
    config composed with Hydra's compose API), e.g. 7 when a 15-frame centred TCN is among them.
    """
    from hydra import compose

    from forcevision.config.components import prepare_composition

    prepare_composition(overrides)
    heads: dict[str, dict[str, Any]] = {}
    with _train_configs():
        for job in job_overrides(experiment, overrides):
            temporal = OmegaConf.to_container(
                compose(config_name="train", overrides=job).model.temporal, resolve=True
            )
            heads[json.dumps(temporal, sort_keys=True, default=str)] = temporal
    return max(head_margin(t) for t in heads.values())


def _sets_margin(overrides: Sequence[str]) -> bool:
    """Whether the training overrides set ``data.margin`` themselves."""
    return any(o.split("=", 1)[0].lstrip("+~") == MARGIN_KEY for o in overrides)


def _margin(cfg: DictConfig, train_overrides: Sequence[str]) -> int | None:
    """The margin to pass: None when the training overrides set one, else ``margin`` or the computed one."""
    if _sets_margin(train_overrides):
        return None
    if cfg.margin is not None:
        return int(cfg.margin)
    return common_margin(str(cfg.sweep), train_overrides)


def train_command(
    experiment: str, sweep_dir: str | Path, margin: int | None, split: str, overrides: Sequence[str] = ()
) -> list[str]:
    """The ``forcevision.cli.train`` multirun of the ablation: one margin, the sweep dir, the results table."""
    table = "hydra.callbacks.results_table"
    return [
        sys.executable,
        "-m",
        "forcevision.cli.train",
        "--multirun",
        f"experiment={experiment}",
        *([] if margin is None else [f"++{MARGIN_KEY}={margin}"]),
        f"hydra.sweep.dir={quoted(str(sweep_dir))}",
        f"++{table}.split={split}",
        # the paper's Fig. 5C/D: the reported split's MAE against epoch (val is always kept; test opt-in)
        *([f"++callbacks.learning_curves.score_splits=[{split}]"] if split != "val" else []),
        *overrides,
    ]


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


def run(cfg: DictConfig, train_overrides: Sequence[str] = ()) -> int:
    """Hydra task: run the experiment's multirun with a common margin, or rebuild a sweep's tables."""
    from hydra.core.hydra_config import HydraConfig

    if cfg.sweep is None:
        if cfg.sweep_dir is None:
            raise ValueError(
                "sweep: give sweep=<experiment> to run its multirun, or sweep_dir=<dir> to rebuild the "
                "tables of a finished sweep"
            )
        tabulate(cfg.sweep_dir, str(cfg.split))
        return 0
    sweep_dir = cfg.sweep_dir or HydraConfig.get().runtime.output_dir
    margin = _margin(cfg, train_overrides)
    cmd = train_command(str(cfg.sweep), sweep_dir, margin, str(cfg.split), train_overrides)
    told = "as the training overrides set it" if margin is None else str(margin)
    print(f"ablation: {MARGIN_KEY}={told} for every job; sweep dir {sweep_dir}")
    if cfg.dry_run:
        print(shlex.join(cmd))
        return 0
    return subprocess.run(cmd, check=False).returncode


def split_argv(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """The ablation's own overrides, and those after ``--`` that go to every training job."""
    args = list(argv)
    if TRAIN_SEPARATOR not in args:
        return args, []
    at = args.index(TRAIN_SEPARATOR)
    return args[:at], args[at + 1 :]


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/ablation.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    own, train = split_argv(sys.argv[1:] if argv is None else argv)
    return run_app("ablation", lambda cfg: run(cfg, train), own)


if __name__ == "__main__":
    sys.exit(main())
