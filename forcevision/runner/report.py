"""Reporting a run: vision-free baselines, prediction rows, figures, the summary table and the output files.

Training and evaluation both end here, so a metrics.json, a predictions.csv and the figures look the same
whichever entry point wrote them. The learning-curve file (``curves.csv``) schema is owned here too.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from torch import Tensor

from forcevision.data.splits import CALIBRATION_SPLIT
from forcevision.evaluation.baselines import median_predictions, nearest_frame_predictions
from forcevision.evaluation.metrics import evaluate_arrays
from forcevision.evaluation.vector_metrics import vector_report
from forcevision.lit.datamodule import ForceDataModule
from forcevision.utils.cpu import machine_line
from forcevision.utils.outputs import write_metrics, write_predictions

__all__ = [
    "CURVES_FILE",
    "RESULT_COLUMNS",
    "baselines",
    "curve_points",
    "finish_loggers",
    "log_results",
    "prediction_rows",
    "print_summary",
    "results_markdown",
    "results_rows",
    "write_figures",
    "write_outputs",
]

#: per-epoch learning curves in the run dir: columns ``epoch, train_mae, val_mae`` (+ ``test_mae`` opt-in)
CURVES_FILE = "curves.csv"
#: the results table (summary, loggers): per evaluated split the model, then each vision-free baseline;
#: ``mae_vs_median`` = MAE ÷ the median baseline's MAE on that split (below 1: the model beats it)
RESULT_COLUMNS = ("split", "predictor", "mae", "rmse", "percent_of_max", "pearson_r", "n", "mae_vs_median")
#: the results' numbers sent to loggers as scalars, ``results/<split>/<predictor>/<key>``
_RESULT_SCALARS = ("mae", "rmse", "percent_of_max", "pearson_r", "mae_vs_median")
_SPLITS = ("val", CALIBRATION_SPLIT, "test", "all")
_RATIO_NOTE = "÷ median: MAE over the median baseline's MAE (below 1 beats it)"


def prediction_rows(
    predictions: Mapping[str, Sequence[Mapping[str, Tensor]]], recording_names: Sequence[str]
) -> list[dict[str, Any]]:
    """One row per evaluated window (split, recording, frame, t, reference, prediction; the x and y forces of a
    3-axis model; what an uncertainty head gave; an ensemble's member spread), in split order."""
    rows = []
    for split, chunks in predictions.items():
        for chunk in chunks:
            extra = {
                k: chunk[k].tolist() for k in ("scale", "lower_raw", "upper_raw", "member_std") if k in chunk
            }
            for key in ("reference", "prediction"):  # model.target=xyz: the x and y forces too
                if f"{key}_xy" in chunk:
                    xy = chunk[f"{key}_xy"].reshape(-1, 2)
                    extra[f"{key}_x"], extra[f"{key}_y"] = xy[:, 0].tolist(), xy[:, 1].tolist()
            for i, (rec, frame, t, ref, pred) in enumerate(
                zip(
                    chunk["recording"].tolist(),
                    chunk["frame"].tolist(),
                    chunk["t"].tolist(),
                    chunk["reference"].tolist(),
                    chunk["prediction"].tolist(),
                    strict=True,
                )
            ):
                rows.append(
                    {
                        "split": split,
                        "recording": recording_names[rec],
                        "frame": frame,
                        "t": t,
                        "reference": f"{ref:.6f}",
                        "prediction": f"{pred:.6f}",
                        **{k: f"{v[i]:.6f}" for k, v in extra.items()},
                    }
                )
    return rows


def baselines(
    dm: ForceDataModule,
    max_abs_force: float,
    bin_width: float,
    train_median: float | None = None,
    angle_above_n: float = 10.0,
) -> dict[str, dict[str, Any]]:
    """The vision-free baselines on the evaluated splits, scored like the model (same divisor and bins).

    Without training frames in ``dm`` (evaluation from a checkpoint), ``median`` uses the training
    median stored in the checkpoint and ``nearest_frame`` is not defined. With the x and y forces
    (``dm.tangential``, model.target=xyz) and training frames, each baseline also predicts the vector (the
    per-axis training medians; the nearest training frame's x, y, z) and gets the model's ``xyz`` report.
    """
    train_forces = dm.targets("train")
    has_train = len(train_forces) > 0
    if not has_train and train_median is None:
        return {}
    out: dict[str, dict[str, Any]] = {"median": {}, "nearest_frame": {}} if has_train else {"median": {}}
    for split in dm.eval_splits:
        ref = dm.targets(split)
        med = (
            median_predictions(train_forces, len(ref))
            if has_train
            else np.full(len(ref), train_median, np.float32)
        )
        out["median"][split] = evaluate_arrays(ref, med, max_abs_force, bin_width)
        if has_train:
            near = nearest_frame_predictions(
                dm.recordings, dm.splits["train"], dm.splits[split], float(med[0])
            )
            out["nearest_frame"][split] = evaluate_arrays(ref, near, max_abs_force, bin_width)
        if has_train and getattr(dm, "tangential", False):
            _vector_baselines(dm, split, ref, med, near, out, angle_above_n)
    return out


def _vector_baselines(
    dm: ForceDataModule,
    split: str,
    ref: np.ndarray,
    med: np.ndarray,
    near: np.ndarray,
    out: dict[str, dict[str, Any]],
    angle_above_n: float,
) -> None:
    """Add the 3-axis report of the median and nearest-frame baselines to ``out[<baseline>][split]``."""
    train_xy, ref_xy = dm.tangential_targets("train"), dm.tangential_targets(split)
    reference = np.column_stack([ref_xy, ref])
    median_xy = np.broadcast_to(np.median(train_xy, axis=0), ref_xy.shape)
    out["median"][split]["xyz"] = vector_report(reference, np.column_stack([median_xy, med]), angle_above_n)
    xy = [
        nearest_frame_predictions(
            dm.recordings,
            dm.splits["train"],
            dm.splits[split],
            0.0,
            [r.force[:, axis] for r in dm.recordings],
        )
        for axis in (0, 1)
    ]
    out["nearest_frame"][split]["xyz"] = vector_report(reference, np.column_stack([*xy, near]), angle_above_n)


def curve_points(out_dir: Path, column: str) -> list[tuple[int, float]]:
    """(epoch, value) pairs of one column of the run's learning curves (empty without the file/column)."""
    path = Path(out_dir) / CURVES_FILE
    if not path.is_file():
        return []
    with open(path) as fh:
        return [(int(r["epoch"]), float(r[column])) for r in csv.DictReader(fh) if r.get(column)]


def write_figures(
    out_dir: Path, metrics: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], loggers: Sequence[Any] = ()
) -> dict[str, Path]:
    """The paper's figures for this run in ``<out_dir>/figures``, also sent with the results table to the
    loggers that show them (TensorBoard, wandb; see :func:`log_results`)."""
    from forcevision.evaluation import plots

    split = "test" if "test" in metrics else next((s for s in ("all", "val") if s in metrics), None)
    if split is None or not rows:
        return {}
    figs = {
        "force_over_time": plots.force_over_time(rows, split),
        "correlation": plots.correlation(rows, split, metrics[split].get("pearson_r")),
        "per_bin_error": plots.per_bin_error(metrics[split]["per_bin"], title=f"{split} split"),
    }
    alarm = (metrics.get("alarm") or {}).get(split)
    if alarm:
        figs["alarms"] = plots.alarm_timeline(rows, split, float(alarm["threshold_n"]))
    curves = {name: curve_points(out_dir, f"{name}_mae") for name in ("train", "val", "test")}
    curves = {name: points for name, points in curves.items() if points}
    if curves:
        figs["mae_against_epoch"] = plots.mae_against_epoch(curves, split=" / ".join(curves))
    log_results(loggers, metrics, figs)
    return {
        f"figure {name}": plots.save(fig, out_dir / "figures" / f"{name}.png") for name, fig in figs.items()
    }


def write_outputs(
    out_dir: Path, metrics: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], **extra: Path
) -> dict[str, Path]:
    """Write metrics.json and predictions.csv (atomically), print the summary and where things are."""
    paths = {
        "run dir": out_dir,
        **({"config": out_dir / "config.yaml"} if (out_dir / "config.yaml").exists() else {}),
        "metrics": write_metrics(out_dir / "metrics.json", metrics),
        "predictions": write_predictions(out_dir / "predictions.csv", rows),
        **extra,
    }
    print_summary(metrics, paths)
    return paths


def results_rows(metrics: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The results table as rows of :data:`RESULT_COLUMNS`: per evaluated split (val, calib, test, all), the
    model then each baseline of ``metrics["baselines"]``, with the MAE ratio to that split's median baseline."""
    rows = []
    found = metrics.get("baselines") or {}
    for split in _SPLITS:
        blocks = [("model", metrics.get(split))] + [(name, b.get(split)) for name, b in found.items()]
        median = ((found.get("median") or {}).get(split) or {}).get("mae")
        for predictor, m in blocks:
            if not isinstance(m, Mapping):
                continue
            mae = m.get("mae")
            ratio = mae / median if mae is not None and median else None
            rows.append(
                {
                    "split": split,
                    "predictor": predictor,
                    **{k: m.get(k) for k in ("mae", "rmse", "percent_of_max", "pearson_r", "n")},
                    "mae_vs_median": ratio,
                }
            )
    return rows


def _fmt(x: Any, spec: str) -> str:
    return "—" if x is None else format(x, spec)


#: how each column is written in the tables: (header, format); the printed one leaves out RMSE (80 columns)
_SHOWN = {
    "split": ("split", ""),
    "predictor": ("predictor", ""),
    "mae": ("MAE (N)", ".3f"),
    "rmse": ("RMSE (N)", ".3f"),
    "percent_of_max": ("% of max", ".2f"),
    "pearson_r": ("Pearson r", ".3f"),
    "n": ("n", ""),
    "mae_vs_median": ("÷ median", ".2f"),
}
_PRINTED = tuple(k for k in _SHOWN if k != "rmse")


def _cells(row: Mapping[str, Any], keys: Sequence[str] = tuple(_SHOWN)) -> list[str]:
    return [str(row[k]) if not _SHOWN[k][1] else _fmt(row[k], _SHOWN[k][1]) for k in keys]


def results_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The results table as markdown (TensorBoard's text tab renders it)."""
    lines = ["| " + " | ".join(h for h, _ in _SHOWN.values()) + " |", "|" + "---|" * len(_SHOWN)]
    lines += ["| " + " | ".join(_cells(row)) + " |" for row in rows]
    lines.append("")
    lines.append(_RATIO_NOTE)
    return "\n".join(lines)


def log_results(
    loggers: Sequence[Any], metrics: Mapping[str, Any], figures: Mapping[str, Any] | None = None
) -> None:
    """Send the figures, the results table and its numbers (``results/<split>/<predictor>/<key>``) to the
    loggers that show them: TensorBoard (figures, a markdown text table, scalars) and wandb (images, a
    ``wandb.Table``, the numbers in the run summary). The CSV logger keeps to its per-epoch file: the
    run dir's metrics.json has the results. Only force plots and numbers are sent, never frames."""
    figures = figures or {}
    rows = results_rows(metrics)
    scalars = {
        f"results/{r['split']}/{r['predictor']}/{key}": float(r[key])
        for r in rows
        for key in _RESULT_SCALARS
        if r[key] is not None
    }
    for logger in loggers:
        experiment = getattr(logger, "experiment", None)
        if hasattr(experiment, "add_figure"):  # TensorBoard
            for name, fig in figures.items():
                experiment.add_figure(name, fig, close=False)
            if rows:
                experiment.add_text("results", results_markdown(rows))
            for key, value in scalars.items():
                experiment.add_scalar(key, value)
            experiment.flush()
        elif hasattr(logger, "log_image"):  # Weights & Biases
            for name, fig in figures.items():
                logger.log_image(key=name, images=[fig])
            if rows:
                table = [[row[c] for c in RESULT_COLUMNS] for row in rows]
                logger.log_table(key="results", columns=list(RESULT_COLUMNS), data=table)
            experiment.summary.update(scalars)


def finish_loggers(loggers: Sequence[Any]) -> None:
    """Close what a run's loggers hold open once everything is logged: TensorBoard's event file is
    flushed and closed, the wandb run is finished (offline: its files are complete on disk; a sweep's
    next run then starts a run of its own instead of reusing this one)."""
    for logger in loggers:
        experiment = getattr(logger, "_experiment", None)
        if experiment is None:
            continue
        if hasattr(experiment, "add_figure") and hasattr(experiment, "close"):  # TensorBoard
            experiment.close()
        elif hasattr(logger, "log_image") and hasattr(experiment, "finish"):  # Weights & Biases
            experiment.finish()


def _ms(value: float | None) -> str:
    return "—" if value is None else f"{value:.0f} ms"


def _vector_text(report: Mapping[str, Any]) -> str:
    """``MAE x/y/z …, |F| MAE …, median angle error …`` of one 3-axis report."""
    axes = "/".join(format(report["per_axis"][a]["mae"], ".2f") for a in ("x", "y", "z"))
    angle = report["angle"]["median_deg"]
    return (
        f"MAE x/y/z {axes} N, |F| MAE {report['magnitude']['mae']:.2f} N, median angle error "
        f"{'—' if angle is None else format(angle, '.1f') + '°'}"
    )


def _vector_line(metrics: Mapping[str, Any], split: str) -> str | None:
    """The 3-axis line of a split (model.target=xyz): the model's errors, then the median baseline's."""
    got = (metrics.get(split) or {}).get("xyz")
    if not got:
        return None
    line = f"{split} xyz: {_vector_text(got)} above {got['angle']['above_n']:g} N (n = {got['angle']['n']})"
    base = (((metrics.get("baselines") or {}).get("median") or {}).get(split) or {}).get("xyz")
    return line + (f"; median baseline: {_vector_text(base)}" if base else "")


def _coverage_by_force(per_bin: Sequence[Mapping[str, Any]] | None) -> str:
    """``; below 20 N 97.9% (n = …), at or above it 81.2% (n = …)``: the interval's coverage in the first |F| bin
    and in all the others together (a marginal share can hide intervals too narrow in contact); '' without
    bins or with one."""
    if not per_bin or len(per_bin) < 2 or per_bin[0]["lo"] != 0.0:
        return ""
    first, rest = per_bin[0], per_bin[1:]
    n_rest = sum(int(b["n"]) for b in rest)
    covered = sum(float(b["coverage"]) * int(b["n"]) for b in rest) / n_rest
    edge = f"{first['hi']:g} N"
    return (
        f"; below {edge} {first['coverage']:.1%} (n = {first['n']}), at or above it {covered:.1%} "
        f"(n = {n_rest})"
    )


def event_lines(metrics: Mapping[str, Any], split: str = "test") -> list[str]:
    """One line each for the split's 3-axis errors, calibrated interval and excess-force alarms (where
    reported)."""
    vector = _vector_line(metrics, split)
    lines = [vector] if vector else []
    intervals = metrics.get("intervals") or {}
    if split in intervals:
        got = intervals[split]
        width = got.get("mean_width")
        split_name = intervals.get("calibration_split", "val")
        on = f"{split_name} + out-of-fold" if intervals.get("calibrate_on") == "crossfit" else split_name
        lines.append(
            f"{split} interval (nominal {intervals['coverage']:.0%}, {intervals['kind']}, calibrated on "
            f"{intervals['n_calibration']} {on} frames): coverage {got['coverage']:.1%}, mean width "
            f"{'∞' if width is None else format(width, '.2f')} N{_coverage_by_force(got.get('per_bin'))}"
        )
    alarm = (metrics.get("alarm") or {}).get(split)
    if alarm:
        rate = alarm.get("false_alarms_per_min")
        lines.append(
            f"{split} alarms at {alarm['threshold_n']:g} N: {alarm['detected']}/{alarm['episodes']} episodes "
            f"caught, {alarm['missed']} missed, {alarm['false_alarms']} false "
            f"({'—' if rate is None else format(rate, '.2f')}/min); onset latency median "
            f"{_ms(alarm['onset_latency_ms']['median'])}, p90 {_ms(alarm['onset_latency_ms']['p90'])}; with the "
            f"{alarm['lookahead_frames']}-frame lookahead wait {_ms(alarm['decision_latency_ms']['median'])}"
        )
    return lines


def print_summary(metrics: Mapping[str, Any], paths: Mapping[str, Path], console: Any = None) -> None:
    """The results table (the model beside both baselines per evaluated split, with its MAE ratio to the
    median baseline), the machine the numbers came from, then where each output is; ``console`` is a rich
    Console (default: stdout)."""
    from rich.console import Console
    from rich.table import Table

    title = "force estimation (N): the model beside the vision-free baselines"
    table = Table(title=title, caption=_RATIO_NOTE)
    for key in _PRINTED:
        table.add_column(_SHOWN[key][0], justify="left" if key in ("split", "predictor") else "right")
    last = None
    for row in results_rows(metrics):
        if last is not None and row["split"] != last:
            table.add_section()
        table.add_row(*_cells(row, _PRINTED))
        last = row["split"]
    console = console or Console()
    console.print(table)
    for line in event_lines(metrics):
        console.print(line, soft_wrap=True, highlight=False)
    if metrics.get("machine"):  # the CPU the numbers came from, as the bench names it
        console.print(machine_line(metrics["machine"]), soft_wrap=True, highlight=False)
    for name, path in paths.items():
        console.print(f"{name}: {path}", soft_wrap=True, highlight=False)
