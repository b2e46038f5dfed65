"""A synthetic stereo endoscope: the benchmark's RGB camera as the left eye, a second camera beside it.

The right camera is the left one displaced by ``baseline`` along the left camera's x axis (same intrinsics,
same orientation, no distortion: an ideal rectified rig), looking at the same scene, tools and dimples in
every frame. The recordings themselves are byte-identical to :func:`generate_recordings`'s: the right view
(and the true depth on the left camera's pixels) is rendered from the scene that
:func:`generate_recordings` hands to its ``on_scene`` hook. :func:`write_stereo_layout` writes one pair in
the raw layout that ``ingest format=stereo`` reads (docs/data-format.md).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from forcevision.data.formats.stereo_calibration import write_stereo_calibration
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.stereo_depth import StereoCalibration, StereoRig, depth_to_mm
from forcevision.synth.generate import generate_recordings
from forcevision.synth.render import Pose, SurfaceView, shade_tool, tool_patch

__all__ = [
    "DA_VINCI_BASELINE",
    "DEFAULT_BASELINE",
    "StereoPair",
    "generate_stereo_recordings",
    "render_stereo_view",
    "stereo_ingest_options",
    "synthetic_calibration",
    "with_stereo_depth",
    "with_true_depth",
    "write_stereo_layout",
]

#: metres between a da Vinci endoscope's two eyes (it works 5–15 cm from the tissue)
DA_VINCI_BASELINE = 0.005
#: metres between the two eyes here: the da Vinci's 5 mm at ~10 cm scaled to the benchmark's 0.775 m working
#: distance, so the disparities (~45 px) and the depth per pixel of disparity (~2 % of the depth) are an
#: endoscope's. The literal 5 mm gives ~6 px of disparity at 0.775 m: 20-30 mm median depth error
#: (bench/stereo.py)
DEFAULT_BASELINE = 0.04
#: m: a surface point higher than this above the plate belongs to the specimen
SPECIMEN_HEIGHT = 0.001


@dataclass
class StereoPair:
    """One synthetic recording (its ``rgb`` is the left eye), the right eye's frames and the true depth.

    ``right`` uint8 [T, H, W, 3] RGB; ``true_depth`` float32 [T, H, W] metres: the noise-free depth (camera z)
    on the left RGB camera's pixels, what an ideal stereo matcher would give; ``tissue`` bool [T, H, W]: the
    pixels that see the specimen (not the plate, not a tool); ``calibration`` the rig.
    """

    recording: Recording
    right: np.ndarray
    true_depth: np.ndarray
    tissue: np.ndarray
    calibration: StereoCalibration


def synthetic_calibration(rec: Recording, baseline: float = DEFAULT_BASELINE) -> StereoCalibration:
    """The rig of a synthetic recording: its RGB camera twice, the right one ``baseline`` m along +x."""
    fx, fy, cx, cy = (float(v) for v in rec.meta["rgb_intrinsics"])
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    h, w = rec.rgb.shape[1:3]
    t = np.array([-float(baseline), 0.0, 0.0])  # p_right = p_left + T: the right eye sits at +x
    return StereoCalibration(k, np.zeros(5), k.copy(), np.zeros(5), np.eye(3), t, (int(w), int(h)))


def render_stereo_view(
    scene: Any, contacts: Sequence, tools: Sequence, baseline: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right-eye RGB uint8 [n, S, S, 3], the left eye's true depth float32 [n, S, S] (m) and its tissue
    pixels bool [n, S, S] (specimen seen, no tool in front) of a scene.

    ``scene`` is what :func:`generate_recordings` passes to ``on_scene`` (its RGB camera ``cam_c``, pose,
    field and preset); ``contacts`` and ``tools`` are the per-frame lists it renders.
    """
    cam, pose, preset = scene.cam_c, scene.pose, scene.preset
    shift = np.array([float(baseline), 0.0, 0.0])  # the right eye at +x: p_right = p_left − shift
    right_pose = Pose(origin=pose.origin - shift, axes=pose.axes)
    vr = SurfaceView(cam, right_pose, scene.field, preset.specular, preset.shininess)
    vl = scene.vc
    n = len(contacts)
    rgb = np.empty((n, *vr.rgb0.shape), np.uint8)
    rgb[:] = vr.rgb0
    depth = np.empty((n, *vl.z.shape), np.float32)
    depth[:] = vl.z
    tissue = np.empty(depth.shape, bool)
    tissue[:] = scene.field.sample(scene.field.height, vl.x, vl.y) > SPECIMEN_HEIGHT
    for i in range(n):
        c = vr.dimple(list(contacts[i]))
        if c is not None:
            rgb[i][c[0]] = c[2]
        d = vl.dimple(list(contacts[i]), shade=False)
        if d is not None:
            depth[i][d[0]] = d[1]
        for centre, end, tool in tools[i]:
            tl = tool_patch(cam, centre - shift, end - shift, tool.tip_radius, tool.shaft_radius)
            if tl is not None:
                box, tz, nz, on_tip = tl
                mask = np.isfinite(tz)
                img = shade_tool(nz, on_tip, tool.tip_colour, tool.shaft_colour)
                rgb[i][box][mask] = img[mask]
            tl = tool_patch(cam, centre, end, tool.tip_radius, tool.shaft_radius)
            if tl is not None:
                patch = depth[i][tl[0]]
                np.minimum(patch, tl[1], out=patch)
                tissue[i][tl[0]] &= ~np.isfinite(tl[1])
    return rgb, depth, tissue


def generate_stereo_recordings(baseline: float = DEFAULT_BASELINE, **options: Any) -> list[StereoPair]:
    """:func:`generate_recordings` (``options`` are its arguments) plus each recording's right eye and true
    depth, the right camera ``baseline`` metres to the left camera's right."""
    if not 0 < float(baseline) < 1:
        raise ValueError(f"baseline must be in (0, 1) metres, got {baseline}")
    views: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def on_scene(scene: Any, contacts: list, tools: list) -> None:
        views.append(render_stereo_view(scene, contacts, tools, float(baseline)))

    recs = generate_recordings(**options, on_scene=on_scene)
    return [
        StereoPair(rec, right, true, tissue, synthetic_calibration(rec, baseline))
        for rec, (right, true, tissue) in zip(recs, views, strict=True)
    ]


def _write_frames(folder: Path, frames: np.ndarray) -> None:
    folder.mkdir()
    for i, img in enumerate(frames):
        ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR))
        if not ok:
            raise ValueError(f"cannot encode frame {i} for {folder}")
        (folder / f"{i:06d}.png").write_bytes(buf.tobytes())


def _write_robot_files(rec: Recording, root: Path) -> None:
    """kinematics.csv (each tool's tip in metres at the frame times) and camera_from_robot.json."""
    fields = list(rec.meta["state_fields"])
    tools = [f[1:] for f in fields if f[:1] == "x" and f[1:].isdigit()]
    header = ["t_ns", *(f"psm{int(k) + 1}_{a}" for k in tools for a in "xyz")]
    cols = [fields.index(f"{a}{k}") for k in tools for a in "xyz"]
    rows = [
        ",".join([str(int(t)), *(repr(v) for v in row)])
        for t, row in zip(rec.t, rec.state[:, cols].tolist(), strict=True)
    ]
    (root / "kinematics.csv").write_text("\n".join([",".join(header), *rows]) + "\n", encoding="utf-8")
    pose = rec.meta["camera_from_specimen"]
    mat = np.eye(4)
    mat[:3, :3] = np.asarray(pose["axes"], dtype=np.float64).reshape(3, 3).T  # p_cam = origin + axesᵀ p
    mat[:3, 3] = np.asarray(pose["origin"], dtype=np.float64)
    (root / "camera_from_robot.json").write_text(
        json.dumps({"camera_from_robot": mat.tolist()}), encoding="utf-8"
    )


def write_stereo_layout(
    rec: Recording,
    right: np.ndarray,
    out_dir: str | Path,
    calibration: StereoCalibration | None = None,
    *,
    baseline: float = DEFAULT_BASELINE,
    t_unit: str = "m",
) -> Path:
    """Write ``rec`` (left eye) and ``right`` as the raw ``format=stereo`` layout: left/ and right/ PNGs,
    frames.csv, force.csv and stereo.yaml (``calibration``, else the synthetic rig of ``baseline``; ``T`` in
    ``t_unit``, m or mm); with robot state, also kinematics.csv (tool tips, metres, at the frame times) and
    camera_from_robot.json (ingest's ``kinematics.csv=`` and ``calibration=``). Written into a temporary
    sibling folder and renamed into place; returns ``out_dir``."""
    out = Path(out_dir)
    if out.exists():
        raise FileExistsError(f"out_dir: '{out}' exists; give a new folder")
    if right.shape != rec.rgb.shape:
        raise ValueError(f"right: shape {right.shape} differs from the left frames' {rec.rgb.shape}")
    calib = calibration or synthetic_calibration(rec, baseline)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        _write_frames(tmp / "left", rec.rgb)
        _write_frames(tmp / "right", right)
        frames = ["frame,t_ns", *(f"{i},{int(t)}" for i, t in enumerate(rec.t))]
        (tmp / "frames.csv").write_text("\n".join(frames) + "\n", encoding="utf-8")
        rows = [
            "t_ns,fx,fy,fz",
            *(f"{int(t)},{f[0]!r},{f[1]!r},{f[2]!r}" for t, f in zip(rec.t, rec.force.tolist(), strict=True)),
        ]
        (tmp / "force.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
        write_stereo_calibration(calib, tmp / "stereo.yaml", t_unit=t_unit)
        if rec.state is not None and "camera_from_specimen" in rec.meta:
            _write_robot_files(rec, tmp)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def stereo_ingest_options(rec: Recording, source: Path) -> dict[str, Any]:
    """The ``ingest`` arguments that read a :func:`write_stereo_layout` folder back (what a lab would type)."""
    options: dict[str, Any] = {"format": "stereo", "source": str(source), "name": rec.name}
    if (source / "kinematics.csv").is_file():
        options["kinematics"] = {"csv": str(source / "kinematics.csv")}
        options["calibration"] = str(source / "camera_from_robot.json")
    return options


def _with_depth(pair: StereoPair, depth_mm: np.ndarray, source: str, **meta: Any) -> Recording:
    rec = pair.recording
    fx, fy, cx, cy = (float(v) for v in rec.meta["rgb_intrinsics"])
    return replace(
        rec,
        depth=depth_mm,
        intrinsics=Intrinsics(fx, fy, cx, cy),
        meta={**rec.meta, "depth_source": source, **meta},
        rest_depth=None,
        rest_rgb=None,
    )


def with_stereo_depth(pair: StereoPair, **params: Any) -> Recording:
    """The pair's recording with its depth from the stereo matcher (``params``: its options) on the left RGB
    camera's grid and intrinsics, everything else unchanged: what ``ingest format=stereo`` stores, kept whole."""
    rig = StereoRig(pair.calibration, **params)
    rec = pair.recording
    depth = np.empty(rec.rgb.shape[:3], np.uint16)
    for i in range(len(rec)):
        depth[i] = depth_to_mm(*rig.depth(rec.rgb[i], pair.right[i]))
    return _with_depth(pair, depth, "stereo", stereo=rig.report())


def with_true_depth(pair: StereoPair) -> Recording:
    """The pair's recording with the noise-free depth on the left RGB camera's grid (mm, no holes)."""
    return _with_depth(pair, depth_to_mm(pair.true_depth), "true depth on the RGB grid (noise-free)")
