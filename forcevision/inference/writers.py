"""The outputs of a prediction run: predictions.csv, the force-over-time figure and the console line.

predictions.csv has one row per frame (an empty force where a frame has no full window): frame, time_s,
force_n, then lower_n/upper_n with a calibrated interval, force_x_n/force_y_n from a 3-axis checkpoint
and reference_n where the source has forces.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from forcevision.data.recording import Recording
from forcevision.inference.predict import AXIS_COLUMNS, INTERVAL_COLUMNS
from forcevision.utils.outputs import atomic_write_text

__all__ = ["PREDICTION_FILE", "force_figure", "prediction_summary", "write_prediction_csv"]

PREDICTION_FILE = "predictions.csv"


def _number(value: float) -> str:
    """A CSV cell: six decimals, empty for NaN (no prediction / no reference), ``inf``/``-inf`` for an
    unbounded interval (a calibration on too few val frames for its coverage)."""
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:.6f}" if math.isfinite(value) else ""


def write_prediction_csv(
    path: Path, time_s: np.ndarray, predictions: Mapping[str, np.ndarray], reference: np.ndarray | None
) -> Path:
    """predictions.csv: frame, time_s, force_n (+ lower_n/upper_n with an interval, force_x_n/force_y_n from a
    3-axis checkpoint, reference_n with forces)."""
    columns = {**INTERVAL_COLUMNS, **AXIS_COLUMNS}
    extra = [(col, predictions[key]) for key, col in columns.items() if key in predictions]
    if reference is not None:
        extra.append(("reference_n", reference))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["frame", "time_s", "force_n", *(col for col, _ in extra)])
    for i in range(len(time_s)):
        writer.writerow(
            [i, f"{time_s[i]:.6f}", _number(predictions["force"][i]), *(_number(v[i]) for _, v in extra)]
        )
    return atomic_write_text(path, buf.getvalue())


def force_figure(
    time_s: np.ndarray,
    force: np.ndarray,
    reference: np.ndarray | None,
    threshold: float | None,
    title: str,
    interval: tuple[np.ndarray, np.ndarray] | None = None,
) -> Figure:
    """Predicted (and reference) force against time, with the excess-force threshold and, where the
    checkpoint is calibrated, the prediction interval as a band."""
    fig = Figure(figsize=(8, 3))  # no pyplot: no GUI backend, no global figure registry
    ax = fig.subplots()
    if interval is not None:
        lower, upper = (np.where(np.isfinite(b), b, np.nan) for b in interval)
        ax.fill_between(time_s, lower, upper, alpha=0.25, lw=0, color="tab:orange", label="interval")
    if reference is not None:
        ax.plot(time_s, reference, label="reference", lw=1.5)
    ax.plot(time_s, force, label="prediction", lw=1.0)
    if threshold is not None:
        for sign in (1, -1):
            ax.axhline(sign * threshold, color="tab:red", ls="--", lw=0.8)
        ax.plot([], [], color="tab:red", ls="--", lw=0.8, label=f"|F| = {threshold:g} N")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("force (N)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig


def prediction_summary(recording: Recording, force: np.ndarray, threshold: float | None) -> str:
    """One line: frames predicted, the force range, frames at or above the threshold."""
    done = np.isfinite(force)
    line = f"{recording.name}: predicted {int(done.sum())} of {len(force)} frames"
    if done.any():
        line += f", force {np.nanmin(force):+.2f} … {np.nanmax(force):+.2f} N"
    if threshold is not None:
        line += f", {int((np.abs(force[done]) >= threshold).sum())} at or above |F| = {threshold:g} N"
    return line
