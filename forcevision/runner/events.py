"""What a run reports beyond the per-split metrics: intervals calibrated on held-out frames, excess-force
alarms as events, and error breakdowns; the calibration kept in the checkpoint.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule
from forcevision.lit.targets import TargetStatistics
from forcevision.utils.safety import safe_load

__all__ = ["event_reports", "interval_bins", "store_calibration"]


def interval_bins(bins: Any, dm: ForceDataModule) -> list[float]:
    """``intervals.scale=mondrian``'s |ŷ| bin edges (N): ``intervals.bins`` as given, or for null the
    rest / contact split of the training targets (:func:`forcevision.evaluation.intervals.otsu_edge`, no val or test
    frame read), or none (one bin, with a warning) where the training forces hold no such split."""
    from forcevision.evaluation.intervals import rest_contact_edges

    if bins is None:
        edges = rest_contact_edges(dm.targets("train"))
        if not edges:
            warnings.warn(
                "intervals.scale=mondrian: the training forces hold fewer than two distinct values, so there "
                "is no rest / contact split; the interval has one threshold for every frame",
                stacklevel=2,
            )
        return edges
    if isinstance(bins, (str, bytes)) or not isinstance(bins, Sequence) or not len(bins):
        raise ValueError(
            f"intervals.bins: null (the training forces' split) or a list of forces (N), got {bins!r}"
        )
    return [float(b) for b in bins]


def event_reports(
    cfg: DictConfig,
    rows: list[dict[str, Any]],
    module: ForceLitModule,
    dm: ForceDataModule,
    targets: TargetStatistics,
) -> dict[str, Any]:
    """What per-frame MAE does not say, from the prediction rows: calibrated intervals (written into the rows
    too), excess-force alarms as events, and the errors by condition (issue 14)."""
    from forcevision.evaluation.alarms import AlarmSpec, alarm_report, resolve_threshold
    from forcevision.evaluation.breakdown import breakdown
    from forcevision.evaluation.intervals import calibrate_rows
    from forcevision.runner.crossfit import calibration_rows

    out: dict[str, Any] = {}
    intervals = dict(cfg.get("intervals") or {})
    coverage = intervals.get("coverage")
    if coverage is not None:
        scale = str(intervals.get("scale", "none"))
        if scale not in ("none", "magnitude", "mondrian"):
            raise ValueError(f"intervals.scale: unknown '{scale}'; valid: none, magnitude, mondrian")
        # magnitude: s0 = the training targets' std, a force scale fixed by the training data alone
        magnitude = max(float(np.std(dm.targets("train"))), 1e-6) if scale == "magnitude" else None
        edges = interval_bins(intervals.get("bins"), dm) if scale == "mondrian" else None
        # val, or the calib split held out of it (intervals.calibrate_on=calib); with crossfit the training
        # split's out-of-fold rows join it (crossfit.py)
        split, extra, how = calibration_rows(cfg, module, dm)
        calibration, per_split = calibrate_rows(
            rows,
            float(coverage),
            split,
            magnitude_n=magnitude,
            extra=extra,
            bin_edges=edges,
            bin_width=targets.bin_width,
        )
        if calibration is not None:
            out["intervals"] = {**calibration.to_dict(), **how, **per_split}
            module.calibration = calibration.to_dict()  # saved with the checkpoint for predict and stream
    alarm = dict(cfg.get("alarm") or {})
    if alarm.get("threshold") is not None:
        spec = AlarmSpec(
            threshold=resolve_threshold(alarm["threshold"], targets.max_abs_force),
            min_frames=int(alarm.get("min_frames", 2)),
            merge_gap=int(alarm.get("merge_gap", 2)),
            tolerance=int(alarm.get("tolerance", 0)),
        )
        out["alarm"] = alarm_report(rows, spec, lookahead=module.estimator.lookahead)
    report = dict(cfg.get("report") or {})
    out["breakdown"] = breakdown(
        rows,
        {r.name: r.meta for r in dm.recordings},
        bin_width=targets.bin_width,
        contact_n=float(report.get("contact_n", 2.0)),
        phase_frames=int(report.get("phase_frames", 2)),
        conditions=tuple(report.get("conditions") or ()),
    )
    return out


def store_calibration(checkpoint: Path, calibration: Mapping[str, Any]) -> None:
    """Add the interval calibration to a checkpoint written before it existed (atomically: a temporary file
    in the same folder, then a rename), so the checkpoint alone gives predict and stream their intervals."""
    state = safe_load(checkpoint, map_location="cpu")
    state["calibration"] = dict(calibration)
    partial = checkpoint.with_name(checkpoint.name + ".partial")
    torch.save(state, partial)
    partial.replace(checkpoint)
