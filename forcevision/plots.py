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
    """Reference and predicted force against frame, one panel per recording (Fig. 1A)."""
    chosen = [r for r in rows if r["split"] == split]
    names = list(dict.fromkeys(r["recording"] for r in chosen))[:max_recordings]
    fig, axes = plt.subplots(len(names) or 1, 1, figsize=(8, 2.4 * max(len(names), 1)), squeeze=False)
    for ax, name in zip(axes[:, 0], names, strict=False):
        sel = sorted((r for r in chosen if r["recording"] == name), key=lambda r: int(r["frame"]))
        frames = [int(r["frame"]) for r in sel]
        ax.plot(frames, [float(r["reference"]) for r in sel], label="reference", lw=1.5)
        ax.plot(frames, [float(r["prediction"]) for r in sel], label="prediction", lw=1.0)
        ax.set_title(f"{name} ({split})", fontsize=9)
        ax.set_ylabel("force (N)")
    axes[-1, 0].set_xlabel("frame")
    axes[0, 0].legend(loc="lower left", fontsize=8)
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


def per_bin_error(per_bin: Sequence[Mapping[str, Any]], title: str = "") -> Figure:
    """MAE and std of the absolute error per |force| bin (Fig. 6)."""
    bins = [b for b in per_bin if b.get("n")]
    labels = [
        f"{b['lo'] if b['lo'] is not None else '−∞':g}–{b['hi'] if b['hi'] is not None else '∞'}"
        for b in bins
    ]
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.bar(labels, [b["mae"] for b in bins], yerr=[b["std"] for b in bins], capsize=3)
    for i, b in enumerate(bins):
        ax.annotate(
            f"n={b['n']}",
            (i, 0),
            ha="center",
            va="bottom",
            fontsize=7,
            xytext=(0, 2),
            textcoords="offset points",
        )
    ax.set_xlabel("|reference force| bin (N)")
    ax.set_ylabel("MAE ± std (N)")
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
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
        plt.close(fig)
    return path
