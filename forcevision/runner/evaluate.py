"""Scoring a trained module on one device: every split's metrics and prediction rows, each window scored once."""

from __future__ import annotations

from typing import Any

import lightning as L
import numpy as np
import torch

from forcevision.evaluation.metrics import evaluate_arrays
from forcevision.evaluation.vector_metrics import vector_report
from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule
from forcevision.runner.report import prediction_rows
from forcevision.utils.warning_filters import in_memory_batches

__all__ = ["evaluate", "evaluation_trainer"]


def evaluation_trainer(accelerator: str = "auto", loggers: Any = False) -> L.Trainer:
    """A one-device trainer for scoring: no DistributedSampler, so no window is duplicated or dropped."""
    return L.Trainer(
        accelerator=accelerator,
        devices=1,
        logger=loggers,
        enable_checkpointing=False,
        enable_model_summary=False,
        enable_progress_bar=False,
    )


def evaluate(
    trainer: L.Trainer,
    module: ForceLitModule,
    dm: ForceDataModule,
    max_abs_force: float,
    bin_width: float,
    angle_above_n: float = 10.0,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Score the module on the data module's evaluation splits: per-split metrics and prediction rows.

    The metrics come from the collected predictions with the same code as the baselines
    (:func:`forcevision.evaluation.metrics.evaluate_arrays`), with the training split's ``max_abs_force`` as the
    percent-of-max divisor and bin range, so a checkpoint scores the same way on any data. Each target
    frame of a split is scored exactly once (checked: a repeat or a gap is an error, not a number).
    A 3-axis model (``model.target=xyz``) adds ``xyz`` to each split: per-axis errors, the magnitude's and
    the angle's above ``angle_above_n`` N (:func:`forcevision.evaluation.vector_metrics.vector_report`).
    """
    if trainer.world_size != 1:
        raise ValueError(
            f"evaluate: needs a one-device trainer (this one has {trainer.world_size} processes, and its "
            "DistributedSampler would pad the splits with duplicates); use evaluation_trainer()"
        )
    module.eval_splits = dm.eval_splits
    with in_memory_batches(dm.features is not None):
        trainer.test(module, dataloaders=dm.test_dataloader(), verbose=False)
    results = {}
    for split, chunks in module.eval_predictions.items():
        _check_scored_once(split, chunks, dm.splits[split])
        if chunks:
            ref = torch.cat([c["reference"] for c in chunks]).numpy()
            pred = torch.cat([c["prediction"] for c in chunks]).numpy()
            results[split] = evaluate_arrays(ref, pred, max_abs_force, bin_width)
            if "prediction_xy" in chunks[0]:
                results[split]["xyz"] = vector_report(
                    np.column_stack([torch.cat([c["reference_xy"] for c in chunks]).numpy(), ref]),
                    np.column_stack([torch.cat([c["prediction_xy"] for c in chunks]).numpy(), pred]),
                    angle_above_n,
                )
    rows = prediction_rows(module.eval_predictions, [r.name for r in dm.recordings])
    return results, rows


def _check_scored_once(
    split: str, chunks: list[dict[str, torch.Tensor]], targets: list[tuple[int, np.ndarray]]
) -> None:
    """Raise unless the predictions of ``split`` cover its target frames once each (no repeat, no gap)."""
    expected = {(int(rec), int(f)) for rec, idx in targets for f in idx}
    got = [
        (int(r), int(f))
        for c in chunks
        for r, f in zip(c["recording"].reshape(-1).tolist(), c["frame"].reshape(-1).tolist(), strict=True)
    ]
    if len(got) != len(expected) or set(got) != expected:
        raise RuntimeError(
            f"evaluate: split '{split}' has {len(expected)} target frames but {len(got)} predictions of "
            f"{len(set(got))} distinct frames; every window must be scored once (a distributed sampler "
            "repeats or drops some: use evaluation_trainer(), one device, no batch limits)"
        )
