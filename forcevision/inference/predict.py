"""Windowed prediction: the head over every full window of a recording's cached features, in newtons.

One sequence-level pass per recording (``forward_sequence``: the TCN runs fully convolutionally), with the
checkpoint's calibrated interval and, from a 3-axis checkpoint, the tangential forces.
"""

from __future__ import annotations

import numpy as np
import torch

from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule

__all__ = ["AXIS_COLUMNS", "INTERVAL_COLUMNS", "window_predictions"]

#: the calibrated interval (N) of a checkpoint that carries one (intervals.coverage at training), as columns
INTERVAL_COLUMNS = {"lower": "lower_n", "upper": "upper_n"}
#: a 3-axis checkpoint's (model.target=xyz) tangential forces: predictions.csv columns after the interval's
AXIS_COLUMNS = {"force_x": "force_x_n", "force_y": "force_y_n"}


@torch.no_grad()
def window_predictions(
    module: ForceLitModule, dm: ForceDataModule, device: torch.device
) -> dict[str, np.ndarray]:
    """The head over every target of the recording in one sequence-level pass (``forward_sequence``: the
    TCN runs fully convolutionally, equal to per-window within 1e-5) on the cached features: ``frame``
    and ``force`` (N); with the checkpoint's calibrated interval, ``lower`` and ``upper`` (N, predictions.csv
    columns lower_n, upper_n); from a 3-axis checkpoint, ``force_x`` and ``force_y`` (N).
    """
    module.to(device).eval()
    frames, forces, bounds, axes = [], [], [], []
    with torch.inference_mode():
        for rec, targets in dm.splits["all"]:
            if not len(targets):
                continue
            first, last = int(targets[0]) - dm.spec.lookbehind, int(targets[-1]) + dm.spec.lookahead
            features = {
                slot: torch.as_tensor(np.asarray(f[first : last + 1]), dtype=torch.float32)[None].to(device)
                for slot, f in dm.features[rec].items()
            }
            normalised = module.estimator.forward_sequence(features)[0]
            force = normalised * module.target_std + module.target_mean
            frames.append(np.asarray(targets))
            forces.append(force.float().cpu().numpy().reshape(-1))
            extra = {k: v[0] for k, v in module.estimator.uncertainty_sequence(features).items()}
            interval = module.interval(force, extra)
            if interval is not None:
                bounds.append([b.numpy().reshape(-1) for b in interval])
            tangential = module.estimator.axis_sequence(features)
            if tangential:  # model.target=xyz: the x and y heads, in newtons
                stacked = torch.stack([tangential[k][0] for k in AXIS_COLUMNS], dim=-1)
                axes.append(module.tangential_newtons(stacked).cpu().numpy())
    if not frames:
        return {"frame": np.zeros(0, np.int64), "force": np.zeros(0, np.float32)}
    out = {"frame": np.concatenate(frames), "force": np.concatenate(forces)}
    if bounds:  # the checkpoint's calibrated interval (forcevision/evaluation/intervals.py)
        out["lower"] = np.concatenate([b[0] for b in bounds])
        out["upper"] = np.concatenate([b[1] for b in bounds])
    if axes:
        xy = np.concatenate(axes)
        out.update({key: xy[:, i] for i, key in enumerate(AXIS_COLUMNS)})
    return out
