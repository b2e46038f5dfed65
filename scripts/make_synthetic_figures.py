"""Figures of docs/synthetic.md: frames and depth maps per view, force curves and the hysteresis loop.

Run: ``python scripts/make_synthetic_figures.py`` (writes docs/figures/synthetic_*.png, a few seconds).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from forcevision.synth.generate import generate_recordings  # noqa: E402
from forcevision.synth.physics import hertz_force, qlv_response  # noqa: E402
from forcevision.synth.presets import PRESETS, TOOLS  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures"


def frames_sheet(preset: str) -> Path:
    """RGB and depth of the deepest press of each of the four views."""
    recs = generate_recordings(preset, n_recordings=4, frames=300, seed=0)
    fig, axes = plt.subplots(2, 4, figsize=(9, 4.6))
    for k, r in enumerate(recs):
        i = int(np.argmin(r.target))
        axes[0, k].imshow(r.rgb[i])
        axes[0, k].set_title(
            f"view {r.meta['view']}, {r.meta['tool']}\nframe {i}: {r.target[i]:.0f} N", fontsize=8
        )
        d = np.where(r.depth[i] > 0, r.depth[i], np.nan).astype(float)
        im = axes[1, k].imshow(d, cmap="viridis")
        fig.colorbar(im, ax=axes[1, k], fraction=0.046, label="mm (white: 0 = invalid)")
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    path = OUT / f"synthetic_frames_{preset}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def force_sheet() -> Path:
    """Sensor z force over time for both presets, and force vs indentation loops (liver vs elastic)."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    for preset in ("liver", "phantom"):
        r = generate_recordings(preset, n_recordings=1, frames=300, seed=0)[0]
        axes[0].plot(np.arange(len(r)) / 30, r.target, lw=1, label=preset)
    axes[0].set(
        xlabel="time (s)", ylabel="sensor z force (N)", title="force (rest bias ~ +1.96 N, pressing < 0)"
    )
    axes[0].legend()
    ramp = np.linspace(0, 0.008, 31)
    delta = np.concatenate([ramp, ramp[::-1][1:]])
    p = PRESETS["liver"]
    fe = hertz_force(delta, TOOLS["probe"].tip_radius, p.youngs, p.poisson, p.thickness)
    for label, g, tau in (("liver (QLV)", p.prony_g, p.prony_tau), ("elastic", (), ())):
        f = qlv_response(fe, 1 / 30, g, tau)
        axes[1].plot(delta * 1000, f, label=label)
    axes[1].set(xlabel="indentation (mm)", ylabel="force (N)", title="1 s press, 1 s release: hysteresis")
    axes[1].legend()
    fig.tight_layout()
    path = OUT / "synthetic_force.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def main() -> None:
    """Write all figures and print their paths and sizes."""
    OUT.mkdir(parents=True, exist_ok=True)
    for path in (frames_sheet("liver"), frames_sheet("phantom"), force_sheet()):
        print(f"{path} ({path.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
