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

from forcevision.baselines import median_predictions, nearest_frame_predictions
from forcevision.lit.datamodule import ForceDataModule
from forcevision.metrics import evaluate_arrays
from forcevision.outputs import write_metrics, write_predictions

__all__ = [
    "CURVES_FILE",
    "baselines",
    "curve_points",
    "prediction_rows",
    "print_summary",
    "write_figures",
    "write_outputs",
]

#: per-epoch learning curves in the run dir: columns ``epoch, train_mae, val_mae`` (+ ``test_mae`` opt-in)
CURVES_FILE = "curves.csv"


def prediction_rows(
    predictions: Mapping[str, Sequence[Mapping[str, Tensor]]], recording_names: Sequence[str]
) -> list[dict[str, Any]]:
    """One row per evaluated window (split, recording, frame, t, reference, prediction), in split order."""
    rows = []
    for split, chunks in predictions.items():
        for chunk in chunks:
            for rec, frame, t, ref, pred in zip(
                chunk["recording"].tolist(),
                chunk["frame"].tolist(),
                chunk["t"].tolist(),
                chunk["reference"].tolist(),
                chunk["prediction"].tolist(),
                strict=True,
            ):
                rows.append(
                    {
                        "split": split,
                        "recording": recording_names[rec],
                        "frame": frame,
                        "t": t,
                        "reference": f"{ref:.6f}",
                        "prediction": f"{pred:.6f}",
                    }
                )
    return rows


def baselines(
    dm: ForceDataModule, max_abs_force: float, bin_width: float, train_median: float | None = None
) -> dict[str, dict[str, Any]]:
    """The vision-free baselines on the evaluated splits, scored like the model (same divisor and bins).

    Without training frames in ``dm`` (evaluation from a checkpoint), ``median`` uses the training
    median stored in the checkpoint and ``nearest_frame`` is not defined.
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
    return out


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
    """The paper's figures for this run in ``<out_dir>/figures``, also sent to image-capable loggers."""
    from forcevision import plots

    split = "test" if "test" in metrics else next((s for s in ("all", "val") if s in metrics), None)
    if split is None or not rows:
        return {}
    figs = {
        "force_over_time": plots.force_over_time(rows, split),
        "correlation": plots.correlation(rows, split, metrics[split].get("pearson_r")),
        "per_bin_error": plots.per_bin_error(metrics[split]["per_bin"], title=f"{split} split"),
    }
    curves = {name: curve_points(out_dir, f"{name}_mae") for name in ("train", "val", "test")}
    curves = {name: points for name, points in curves.items() if points}
    if curves:
        figs["mae_against_epoch"] = plots.mae_against_epoch(curves, split=" / ".join(curves))
    for name, fig in figs.items():
        for logger in loggers:
            experiment = getattr(logger, "experiment", None)
            if hasattr(experiment, "add_figure"):  # TensorBoard
                experiment.add_figure(name, fig)
            elif hasattr(logger, "log_image"):  # Weights & Biases
                logger.log_image(key=name, images=[fig])
    return {
        f"figure {name}": plots.save(fig, out_dir / "figures" / f"{name}.png") for name, fig in figs.items()
    }


def write_outputs(
    out_dir: Path, metrics: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], **extra: Path
) -> dict[str, Path]:
    """Write metrics.json and predictions.csv (atomically), print the summary and where things are."""
    paths = {
        **({"config": out_dir / "config.yaml"} if (out_dir / "config.yaml").exists() else {}),
        "metrics": write_metrics(out_dir / "metrics.json", metrics),
        "predictions": write_predictions(out_dir / "predictions.csv", rows),
        **extra,
    }
    print_summary(metrics, paths)
    return paths


def print_summary(metrics: Mapping[str, Any], paths: Mapping[str, Path]) -> None:
    """The model beside both baselines per evaluated split, then where each output is."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title="force estimation (N)")
    for col in ("model / baseline", "split", "MAE", "% of max", "Pearson r", "n"):
        table.add_column(col)

    def fmt(x: Any, spec: str) -> str:
        return "—" if x is None else format(x, spec)

    blocks = [("model", metrics)] + [(f"baseline: {k}", v) for k, v in metrics.get("baselines", {}).items()]
    for label, block in blocks:
        for split in ("val", "test", "all"):
            if split in block:
                m = block[split]
                table.add_row(
                    label,
                    split,
                    fmt(m["mae"], ".3f"),
                    fmt(m["percent_of_max"], ".2f"),
                    fmt(m["pearson_r"], ".3f"),
                    str(m["n"]),
                )
    console = Console()
    console.print(table)
    for name, path in paths.items():
        console.print(f"{name}: {path}", soft_wrap=True, highlight=False)
