"""Prediction intervals: split-conformal calibration that wraps any head, and how well intervals cover.

A point estimate says nothing about how far off it may be. Split-conformal calibration (Vovk et al.;
Lei et al. 2018) turns held-out residuals into an interval with a finite-sample coverage guarantee for
exchangeable data: with n calibration scores s_i and miscoverage alpha, the half-width is the
ceil((n + 1)(1 - alpha)) / n empirical quantile of the scores. It wraps any head:

- ``absolute``: s = |y - ŷ|, interval ŷ ± q (any point head);
- ``magnitude``: s = |y - ŷ| / (1 + |ŷ| / s0), interval ŷ ± q (1 + |ŷ| / s0) (any point head; errors grow
  with the force, and a val block of large presses then no longer widens the interval at rest);
- ``mondrian``: s = |y - ŷ| with one threshold per bin of the predicted |ŷ| (Mondrian, class-conditional
  conformal, Vovk et al. 2003), interval ŷ ± q_bin (any point head). The bin edges come from the training
  forces alone (:func:`otsu_edge`: the rest / contact split of log(1 + |F|)), so a test block that holds
  another mix of rest and contact frames than the val block no longer moves the coverage;
- ``scaled``: s = |y - ŷ| / σ̂ with a head's predicted scale σ̂ (a Gaussian head), interval ŷ ± q σ̂;
- ``quantile``: s = max(lo - y, y - hi) for a head's quantiles (conformalised quantile regression,
  Romano et al. 2019), interval [lo - q, hi + q].

The calibration set is the validation split (with ``intervals.calibrate_on=crossfit`` pooled with the
training split's out-of-fold residuals, forcevision/runner/crossfit.py), never test. Frames of a video are not
exchangeable (a blocked split moves in time), so the guarantee is approximate there; the coverage actually
reached on the test split is what we report.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, MutableMapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "KINDS",
    "Conformal",
    "calibrate_rows",
    "conformal_quantile",
    "interval_metrics",
    "otsu_edge",
    "rest_contact_edges",
]

KINDS = ("absolute", "magnitude", "mondrian", "scaled", "quantile")


def conformal_quantile(scores: np.ndarray, alpha: float) -> float:
    """The split-conformal threshold: the ceil((n+1)(1-alpha))-th smallest score (inf if n is too small)."""
    scores = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"intervals.alpha must be in (0, 1), got {alpha}")
    if not np.all(np.isfinite(scores)):
        raise ValueError("conformal_quantile: the calibration scores hold NaN or Inf")
    n = len(scores)
    rank = math.ceil((n + 1) * (1.0 - alpha))
    return float("inf") if rank > n or n == 0 else float(scores[rank - 1])


def otsu_edge(forces: np.ndarray) -> float:
    """The force (N) that best splits |forces| into two classes (rest and contact): Otsu's threshold, the
    1-D two-means split minimising the within-class variance, taken on log(1 + |F|) (the rest forces of a
    few newtons and the presses of tens are then comparable spreads). No constant to tune."""
    x = np.sort(np.log1p(np.abs(np.asarray(forces, np.float64).ravel())))
    if len(x) < 2 or not np.all(np.isfinite(x)) or x[0] == x[-1]:
        raise ValueError("otsu_edge: needs at least two distinct finite training forces")
    n = np.arange(1, len(x))  # split after the n-th smallest: classes x[:n] and x[n:]
    total, total_sq = np.cumsum(x), np.cumsum(x * x)
    within = (total_sq[:-1] - total[:-1] ** 2 / n) + (
        (total_sq[-1] - total_sq[:-1]) - (total[-1] - total[:-1]) ** 2 / (len(x) - n)
    )
    within[x[1:] == x[:-1]] = np.inf  # a split between equal values is no split
    i = int(np.argmin(within))
    return float(np.expm1(0.5 * (x[i] + x[i + 1])))


def rest_contact_edges(forces: np.ndarray) -> list[float]:
    """Mondrian's default |ŷ| bin edges (N) from the training forces: ``[otsu_edge(forces)]``, or ``[]`` (one
    bin, the pooled threshold) where every |F| is the same finite value and so no rest / contact split
    exists (non-finite or missing forces stay :func:`otsu_edge`'s error)."""
    magnitudes = np.abs(np.asarray(forces, np.float64).ravel())
    if len(magnitudes) and np.isfinite(magnitudes).all() and magnitudes.min() == magnitudes.max():
        return []
    return [otsu_edge(forces)]


_BIN_FIELDS = ("bin_edges", "bin_q", "bin_n")


def _bins(prediction: np.ndarray, edges: Sequence[float]) -> np.ndarray:
    """The Mondrian bin of each prediction: the number of ``edges`` at or below |ŷ|."""
    return np.digitize(np.abs(np.asarray(prediction, np.float64)), np.asarray(edges, np.float64))


@dataclass(frozen=True)
class Conformal:
    """A fitted split-conformal calibration: ``kind``, the nominal ``coverage`` and the threshold ``q``."""

    kind: str
    coverage: float
    q: float
    n_calibration: int
    #: kind ``magnitude``: the force scale s0 (N) of the score |y − ŷ| / (1 + |ŷ| / s0)
    magnitude_n: float | None = None
    #: kind ``mondrian``: the |ŷ| edges (N, ascending) of the bins and each bin's threshold and frame count;
    #: a bin with too few calibration frames for its own threshold takes the pooled ``q``
    bin_edges: tuple[float, ...] | None = None
    bin_q: tuple[float, ...] | None = None
    bin_n: tuple[int, ...] | None = None

    @classmethod
    def fit(
        cls,
        reference: np.ndarray,
        prediction: np.ndarray,
        coverage: float = 0.9,
        scale: np.ndarray | None = None,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
        magnitude_n: float | None = None,
        bin_edges: Sequence[float] | None = None,
    ) -> Conformal:
        """Calibrate on held-out frames; the kind follows from what the head gives (scale, quantiles, or
        neither: then ``magnitude_n`` s0 > 0 widens the interval with the predicted force, 1 + |ŷ| / s0, or
        ``bin_edges`` (N) give one threshold per bin of |ŷ|)."""
        y, yhat = np.asarray(reference, np.float64), np.asarray(prediction, np.float64)
        if y.shape != yhat.shape:
            raise ValueError(f"Conformal.fit: reference {y.shape} and prediction {yhat.shape} differ")
        if lower is not None and upper is not None:
            kind, scores = "quantile", np.maximum(np.asarray(lower) - y, y - np.asarray(upper))
        elif scale is not None:
            kind, scores = "scaled", np.abs(y - yhat) / np.maximum(np.asarray(scale, np.float64), 1e-12)
        elif magnitude_n is not None:
            if not magnitude_n > 0:
                raise ValueError(f"intervals.magnitude_n must be a positive force (N), got {magnitude_n}")
            kind, scores = "magnitude", np.abs(y - yhat) / (1.0 + np.abs(yhat) / magnitude_n)
        elif bin_edges is not None:
            return cls._fit_mondrian(y, yhat, coverage, bin_edges)
        else:
            kind, scores = "absolute", np.abs(y - yhat)
        q = conformal_quantile(scores, 1.0 - coverage)
        return cls(
            kind=kind,
            coverage=float(coverage),
            q=q,
            n_calibration=int(len(y)),
            magnitude_n=None if kind != "magnitude" else float(magnitude_n),
        )

    @classmethod
    def _fit_mondrian(
        cls, y: np.ndarray, yhat: np.ndarray, coverage: float, bin_edges: Sequence[float]
    ) -> Conformal:
        """Kind ``mondrian``: the split-conformal threshold of |y − ŷ| within each bin of |ŷ| (the pooled
        threshold for a bin with too few frames for its own)."""
        edges = tuple(float(e) for e in bin_edges)  # none: one bin, the pooled threshold
        if not np.all(np.isfinite(edges)) or np.any(np.diff(edges) <= 0):
            raise ValueError(f"intervals.bins: edges must be finite, ascending forces (N), got {list(edges)}")
        scores, bins = np.abs(y - yhat), _bins(yhat, edges)
        pooled = conformal_quantile(scores, 1.0 - coverage)
        per_bin = [conformal_quantile(scores[bins == b], 1.0 - coverage) for b in range(len(edges) + 1)]
        return cls(
            kind="mondrian",
            coverage=float(coverage),
            q=pooled,
            n_calibration=int(len(y)),
            bin_edges=edges,
            bin_q=tuple(pooled if math.isinf(t) else t for t in per_bin),
            bin_n=tuple(int(np.sum(bins == b)) for b in range(len(edges) + 1)),
        )

    def interval(
        self,
        prediction: np.ndarray,
        scale: np.ndarray | None = None,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (N) around ``prediction``, from the same head outputs as at calibration."""
        yhat = np.asarray(prediction, np.float64)
        if self.kind == "quantile":
            if lower is None or upper is None:
                raise ValueError(
                    "Conformal.interval: a quantile calibration needs the head's lower and upper"
                )
            return np.asarray(lower) - self.q, np.asarray(upper) + self.q
        if self.kind == "scaled":
            if scale is None:
                raise ValueError("Conformal.interval: a scaled calibration needs the head's scale")
            half = self.q * np.asarray(scale, np.float64)
            return yhat - half, yhat + half
        if self.kind == "magnitude":
            half = self.q * (1.0 + np.abs(yhat) / float(self.magnitude_n))
            return yhat - half, yhat + half
        if self.kind == "mondrian":
            half = np.asarray(self.bin_q, np.float64)[_bins(yhat, self.bin_edges or ())]
            return yhat - half, yhat + half
        return yhat - self.q, yhat + self.q

    def to_dict(self) -> dict[str, Any]:
        """Plain values (for metrics.json and the checkpoint's hyper-parameters; tuples as lists, and the bin
        fields only for kind ``mondrian``)."""
        values = asdict(self)
        if self.kind != "mondrian":
            return {k: v for k, v in values.items() if k not in _BIN_FIELDS}
        return {k: list(v) if k in _BIN_FIELDS else v for k, v in values.items()}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> Conformal:
        """The inverse of :meth:`to_dict`; an unknown kind is an error naming it."""
        if values.get("kind") not in KINDS:
            raise ValueError(
                f"intervals: unknown calibration kind {values.get('kind')!r}; valid: {', '.join(KINDS)}"
            )
        magnitude = values.get("magnitude_n")

        def floats(key: str, kind: type = float) -> tuple | None:
            got = values.get(key)
            return None if got is None else tuple(kind(v) for v in got)

        fitted = cls(
            str(values["kind"]),
            float(values["coverage"]),
            float(values["q"]),
            int(values["n_calibration"]),
            None if magnitude is None else float(magnitude),
            floats("bin_edges"),
            floats("bin_q"),
            floats("bin_n", int),
        )
        if fitted.kind == "mondrian" and (
            fitted.bin_edges is None or len(fitted.bin_q or ()) != len(fitted.bin_edges) + 1
        ):
            raise ValueError("intervals: a mondrian calibration needs bin_edges and one bin_q per bin")
        return fitted


def interval_metrics(
    reference: np.ndarray, lower: np.ndarray, upper: np.ndarray, bin_width: float | None = None
) -> dict[str, Any]:
    """Empirical coverage (share of frames inside [lower, upper]) and the mean and median width (N); with
    ``bin_width`` (N) also ``per_bin``: the same per bin of the reference |F| (a marginal 90 % can hide
    intervals too wide at rest and too narrow in contact), one entry per bin that holds frames."""
    y = np.asarray(reference, np.float64)
    lo, hi = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
    inside = (y >= lo) & (y <= hi)
    width = hi - lo
    out: dict[str, Any] = {
        "coverage": float(inside.mean()) if len(y) else float("nan"),
        "mean_width": float(width.mean()) if len(y) else float("nan"),
        "median_width": float(np.median(width)) if len(y) else float("nan"),
        "n": int(len(y)),
    }
    if bin_width is not None:
        if not bin_width > 0:
            raise ValueError(f"interval_metrics: bin_width must be a positive force (N), got {bin_width}")
        bins = np.floor(np.abs(y) / bin_width).astype(np.int64)
        out["per_bin"] = [
            {
                "lo": float(b * bin_width),
                "hi": float((b + 1) * bin_width),
                "n": int(np.sum(bins == b)),
                "coverage": float(inside[bins == b].mean()),
                "mean_width": float(width[bins == b].mean()),
            }
            for b in np.unique(bins)
        ]
    return out


def calibrate_rows(
    rows: Sequence[MutableMapping[str, Any]],
    coverage: float,
    calibration_split: str = "val",
    magnitude_n: float | None = None,
    extra: Sequence[Mapping[str, Any]] = (),
    bin_edges: Sequence[float] | None = None,
    bin_width: float | None = None,
) -> tuple[Conformal | None, dict[str, dict[str, Any]]]:
    """Calibrate on the ``calibration_split`` rows of prediction rows (split, reference, prediction and,
    where the head gives them, scale or lower/upper) pooled with the ``extra`` calibration rows (cross-fitted
    out-of-fold predictions, forcevision/runner/crossfit.py), with ``magnitude_n`` or ``bin_edges`` as in
    :meth:`Conformal.fit`; write ``lower``/``upper`` into every row of ``rows``;
    return the calibration and each split's coverage and width, per |F| bin of ``bin_width`` N too where
    given (None and {} when there is nothing to calibrate on)."""

    def column(split_rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray | None:
        if not split_rows or key not in split_rows[0]:
            return None
        return np.array([float(r[key]) for r in split_rows])

    calib = [r for r in rows if r["split"] == calibration_split] + list(extra)
    if len(calib) == 0:
        return None, {}
    fitted = Conformal.fit(
        column(calib, "reference"),
        column(calib, "prediction"),
        coverage,
        scale=column(calib, "scale"),
        lower=column(calib, "lower_raw"),
        upper=column(calib, "upper_raw"),
        magnitude_n=magnitude_n,
        bin_edges=bin_edges,
    )
    report: dict[str, dict[str, Any]] = {}
    for split in dict.fromkeys(r["split"] for r in rows):
        split_rows = [r for r in rows if r["split"] == split]
        lo, hi = fitted.interval(
            column(split_rows, "prediction"),
            scale=column(split_rows, "scale"),
            lower=column(split_rows, "lower_raw"),
            upper=column(split_rows, "upper_raw"),
        )
        for row, a, b in zip(split_rows, lo, hi, strict=True):
            row["lower"], row["upper"] = f"{a:.6f}", f"{b:.6f}"
        report[split] = interval_metrics(column(split_rows, "reference"), lo, hi, bin_width)
    return fitted, report
