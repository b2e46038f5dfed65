"""Force-estimation metrics (MAE, RMSE, % of max force, Pearson r, per-force-bin error) via torchmetrics."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torchmetrics import MeanAbsoluteError, MeanSquaredError, Metric, MetricCollection, PearsonCorrCoef

__all__ = [
    "ForceBinStats",
    "ForceMetrics",
    "PercentOfMax",
    "SUMMARY_KEYS",
    "default_bin_edges",
    "evaluate_arrays",
    "summarise",
]

#: the keys of :func:`summarise` (and of ``metrics.json``'s per-split entries)
SUMMARY_KEYS = ("mae", "rmse", "percent_of_max", "pearson_r", "per_bin", "n")


def _check_max_abs_force(max_abs_force: float) -> float:
    value = float(max_abs_force)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"max_abs_force must be a positive finite number of newtons, got {max_abs_force!r}")
    return value


def default_bin_edges(max_abs_force: float, bin_width: float = 20.0) -> list[float]:
    """Edges ``0, w, 2w, …`` up to the first edge *above* ``max_abs_force`` (as the paper's Fig. 6)."""
    max_abs_force = _check_max_abs_force(max_abs_force)
    if not math.isfinite(bin_width) or bin_width <= 0:
        raise ValueError(f"bin_width must be a positive number of newtons, got {bin_width!r}")
    n_bins = math.floor(max_abs_force / bin_width) + 1
    return [i * float(bin_width) for i in range(n_bins + 1)]


class PercentOfMax(MeanAbsoluteError):
    """MAE as a percentage of the largest force magnitude in the whole dataset (the paper's definition)."""

    higher_is_better = False

    def __init__(self, max_abs_force: float, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.max_abs_force = _check_max_abs_force(max_abs_force)

    def compute(self) -> Tensor:
        """``MAE / max_abs_force × 100``."""
        return super().compute() / self.max_abs_force * 100.0


class ForceBinStats(Metric):
    """Count, mean and (population) std of the absolute error per bin of ``|reference force|``.

    Bin ``i`` is ``[edges[i], edges[i + 1])``. Two extra slots collect references below the first
    edge and at or above the last edge, so every sample is counted. States are sums
    (``dist_reduce_fx="sum"``) and therefore sync across DDP processes. ``compute`` returns a
    ``[len(edges) + 1, 3]`` tensor of rows ``(n, mae, std)`` — underflow, the bins, overflow — with
    NaN statistics where a slot is empty.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    count: Tensor
    sum_abs: Tensor
    sum_sq: Tensor

    def __init__(self, bin_edges: Sequence[float], **kwargs: Any) -> None:
        super().__init__(**kwargs)
        edges = [float(e) for e in bin_edges]
        if len(edges) < 2 or any(not math.isfinite(e) for e in edges):
            raise ValueError(f"bin_edges needs at least two finite edges, got {list(bin_edges)}")
        if any(b <= a for a, b in zip(edges, edges[1:], strict=False)):
            raise ValueError(f"bin_edges must be strictly increasing, got {edges}")
        self.bin_edges = edges
        slots = len(edges) + 1
        self.register_buffer("edges", torch.tensor(edges), persistent=False)
        for name in ("count", "sum_abs", "sum_sq"):
            self.add_state(name, default=torch.zeros(slots), dist_reduce_fx="sum")

    def update(self, preds: Tensor, target: Tensor) -> None:
        """Accumulate the absolute errors of ``preds`` against ``target`` (same shape, newtons)."""
        if preds.shape != target.shape:
            raise ValueError(f"preds {tuple(preds.shape)} and target {tuple(target.shape)} differ in shape")
        dtype = self.sum_abs.dtype
        preds, target = preds.reshape(-1).to(dtype), target.reshape(-1).to(dtype)
        err = (preds - target).abs()
        idx = torch.bucketize(target.abs(), self.edges.to(device=target.device, dtype=dtype), right=True)
        self.count.index_add_(0, idx, torch.ones_like(err))
        self.sum_abs.index_add_(0, idx, err)
        self.sum_sq.index_add_(0, idx, err * err)

    def compute(self) -> Tensor:
        """Rows ``(n, mae, std)`` for underflow, each bin, overflow."""
        n = self.count
        safe = n.clamp(min=1)
        mae = self.sum_abs / safe
        var = (self.sum_sq / safe - mae * mae).clamp(min=0)
        nan = torch.full_like(mae, float("nan"))
        empty = n == 0
        return torch.stack([n, torch.where(empty, nan, mae), torch.where(empty, nan, var.sqrt())], dim=1)


class ForceMetrics(MetricCollection):
    """All force metrics of one stage: ``mae``, ``rmse``, ``percent_of_max``, ``pearson_r``, ``per_bin``.

    Use one instance per stage in a LightningModule, ``update(pred, target)`` with forces in newtons
    (any matching shapes; they are flattened), then ``compute_dict()`` for the JSON summary or
    ``compute_scalars()`` for ``log_dict``; ``reset()`` between epochs.
    """

    def __init__(
        self,
        max_abs_force: float,
        bin_width: float = 20.0,
        bin_edges: Sequence[float] | None = None,
        prefix: str | None = None,
    ) -> None:
        max_abs_force = _check_max_abs_force(max_abs_force)
        edges = list(bin_edges) if bin_edges is not None else default_bin_edges(max_abs_force, bin_width)
        super().__init__(
            {
                "mae": MeanAbsoluteError(),
                "rmse": MeanSquaredError(squared=False),
                "percent_of_max": PercentOfMax(max_abs_force),
                "pearson_r": PearsonCorrCoef(),
                "per_bin": ForceBinStats(edges),
            },
            prefix=prefix,
            compute_groups=False,
        )
        self.max_abs_force = max_abs_force

    def update(self, preds: Tensor, target: Tensor) -> None:  # type: ignore[override]
        """Accumulate a batch of predicted and reference forces (newtons)."""
        if preds.numel() != target.numel():
            raise ValueError(f"preds {tuple(preds.shape)} and target {tuple(target.shape)} differ in size")
        dtype = self["per_bin"].sum_abs.dtype
        preds = preds.detach().reshape(-1).to(dtype)
        target = target.detach().reshape(-1).to(dtype)
        super().update(preds, target)

    def set_dtype(self, dst_type: str | torch.dtype) -> ForceMetrics:
        """Cast every metric's states (e.g. ``torch.float64`` for exact offline evaluation)."""
        for _, metric in self.items(keep_base=True, copy_state=False):
            metric.set_dtype(dst_type)
        return self

    @property
    def n(self) -> int:
        """Samples accumulated so far."""
        return int(self["per_bin"].count.sum().item())

    def compute_dict(self) -> dict[str, Any]:
        """The JSON-serialisable summary (see :func:`summarise`)."""
        return summarise(self)

    def compute_scalars(self) -> dict[str, Tensor]:
        """Scalar metrics as tensors, keyed with the collection's prefix (for ``LightningModule.log_dict``)."""
        pre = self.prefix or ""
        if self.n == 0:
            return {}
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*variance of predictions or target.*")
            return {f"{pre}{k}": self[k].compute() for k in ("mae", "rmse", "percent_of_max", "pearson_r")}


def _float_or_none(value: Tensor | float) -> float | None:
    x = float(value)
    return x if math.isfinite(x) else None


def summarise(metrics: ForceMetrics) -> dict[str, Any]:
    """Plain-Python summary ``{"mae","rmse","percent_of_max","pearson_r","per_bin","n"}``.

    Undefined values are ``None``: every scalar when ``n == 0``, ``pearson_r`` when either series
    has (near-)zero variance or fewer than two samples, and ``mae``/``std`` of empty bins. ``per_bin``
    lists every regular bin ``[lo, hi)`` (empty ones with ``n = 0``), plus, only when non-empty, an
    underflow bin (``lo = None``) and an overflow bin (``hi = None``) for references outside the edges.
    ``std`` is the population standard deviation of the absolute error within the bin.
    """
    n = metrics.n
    rows = metrics["per_bin"].compute().tolist() if n else None
    edges = metrics["per_bin"].bin_edges
    bounds: list[tuple[float | None, float | None]] = [(None, edges[0])]
    bounds += list(zip(edges[:-1], edges[1:], strict=True))
    bounds.append((edges[-1], None))
    per_bin: list[dict[str, Any]] = []
    for i, (lo, hi) in enumerate(bounds):
        count = int(rows[i][0]) if rows else 0
        regular = 0 < i < len(bounds) - 1
        if not regular and count == 0:
            continue
        per_bin.append(
            {
                "lo": lo,
                "hi": hi,
                "n": count,
                "mae": _float_or_none(rows[i][1]) if rows and count else None,
                "std": _float_or_none(rows[i][2]) if rows and count else None,
            }
        )
    out: dict[str, Any] = dict.fromkeys(SUMMARY_KEYS)
    out["per_bin"] = per_bin
    out["n"] = n
    if n == 0:
        return out
    scalars = metrics.compute_scalars()
    pre = metrics.prefix or ""
    for key in ("mae", "rmse", "percent_of_max", "pearson_r"):
        out[key] = _float_or_none(scalars[f"{pre}{key}"])
    return out


def evaluate_arrays(
    reference: np.ndarray,
    prediction: np.ndarray,
    max_abs_force: float,
    bin_width: float = 20.0,
    bin_edges: Sequence[float] | None = None,
) -> dict[str, Any]:
    """:func:`summarise` of the same metric code run (in float64) on whole arrays, e.g. for baselines."""
    ref = np.asarray(reference, dtype=np.float64).reshape(-1)
    pred = np.asarray(prediction, dtype=np.float64).reshape(-1)
    if ref.shape != pred.shape:
        raise ValueError(f"reference has {ref.size} values but prediction has {pred.size}")
    metrics = ForceMetrics(max_abs_force, bin_width=bin_width, bin_edges=bin_edges).set_dtype(torch.float64)
    if ref.size:
        metrics.update(torch.from_numpy(pred), torch.from_numpy(ref))
    return summarise(metrics)
