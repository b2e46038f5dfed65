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
    "BIN_COLUMNS",
    "BIN_KEYS",
    "ForceBinStats",
    "ForceMetrics",
    "PercentOfMax",
    "SUMMARY_KEYS",
    "default_bin_edges",
    "evaluate_arrays",
    "inverse_bin_weights",
    "summarise",
]

#: the keys of :func:`summarise` (and of ``metrics.json``'s per-split entries)
SUMMARY_KEYS = ("mae", "rmse", "percent_of_max", "pearson_r", "per_bin", "n")

#: the keys of each ``per_bin`` entry, in order
BIN_KEYS = ("lo", "hi", "n", "mae", "std", "bias", "mean_abs_force", "relative_bias")

#: the columns of :meth:`ForceBinStats.compute`, in order
BIN_COLUMNS = ("n", "mae", "std", "bias", "mean_abs_force", "relative_bias")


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


def inverse_bin_weights(train_forces: np.ndarray, bin_width: float, max_weight: float = 10.0) -> list[float]:
    """Per-bin loss weights ∝ 1 / (training samples in the bin), for ``loss_weighting="inverse_bin"``.

    Bins have width ``bin_width`` over ``|force|`` from 0 (bin ``i`` is ``[i·w, (i+1)·w)``); there are
    ``floor(max|F| / w) + 1`` of them, so the largest training force falls in the last one, which the
    loss treats as open-ended. Each non-empty bin gets weight ``c / count`` (every bin then carries the
    same total weight), capped at ``max_weight``, with ``c`` chosen so that the **mean weight over the
    training samples is 1** (the cap is applied before that normalisation is solved for, so no weight
    exceeds ``max_weight``). Bins with no training sample get ``max_weight`` (they only matter for
    samples the statistics did not see). ``max_weight`` must be ≥ 1; ``max_weight = 1`` gives all ones.
    """
    forces = np.abs(np.asarray(train_forces, dtype=np.float64).reshape(-1))
    if forces.size == 0:
        raise ValueError("inverse_bin_weights needs at least one training force")
    if not np.isfinite(forces).all():
        raise ValueError("inverse_bin_weights: train_forces contains NaN or infinite values")
    width = float(bin_width)
    if not math.isfinite(width) or width <= 0:
        raise ValueError(f"bin_width must be a positive number of newtons, got {bin_width!r}")
    cap = float(max_weight)
    if not math.isfinite(cap) or cap < 1:
        raise ValueError(f"max_weight must be a finite number >= 1, got {max_weight!r}")
    idx = np.floor(forces / width).astype(np.int64)
    counts = np.bincount(idx, minlength=int(idx.max()) + 1).astype(np.float64)
    occupied = counts > 0
    total = float(forces.size)
    # find c with sum_b min(c, cap * count_b) == total; the smallest bins hit the cap first
    order = np.sort(counts[occupied])
    k_bins = order.size
    capped_sum = 0.0
    c = total / k_bins
    for k in range(k_bins):
        c = (total - cap * capped_sum) / (k_bins - k)
        if c <= cap * order[k]:
            break
        capped_sum += order[k]
    weights = np.full(counts.shape, cap)
    weights[occupied] = np.minimum(c / counts[occupied], cap)
    return [float(w) for w in weights]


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
    """Error statistics per bin of ``|reference force|``: count, MAE, std, signed bias, mean |force|.

    Bin ``i`` is ``[edges[i], edges[i + 1])``. Two extra slots collect references below the first
    edge and at or above the last edge, so every sample is counted. States are sums
    (``dist_reduce_fx="sum"``) and therefore sync across DDP processes. ``compute`` returns a
    ``[len(edges) + 1, 6]`` tensor of rows (columns :data:`BIN_COLUMNS`) — underflow, the bins,
    overflow — with NaN statistics where a slot is empty:

    - ``n``: samples in the bin;
    - ``mae``: mean of ``|pred − ref|``; ``std``: population std of ``|pred − ref|``;
    - ``bias``: mean signed error ``mean(pred − ref)`` in newtons;
    - ``mean_abs_force``: ``mean(|ref|)`` in newtons, the bin's typical magnitude;
    - ``relative_bias``: ``mean(sign(ref) · (pred − ref)) / mean(|ref|)``, the signed error *along the
      force's direction* relative to the bin's mean magnitude (NaN where ``mean(|ref|) == 0``).

    Sign convention: pressing forces are negative in this project, so a model that under-reaches a
    −50 N press by predicting −40 N has ``bias = +10`` N but ``relative_bias = −0.2``. ``bias`` says
    which way the numbers are off; ``relative_bias`` is negative whenever ``|pred|`` falls short of
    ``|ref|`` (under-reach), whatever the force's sign, and positive for over-reach. References of
    exactly 0 N contribute 0 to the ``relative_bias`` numerator.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    count: Tensor
    sum_abs: Tensor
    sum_sq: Tensor
    sum_signed: Tensor
    sum_directed: Tensor
    sum_abs_ref: Tensor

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
        for name in ("count", "sum_abs", "sum_sq", "sum_signed", "sum_directed", "sum_abs_ref"):
            self.add_state(name, default=torch.zeros(slots), dist_reduce_fx="sum")

    def update(self, preds: Tensor, target: Tensor) -> None:
        """Accumulate the errors of ``preds`` against ``target`` (same shape, newtons)."""
        if preds.shape != target.shape:
            raise ValueError(f"preds {tuple(preds.shape)} and target {tuple(target.shape)} differ in shape")
        dtype = self.sum_abs.dtype
        preds, target = preds.reshape(-1).to(dtype), target.reshape(-1).to(dtype)
        signed = preds - target
        err = signed.abs()
        magnitude = target.abs()
        idx = torch.bucketize(magnitude, self.edges.to(device=target.device, dtype=dtype), right=True)
        self.count.index_add_(0, idx, torch.ones_like(err))
        self.sum_abs.index_add_(0, idx, err)
        self.sum_sq.index_add_(0, idx, err * err)
        self.sum_signed.index_add_(0, idx, signed)
        self.sum_directed.index_add_(0, idx, torch.sign(target) * signed)
        self.sum_abs_ref.index_add_(0, idx, magnitude)

    def compute(self) -> Tensor:
        """Rows ``(n, mae, std, bias, mean_abs_force, relative_bias)`` for underflow, each bin, overflow."""
        n = self.count
        safe = n.clamp(min=1)
        mae = self.sum_abs / safe
        var = (self.sum_sq / safe - mae * mae).clamp(min=0)
        bias = self.sum_signed / safe
        mean_abs_force = self.sum_abs_ref / safe
        no_force = self.sum_abs_ref <= 0
        magnitude = torch.where(no_force, torch.ones_like(mean_abs_force), mean_abs_force)
        relative = (self.sum_directed / safe) / magnitude
        nan = torch.full_like(mae, float("nan"))
        empty = n == 0
        columns = [mae, var.sqrt(), bias, mean_abs_force]
        return torch.stack(
            [n, *(torch.where(empty, nan, c) for c in columns), torch.where(empty | no_force, nan, relative)],
            dim=1,
        )


class ForceMetrics(MetricCollection):
    """All force metrics of one stage: ``mae``, ``rmse``, ``percent_of_max``, ``pearson_r``, ``per_bin``.

    Use one instance per stage in a LightningModule, ``update(pred, target)`` with forces in newtons
    (any matching shapes; they are flattened), then ``compute_dict()`` for the JSON summary or
    ``compute_scalars()`` for ``log_dict``; ``reset()`` between epochs. Under DDP every value (``n`` too)
    is over all ranks' samples: torchmetrics syncs the states on ``compute``.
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
        """Samples accumulated so far, over every DDP rank: the synced bin counts (a collective when a
        process group is up, so every rank asks, as it does for the other metrics)."""
        per_bin = self["per_bin"]
        distributed = torch.distributed.is_available() and torch.distributed.is_initialized()
        if per_bin.update_count == 0 and not distributed:
            return 0
        return int(per_bin.compute()[:, 0].sum().item())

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
    has (near-)zero variance or fewer than two samples, and every statistic of empty bins. ``per_bin``
    lists every regular bin ``[lo, hi)`` (empty ones with ``n = 0``), plus, only when non-empty, an
    underflow bin (``lo = None``) and an overflow bin (``hi = None``) for references outside the edges.
    Each entry has the keys :data:`BIN_KEYS`: ``lo, hi, n``; ``mae`` and ``std`` (population standard
    deviation) of the absolute error; ``bias`` = mean(pred − ref) in newtons; ``mean_abs_force`` =
    mean(|ref|); ``relative_bias`` = mean(sign(ref)·(pred − ref)) / mean(|ref|), negative when the
    model under-reaches the bin's forces (``None`` when every reference in the bin is 0 N). See
    :class:`ForceBinStats` for the sign convention (presses are negative forces).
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
        entry: dict[str, Any] = {"lo": lo, "hi": hi, "n": count}
        for j, key in enumerate(BIN_COLUMNS[1:], start=1):
            entry[key] = _float_or_none(rows[i][j]) if rows and count else None
        per_bin.append(entry)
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
