"""Press by press: does anything a frame shows order the shared real sample's presses by their force?

The blocked split of gao2018-liver-1-1 trains on ~6 presses and tests on 3 others. A vision model can only
transfer if what a press looks like grows with its force the same way in training and test presses. This
script finds every press (a contiguous stretch with |F| > ``--contact`` N), and at each press's peak frame
measures what the models read, each against the recording's rest state fitted on the training frames
(no label read): the depth displacement (glitches repaired, forcevision/data/quality.py) as displaced
volume and as its 99th percentile, the deformation histogram's displaced volume per pixel (the dh_tcn
encoder's input summary), and the mean absolute change of the image against the rest image (what
``rgb_change`` hands EfficientNet). Beside these whole-frame measures it reads the tissue where the tool
presses it (forcevision/data/local_deformation.py): the instruments' tips are located and tracked on the
depth frames alone (forcevision/data/shaft_tips.py; rest surface from the training frames), the pressing
tool is the one whose shaft ends lowest over the tissue, and around its tip it measures the radial profile
of the displacement (tissue pixels only: the tool and spots the rest depth holds a tool on are left out),
the annulus median, the 90th percentile and displaced volume in a 25 mm disc, and the image's change in
the same disc (depth pixels mapped into the RGB frame by ``--rgb-map``). It prints one row per press and
the Spearman rank correlation of each measure with the peak force over all presses and over the training
presses alone.

Run: ``python scripts/real_presses.py [--root ../shared/data/gao2018-liver-1-1]`` (about 40 s).
docs/results.md quotes its table.
"""

from __future__ import annotations

import argparse

import numpy as np
from hydra import compose, initialize_config_dir

from forcevision.config.components import register_component_configs, to_container
from forcevision.data.deformation import deformation_inputs, fit_rest_depths
from forcevision.data.local_deformation import (
    LOCAL_FEATURES,
    WINDOW_MM,
    frame_view,
    image_change,
    local_measures,
)
from forcevision.data.quality import handle_depth_glitches
from forcevision.data.recording import Recording
from forcevision.data.shaft_tips import ShaftTips, locate_shaft_tips, pressing_tool
from forcevision.data.view_registration import DepthToRgb, depth_to_rgb
from forcevision.lit.datamodule import ForceDataModule
from forcevision.runner.finetune import per_frame_targets
from forcevision.utils.paths import config_dir

SPLITS = ("train", "val", "test")
#: depth → RGB pixel map of the real sample (scale, tx, ty), fitted by eye on overlays of the tools' depth
#: pixels and of the rest depth's checkerboard squares on the RGB frames (no search found it: see
#: forcevision/data/view_registration.py)
GAO2018_DEPTH_TO_RGB = (1.65, -13.0, -8.0)
#: local measures printed (of LOCAL_FEATURES) and their column names
LOCAL_COLUMNS = {
    "ring_0_5_mm": "ring 0–5 mm (mm)",
    "ring_5_10_mm": "ring 5–10 (mm)",
    "ring_10_15_mm": "ring 10–15 (mm)",
    "ring_15_20_mm": "ring 15–20 (mm)",
    "ring_20_30_mm": "ring 20–30 (mm)",
    "annulus_mm": "annulus 7–12 (mm)",
    "p90_mm": "disc p90 (mm)",
    "volume_cm3": "disc volume (cm³)",
}


def presses(force: np.ndarray, contact: float) -> list[tuple[int, int]]:
    """(first, last) frame of every contiguous stretch with |F| > ``contact``."""
    inside = np.abs(force) > contact
    edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(np.int8), 0]))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def ranks(values: np.ndarray) -> np.ndarray:
    """Ranks from 0, ties given their mean rank (the p99 displacement is in whole millimetres)."""
    order = np.argsort(values, kind="stable")
    rank = np.empty(len(values))
    rank[order] = np.arange(len(values), dtype=np.float64)
    for value in np.unique(values):
        tied = values == value
        rank[tied] = rank[tied].mean()
    return rank


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation (Pearson's r of the tie-averaged ranks)."""
    return float(np.corrcoef(ranks(a), ranks(b))[0, 1])


def load_sample(root: str) -> tuple[Recording, dict[str, np.ndarray]]:
    """The real sample, glitches repaired, rest depth and image fitted on the blocked split's training
    frames: (recording, frames per split)."""
    register_component_configs()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["data=gao2018", f"data.root={root}"])
    dm = ForceDataModule(to_container(cfg.data), 7, 7, ("deformation",), seed=0)
    dm.setup()
    (rec,) = dm.recordings
    rec, _ = handle_depth_glitches(rec, action="repair")
    frames = {s: per_frame_targets(dm.splits[s]).get(0, np.array([], np.int64)) for s in SPLITS}
    fit_rest_depths([rec], {0: frames["train"]}, images=True)
    return rec, frames


def whole_frame(rec: Recording, peak: int) -> dict[str, float]:
    """The whole-frame measures of frame ``peak`` against the rest state."""
    disp_mm, valid = deformation_inputs(rec, np.array([peak]))[0] * np.array([1000.0, 1.0])[:, None, None]
    pushed = disp_mm[(valid > 0) & (disp_mm > 2.0)]
    centres = np.clip(disp_mm[valid > 0], -20.0, 10.0)  # the histogram's range, mm
    change = np.abs(rec.rgb[peak].astype(np.float32) - rec.rest_rgb.astype(np.float32)).mean()
    return {
        "volume > 2 mm (mm·px)": float(pushed.sum()),
        "p99 displacement (mm)": float(np.percentile(disp_mm[valid > 0], 99)),
        "histogram volume (mm/px)": float(centres.mean()),
        "image |Δ| (grey levels)": float(change),
    }


def local(rec: Recording, tips: ShaftTips, to_rgb: DepthToRgb, peak: int) -> dict[str, float | str]:
    """The local measures of frame ``peak`` at the pressing tool's tip, and the annulus and volume at
    whichever located tip reads more (the pressing tool may be misjudged); NaN when no tip is located."""
    k = rec.intrinsics
    scale = np.float32(rec.depth_scale)
    depth_m = rec.depth[peak].astype(np.float32) * scale
    view = frame_view(depth_m, rec.rest_depth.astype(np.float32) * scale, tips.rest, 0.5 * (k.fx + k.fy))
    tool = int(pressing_tool(tips)[peak])
    names = [*LOCAL_COLUMNS.values(), "disc image |Δ|", "annulus, either tip", "volume, either tip"]
    if tool < 0:
        return {"tool": "—", **{name: float("nan") for name in names}}
    at = {
        j: dict(zip(LOCAL_FEATURES, local_measures(view, tips.pixels[peak, j]), strict=True))
        for j in np.flatnonzero(tips.located[peak])
    }
    tip = tips.pixels[peak, tool]
    row: dict[str, float | str] = {"tool": f"{tool} ({tip[0]:.0f}, {tip[1]:.0f})"}
    row.update({name: at[tool][key] for key, name in LOCAL_COLUMNS.items()})
    radius_rgb = WINDOW_MM / view.mm_per_px(tip) * to_rgb.scale
    row["disc image |Δ|"] = image_change(rec.rgb[peak], rec.rest_rgb, to_rgb(tip), radius_rgb)
    row["annulus, either tip"] = float(np.nanmax([v["annulus_mm"] for v in at.values()]))
    row["volume, either tip"] = float(np.nanmax([v["volume_cm3"] for v in at.values()]))
    return row


def _cell(value: object) -> str:
    return f"{value:.2f}" if isinstance(value, float) else str(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", default="../shared/data/gao2018-liver-1-1")
    parser.add_argument(
        "--contact", type=float, default=3.0, help="|F| (N) above which a frame is in a press"
    )
    parser.add_argument(
        "--rgb-map",
        default=",".join(f"{x:g}" for x in GAO2018_DEPTH_TO_RGB),
        help="depth → RGB pixel map 'scale,tx,ty' (the real sample's by default)",
    )
    args = parser.parse_args()
    rec, frames = load_sample(args.root)
    tips = locate_shaft_tips(rec, n_tools=2, rest_frames=frames["train"])
    to_rgb = depth_to_rgb(rec, [float(x) for x in args.rgb_map.split(",")])
    print(
        f"tips located (vision only) in {tips.frames_located}/{len(rec)} frames; per tool "
        f"{tips.located.sum(axis=0).tolist()} (detected in the frame itself {tips.measured.sum(axis=0).tolist()})"
    )
    split_of = {int(f): s for s in SPLITS for f in frames[s]}
    force = np.asarray(rec.target, dtype=np.float64)
    rows = []
    for first, last in presses(force, args.contact):
        peak = first + int(np.argmax(np.abs(force[first : last + 1])))
        rows.append(
            {
                "frames": f"{first}–{last}",
                "split": split_of.get(peak, "gap"),
                "peak |F| (N)": abs(force[peak]),
                **whole_frame(rec, peak),
                **local(rec, tips, to_rgb, peak),
            }
        )
    keys = list(rows[0])
    measures = [k for k in keys[3:] if k != "tool"]
    for part in (keys[: 3 + 4], keys[:3] + keys[3 + 4 :]):  # whole-frame, then local
        print(" | ".join(part))
        for row in rows:
            print(" | ".join(_cell(row[k]) for k in part))
    peak = np.array([r["peak |F| (N)"] for r in rows])
    train = np.array([r["split"] == "train" for r in rows])
    for key in measures:
        values = np.array([r[key] for r in rows], dtype=np.float64)
        ok = np.isfinite(values)
        print(
            f"Spearman ρ(peak |F|, {key}): all {int(ok.sum())} presses {spearman(peak[ok], values[ok]):+.2f}, "
            f"training presses ({int((train & ok).sum())}) {spearman(peak[train & ok], values[train & ok]):+.2f}"
        )


if __name__ == "__main__":
    main()
