"""The paper's figures from run outputs: force over time (Fig. 1A), correlation (Fig. 5A/B), MAE against
epoch (Fig. 5C/D) and per-bin error (Fig. 6). Each function takes plain data and returns a Figure."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402


def force_over_time(
    rows: Sequence[Mapping[str, Any]], split: str = "test", max_recordings: int = 4
) -> Figure:
    """Reference and predicted force against frame, one panel per recording (Fig. 1A); the calibrated
    prediction interval as a band where the rows carry one."""
    chosen = [r for r in rows if r["split"] == split]
    names = list(dict.fromkeys(r["recording"] for r in chosen))[:max_recordings]
    fig, axes = plt.subplots(len(names) or 1, 1, figsize=(8, 2.4 * max(len(names), 1)), squeeze=False)
    for ax, name in zip(axes[:, 0], names, strict=False):
        sel = sorted((r for r in chosen if r["recording"] == name), key=lambda r: int(r["frame"]))
        frames = [int(r["frame"]) for r in sel]
        if sel and "lower" in sel[0]:  # the calibrated interval as a band (infinite bounds are not drawn)
            lower = np.array([float(r["lower"]) for r in sel])
            upper = np.array([float(r["upper"]) for r in sel])
            finite = np.isfinite(lower) & np.isfinite(upper)
            ax.fill_between(
                frames,
                np.where(finite, lower, np.nan),
                np.where(finite, upper, np.nan),
                alpha=0.25,
                lw=0,
                label="interval",
                color="tab:orange",
            )
        ax.plot(frames, [float(r["reference"]) for r in sel], label="reference", lw=1.5)
        ax.plot(frames, [float(r["prediction"]) for r in sel], label="prediction", lw=1.0)
        ax.set_title(f"{name} ({split})", fontsize=9)
        ax.set_ylabel("force (N)")
    axes[-1, 0].set_xlabel("frame")
    axes[0, 0].legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig


def alarm_timeline(
    rows: Sequence[Mapping[str, Any]], split: str, threshold: float, max_recordings: int = 4
) -> Figure:
    """|F| reference and predicted against time with the alarm threshold; true over-threshold frames shaded
    below the axis and predicted ones above it, so late, missed and false alarms show at a glance."""
    chosen = [r for r in rows if r["split"] == split]
    names = list(dict.fromkeys(r["recording"] for r in chosen))[:max_recordings]
    fig, axes = plt.subplots(len(names) or 1, 1, figsize=(8, 2.2 * max(len(names), 1)), squeeze=False)
    for ax, name in zip(axes[:, 0], names, strict=False):
        sel = sorted((r for r in chosen if r["recording"] == name), key=lambda r: int(r["frame"]))
        t = (np.array([int(r["t"]) for r in sel]) - int(sel[0]["t"])) / 1e9
        ref = np.abs([float(r["reference"]) for r in sel])
        pred = np.abs([float(r["prediction"]) for r in sel])
        ax.plot(t, ref, lw=1.4, label="|reference|")
        ax.plot(t, pred, lw=1.0, label="|prediction|")
        ax.axhline(threshold, color="k", ls="--", lw=0.8, label=f"threshold {threshold:g} N")
        top = max(float(ref.max()), float(pred.max()), threshold) * 1.05
        ax.fill_between(
            t, 0, top, where=ref >= threshold, color="tab:blue", alpha=0.12, lw=0, label="true excess"
        )
        ax.fill_between(t, 0, top, where=pred >= threshold, color="tab:red", alpha=0.12, lw=0, label="alarm")
        ax.set_title(f"{name} ({split})", fontsize=9)
        ax.set_ylabel("|force| (N)")
    axes[-1, 0].set_xlabel("time (s)")
    axes[0, 0].legend(loc="upper left", fontsize=7, ncol=3)
    fig.tight_layout()
    return fig


def correlation(rows: Sequence[Mapping[str, Any]], split: str = "test", r: float | None = None) -> Figure:
    """Predicted against reference force with the identity line and Pearson r (Fig. 5A/B)."""
    chosen = [row for row in rows if row["split"] == split]
    ref = np.array([float(row["reference"]) for row in chosen])
    pred = np.array([float(row["prediction"]) for row in chosen])
    fig, ax = plt.subplots(figsize=(4.2, 4.2))
    ax.scatter(ref, pred, s=6, alpha=0.6)
    if len(ref):
        lo, hi = float(min(ref.min(), pred.min())), float(max(ref.max(), pred.max()))
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
    ax.set_xlabel("reference force (N)")
    ax.set_ylabel("predicted force (N)")
    ax.set_title(f"{split}: r = {r:.3f}" if r is not None else split, fontsize=9)
    fig.tight_layout()
    return fig


def _bin_label(lo: float | None, hi: float | None) -> str:
    return f"{'−∞' if lo is None else format(lo, 'g')}–{'∞' if hi is None else format(hi, 'g')}"


def per_bin_error(per_bin: Sequence[Mapping[str, Any]], title: str = "") -> Figure:
    """MAE ± std of the absolute error per |force| bin (Fig. 6), beside the signed bias per bin.

    ``per_bin`` is a ``metrics.json`` ``per_bin`` list; empty bins are skipped. When the entries carry
    ``bias`` (mean prediction − reference, N), a second bar per bin shows it around a zero line,
    annotated with ``relative_bias`` as a percentage (signed error along the force direction ÷ the
    bin's mean |force|; negative = the model under-reaches that bin's forces) and ``mean_abs_force``. Entries
    without ``bias`` (older metrics files) give the MAE bars alone. ``n`` is written under each bin.
    """
    bins = [b for b in per_bin if b.get("n")]
    labels = [f"{_bin_label(b.get('lo'), b.get('hi'))}\nn={b['n']}" for b in bins]
    show_bias = bool(bins) and all(b.get("bias") is not None for b in bins)
    x = np.arange(len(bins), dtype=float)
    width = 0.4 if show_bias else 0.8
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(bins) + 1.5), 3.4 if show_bias else 3.0))
    mae = [b["mae"] if b.get("mae") is not None else np.nan for b in bins]
    std = [b["std"] if b.get("std") is not None else 0.0 for b in bins]
    ax.bar(
        x - width / 2 if show_bias else x,
        mae,
        width=width,
        yerr=std,
        capsize=3,
        color="tab:blue",
        label="MAE ± std",
    )
    if show_bias:
        bias = [float(b["bias"]) for b in bins]
        ax.bar(x + width / 2, bias, width=width, color="tab:red", alpha=0.85, label="bias (pred − ref)")
        ax.axhline(0.0, color="k", lw=0.8)
        for i, b in enumerate(bins):
            rel, mean_abs = b.get("relative_bias"), b.get("mean_abs_force")
            parts = [
                f"rel {rel:+.0%}" if rel is not None else None,
                f"mean |F| {mean_abs:.3g} N" if mean_abs is not None else None,
            ]
            text = "\n".join(p for p in parts if p)
            if not text:
                continue
            up = bias[i] >= 0
            ax.annotate(
                text,
                (x[i] + width / 2, bias[i]),
                ha="center",
                va="bottom" if up else "top",
                fontsize=6,
                xytext=(0, 2 if up else -2),
                textcoords="offset points",
            )
        ax.legend(fontsize=7, loc="upper left")
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo - 0.12 * (hi - lo), hi + 0.18 * (hi - lo))  # room for the annotations
    ax.set_xticks(x, labels)
    ax.set_xlabel("|reference force| bin (N)")
    ax.set_ylabel("MAE ± std, bias (N)" if show_bias else "MAE ± std (N)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def mae_against_epoch(curves: Mapping[str, Sequence[tuple[int, float]]], split: str = "test") -> Figure:
    """MAE against epoch for each compared model (Fig. 5C/D)."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, points in sorted(curves.items()):
        if points:
            epochs, mae = zip(*points, strict=True)
            ax.plot(epochs, mae, label=name)
    ax.set_xlabel("epoch")
    ax.set_ylabel(f"{split} MAE (N)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def save(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Write a figure as PNG (temporary name, then rename) and close it."""
    import os

    from forcevision.utils.outputs import sibling_tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = sibling_tempfile(path, suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
        plt.close(fig)
    return path
