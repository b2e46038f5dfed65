"""Predict force on new data: ``python -m forcevision predict ckpt_path=<file> source=<path> [out=<dir>]``.

A Hydra app on ``conf/predict.yaml`` (``--help`` lists its options). The source needs no force sensor:
a video file (RGB; optional ``depth=`` folder of 16-bit PNGs), a folder of PNG/JPG frames (optional
``depth=``), or a recording (a store, a gao2018 folder, a folder- or video-format recording, or a folder
of them). Each frame is encoded once, the head runs over every full window, and the run writes
predictions.csv (one row per frame; empty force where a frame has no full window), force_over_time.png
and overlay.mp4; where the source has forces, metrics.json too, scored like ``forcevision.cli.eval``.

A source without forces becomes a Recording whose force is NaN (not measured), never zeros, so it cannot
pass for a zero force; :func:`has_force` tells the two apart.
"""

from __future__ import annotations

import csv
import io
import math
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from matplotlib.figure import Figure
from omegaconf import DictConfig, OmegaConf

from forcevision.registry import discovery
from forcevision.config.components import to_container
from forcevision.data.features import canonical_precision, resolve_device
from forcevision.data.formats.folder import read_camera, read_folder, read_images
from forcevision.data.formats.video import VIDEO_SUFFIXES, count_frames, read_video, read_video_recording
from forcevision.data.loading import load_recordings
from forcevision.data.recording import Intrinsics, Recording
from forcevision.cli.eval import load_checkpoint
from forcevision.config.app import run_app
from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule
from forcevision.evaluation.metrics import evaluate_arrays
from forcevision.utils.outputs import atomic_write_text, run_output_dir, write_metrics
from forcevision.evaluation.overlay import write_overlay_video
from forcevision.runner.pipeline import serve_features
from forcevision.runner.report import baselines, print_summary

__all__ = [
    "DEPTH_INPUTS",
    "FRAME_SUFFIXES",
    "PREDICTION_FILE",
    "Source",
    "check_inputs",
    "detect_source",
    "has_force",
    "main",
    "predict_frames",
    "read_source",
    "run",
    "score",
    "source_inputs",
    "window_predictions",
]

#: image files of a frame folder (sorted by name, numbers by value)
FRAME_SUFFIXES = (".png", ".jpg", ".jpeg")
#: encoder inputs computed from depth frames (with the camera's intrinsics and depth scale)
DEPTH_INPUTS = ("depth", "points", "deformation")
PREDICTION_FILE = "predictions.csv"
#: a frame folder without ``fps=``: timestamps at this rate
DEFAULT_FPS = 30.0
#: windows per head batch (features only: cheap)
WINDOW_BATCH = 256
#: the calibrated interval (N) of a checkpoint that carries one (intervals.coverage at training), as columns
INTERVAL_COLUMNS = {"lower": "lower_n", "upper": "upper_n"}
#: a 3-axis checkpoint's (model.target=xyz) tangential forces: predictions.csv columns after the interval's
AXIS_COLUMNS = {"force_x": "force_x_n", "force_y": "force_y_n"}
_DIGITS = re.compile(r"(\d+)")


@dataclass(frozen=True)
class Source:
    """Where the frames come from: ``kind`` video | frames | recording, and the path given as ``source``."""

    kind: str
    path: Path

    @property
    def is_raw(self) -> bool:
        """A video file or frame folder: no force, depth only from ``depth=``."""
        return self.kind in ("video", "frames")


# -- sources ------------------------------------------------------------------------------------
def _natural_key(path: Path) -> list[Any]:
    """Sort key of a file name with its numbers compared by value (frame2 before frame10)."""
    return [int(p) if p.isdigit() else p.lower() for p in _DIGITS.split(path.name)]


def _image_files(folder: Path, suffixes: Sequence[str]) -> list[Path]:
    """The image files directly in ``folder``, sorted by name (numbers by value)."""
    return sorted(
        (
            p
            for p in folder.iterdir()
            if p.is_file() and p.suffix.lower() in suffixes and not p.name.startswith(".")
        ),
        key=_natural_key,
    )


def _is_synced_layout(folder: Path) -> bool:
    """A folder- or video-format recording (docs/data-format.md): camera.json, frames.csv, force.csv."""
    return all((folder / name).is_file() for name in ("camera.json", "frames.csv", "force.csv"))


def detect_source(source: str | Path) -> Source:
    """The kind of ``source``: a video file, a frame folder, or a recording (folder); a clear error else."""
    path = Path(str(source)).expanduser()
    if path.is_file():
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise ValueError(
                f"source: '{path}' is a file but not a video ({', '.join(VIDEO_SUFFIXES)}); give a video, "
                "a folder of PNG/JPG frames or a recording folder"
            )
        return Source("video", path)
    if not path.is_dir():
        raise FileNotFoundError(f"source: '{path}' is neither a file nor a folder")
    if not _is_synced_layout(path) and _image_files(path, FRAME_SUFFIXES):
        return Source("frames", path)
    return Source("recording", path)


def _select(recordings: Sequence[Recording], name: str | None, source: Path) -> Recording:
    """The one recording to predict: the only one, or the one named by ``recording=``."""
    names = [r.name for r in recordings]
    if name is not None:
        if name not in names:
            raise ValueError(f"recording: '{name}' is not in source '{source}'; it holds {', '.join(names)}")
        return recordings[names.index(name)]
    if len(recordings) > 1:
        raise ValueError(
            f"source: '{source}' holds {len(recordings)} recordings ({', '.join(names)}); pick one with "
            "recording=<name>"
        )
    return recordings[0]


def _load_recording(path: Path, name: str | None) -> Recording:
    """A recording source: folder/video format, else anything load_recordings reads (store, gao2018)."""
    if _is_synced_layout(path):
        if (path / "rgb").is_dir():
            return read_folder(path)
        return read_video_recording(path)
    try:
        recordings = load_recordings({"root": str(path), "format": "auto"})
    except ValueError as exc:
        raise ValueError(
            f"source: '{path}' is not a video file, a folder of PNG/JPG frames or a recording "
            f"({str(exc).removeprefix('data.root: ')})"
        ) from None
    return _select(recordings, name, path)


def _video_fps(path: Path, fps: float | None) -> float:
    """The frame rate: ``fps=`` when given, else the container's (an error naming fps= when it has none)."""
    if fps is not None:
        return float(fps)
    cap = cv2.VideoCapture(str(path))
    try:
        rate = float(cap.get(cv2.CAP_PROP_FPS)) if cap.isOpened() else 0.0
    finally:
        cap.release()
    if not (math.isfinite(rate) and 0 < rate <= 1000):
        raise ValueError(f"fps: video '{path}' reports no usable frame rate ({rate}); give fps=<frames/s>")
    return rate


def _camera(camera: str | None, depth: Path) -> tuple[Intrinsics, float]:
    """Intrinsics and depth scale of the ``depth=`` frames: ``camera=`` or a camera.json beside them."""
    if camera is not None:
        path = Path(str(camera)).expanduser()
        if path.is_file() and path.name != "camera.json":
            raise ValueError(f"camera: '{path}' must be a camera.json file or the folder holding one")
        return read_camera(path if path.is_dir() else path.parent)
    for folder in (depth, depth.parent):
        if (folder / "camera.json").is_file():
            return read_camera(folder)
    raise FileNotFoundError(
        f"camera: no camera.json (fx, fy, cx, cy, depth_scale) in '{depth}' or its parent; the depth frames "
        "need the camera's intrinsics: give camera=<camera.json>"
    )


def _raw_recording(source: Source, cfg: DictConfig, needs_depth: bool) -> Recording:
    """A video file or frame folder as a Recording without force (NaN), timestamps from the frame rate."""
    if source.kind == "video":
        fps = _video_fps(source.path, cfg.fps)
        n_video = count_frames(source.path)
        if n_video == 0:
            raise ValueError(f"source: video '{source.path}' has no decodable frame")
        rgb = read_video(source.path, list(range(n_video)))
    else:
        fps = float(cfg.fps) if cfg.fps is not None else DEFAULT_FPS
        rgb = read_images(_image_files(source.path, FRAME_SUFFIXES), False)
    n = len(rgb)
    intrinsics, depth_scale = Intrinsics(1.0, 1.0, 0.0, 0.0), 0.001  # unused: no input reads depth
    depth = np.zeros((n, 1, 1), np.uint16)
    if needs_depth:
        folder = Path(str(cfg.depth)).expanduser()
        if not folder.is_dir():
            raise FileNotFoundError(
                f"depth: '{folder}' is not a folder (of 16-bit depth PNGs, one per frame)"
            )
        files = _image_files(folder, (".png",))
        if len(files) != n:
            raise ValueError(
                f"depth: '{folder}' has {len(files)} PNG frames but source '{source.path}' has {n}"
            )
        intrinsics, depth_scale = _camera(cfg.camera, folder)
        depth = read_images(files, True)
    return Recording(
        name=source.path.stem if source.kind == "video" else source.path.name,
        rgb=rgb,
        depth=depth,
        force=np.full((n, 3), np.nan, np.float32),  # not measured: NaN, never a zero force
        t=np.round(np.arange(n) * (1e9 / fps)).astype(np.int64),
        intrinsics=intrinsics,
        depth_scale=depth_scale,
        meta={"source": str(source.path), "format": source.kind, "fps": fps, "depth": needs_depth},
    )


def has_force(recording: Recording) -> bool:
    """Whether the recording's force was measured at every frame (a video's is NaN: not measured)."""
    return bool(np.isfinite(recording.target).all())


# -- what the checkpoint needs ----------------------------------------------------------------
def source_inputs(source: Source, recording: Recording | None = None, depth_given: bool = False) -> set[str]:
    """The encoder inputs a source can feed: rgb, depth-based ones with depth, state with robot state."""
    if source.is_raw:
        return {"rgb", "rgb_change", *DEPTH_INPUTS} if depth_given else {"rgb", "rgb_change"}
    inputs = {"rgb", "rgb_change"}  # rgb_change: the frame beside the rest image of the source's own frames
    # an RGB-only store (ingest format=video_csv) keeps depth as [T, 0, 0]: no depth-based input then
    has_depth = recording is None or (len(recording.depth) > 0 and recording.depth[0].size > 0)
    if has_depth:
        inputs.update(DEPTH_INPUTS)
    if recording is not None and recording.state is not None:
        inputs.add("state")
        if has_depth:
            inputs.add("indentation")  # the tool tip below the rest surface: state and depth
    return inputs


def check_inputs(module: ForceLitModule, available: set[str], ckpt_path: str, source: Source) -> None:
    """Refuse a checkpoint whose encoders need inputs the source lacks: before any frame is encoded (of a
    video or frame folder, before any is read), naming the input, the encoder and the checkpoint."""
    est = module.estimator
    missing = {
        slot: enc.input_key for slot, enc in est.encoder_slots().items() if enc.input_key not in available
    }
    if not missing:
        return
    keys = sorted(set(missing.values()))
    needs = sorted(keys + (["depth"] if set(keys) & set(DEPTH_INPUTS) and "depth" not in keys else []))
    what = ", ".join(
        f"'{slot}' ({est.encoder_configs[slot].get('name', slot)}) reads {key}"
        for slot, key in missing.items()
    )
    hint = (
        "give depth=<folder of 16-bit depth PNGs> (and camera=<camera.json>) or use an RGB-only checkpoint"
        if source.is_raw and set(keys) <= set(DEPTH_INPUTS)
        else "use a checkpoint whose encoders read only " + ", ".join(sorted(available))
    )
    raise ValueError(
        f"ckpt_path: checkpoint '{ckpt_path}' needs {' and '.join(needs)} input (encoder {what}), but source "
        f"'{source.path}' provides only {', '.join(sorted(available))}; {hint}"
    )


def read_source(source: Source, cfg: DictConfig, module: ForceLitModule) -> Recording:
    """The recording to predict, refused (before any encoding) if the checkpoint needs an input it lacks."""
    if source.is_raw:
        if cfg.camera is not None and cfg.depth is None:
            raise ValueError("camera: gives the intrinsics of depth= frames; without depth= it has no use")
        if cfg.recording is not None:
            raise ValueError(
                f"recording: source '{source.path}' is one {'video' if source.kind == 'video' else 'frame folder'}; "
                "recording= picks one recording of a folder that holds several"
            )
        available = source_inputs(source, depth_given=cfg.depth is not None)
        check_inputs(module, available, str(cfg.ckpt_path), source)
        needs_depth = bool(module.estimator.input_keys & set(DEPTH_INPUTS))
        return _raw_recording(source, cfg, needs_depth)
    given = [key for key in ("depth", "camera", "fps") if cfg.get(key) is not None]
    if given:
        raise ValueError(
            f"{given[0]}: source '{source.path}' is a recording, which has its own depth, camera and "
            f"timestamps; {given[0]}= applies only to a video file or a frame folder"
        )
    recording = _load_recording(source.path, cfg.recording)
    check_inputs(module, source_inputs(source, recording), str(cfg.ckpt_path), source)
    return recording


# -- predictions --------------------------------------------------------------------------------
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
    if bounds:  # the checkpoint's calibrated interval (forcevision/intervals.py)
        out["lower"] = np.concatenate([b[0] for b in bounds])
        out["upper"] = np.concatenate([b[1] for b in bounds])
    if axes:
        xy = np.concatenate(axes)
        out.update({key: xy[:, i] for i, key in enumerate(AXIS_COLUMNS)})
    return out


def predict_frames(
    module: ForceLitModule, recording: Recording, extract: Mapping[str, Any]
) -> tuple[dict[str, np.ndarray], ForceDataModule]:
    """Per-frame predictions of one recording (NaN where a frame has no full window), each frame encoded
    once as ``forcevision.cli.eval`` does; also the data module (every window: ``data.split=all``)."""
    est = module.estimator
    data_cfg = {"split": "all", "points": dict(module.provenance["points"] or {}), "batch_size": WINDOW_BATCH}
    dm = ForceDataModule(
        data_cfg,
        est.lookbehind,
        est.lookahead,
        est.input_keys,
        recordings=[recording],
        max_abs_force=module.targets.max_abs_force,
        labelled=bool(np.isfinite(recording.target).any()),  # a video without force: NaN targets by design
    )
    dm.setup()
    if not len(dm.splits["all"][0][1]):
        raise ValueError(
            f"source: recording '{recording.name}' has {len(recording)} frames; the checkpoint's head needs "
            f"windows of {dm.spec.length} ({est.lookbehind} before, {est.lookahead} after each frame)"
        )
    served, _ = serve_features(est, dm, extract, None, dm.eval_splits)
    windows = window_predictions(module, served, resolve_device(str(extract["device"])))
    out = {}
    for key, values in windows.items():
        if key == "frame":
            continue
        full = np.full(len(recording), np.nan, np.float64)
        full[windows["frame"]] = values
        out[key] = full
    return out, dm


# -- outputs ------------------------------------------------------------------------------------
def _number(value: float) -> str:
    """A CSV cell: six decimals, empty for NaN (no prediction / no reference), ``inf``/``-inf`` for an
    unbounded interval (a calibration on too few val frames for its coverage)."""
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:.6f}" if math.isfinite(value) else ""


def write_prediction_csv(
    path: Path, time_s: np.ndarray, predictions: Mapping[str, np.ndarray], reference: np.ndarray | None
) -> Path:
    """predictions.csv: frame, time_s, force_n (+ lower_n/upper_n with an interval, force_x_n/force_y_n from a
    3-axis checkpoint, reference_n with forces)."""
    columns = {**INTERVAL_COLUMNS, **AXIS_COLUMNS}
    extra = [(col, predictions[key]) for key, col in columns.items() if key in predictions]
    if reference is not None:
        extra.append(("reference_n", reference))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["frame", "time_s", "force_n", *(col for col, _ in extra)])
    for i in range(len(time_s)):
        writer.writerow(
            [i, f"{time_s[i]:.6f}", _number(predictions["force"][i]), *(_number(v[i]) for _, v in extra)]
        )
    return atomic_write_text(path, buf.getvalue())


def force_figure(
    time_s: np.ndarray,
    force: np.ndarray,
    reference: np.ndarray | None,
    threshold: float | None,
    title: str,
    interval: tuple[np.ndarray, np.ndarray] | None = None,
) -> Figure:
    """Predicted (and reference) force against time, with the excess-force threshold and, where the
    checkpoint is calibrated, the prediction interval as a band."""
    fig = Figure(figsize=(8, 3))  # no pyplot: no GUI backend, no global figure registry
    ax = fig.subplots()
    if interval is not None:
        lower, upper = (np.where(np.isfinite(b), b, np.nan) for b in interval)
        ax.fill_between(time_s, lower, upper, alpha=0.25, lw=0, color="tab:orange", label="interval")
    if reference is not None:
        ax.plot(time_s, reference, label="reference", lw=1.5)
    ax.plot(time_s, force, label="prediction", lw=1.0)
    if threshold is not None:
        for sign in (1, -1):
            ax.axhline(sign * threshold, color="tab:red", ls="--", lw=0.8)
        ax.plot([], [], color="tab:red", ls="--", lw=0.8, label=f"|F| = {threshold:g} N")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("force (N)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig


def _frame_rate(recording: Recording) -> float:
    """Frames per second of a recording: its ``fps``, else from the median frame interval (30 if none)."""
    fps = recording.meta.get("fps")
    if fps:
        return float(fps)
    steps = np.diff(np.asarray(recording.t, dtype=np.int64))
    step = float(np.median(steps)) if len(steps) else 0.0
    return 1e9 / step if step > 0 else DEFAULT_FPS


def _positive(cfg: DictConfig, key: str, required: bool = False) -> float | None:
    """A positive number option (or null unless ``required``), with an error naming the key."""
    value = cfg.get(key)
    if value is None and not required:
        return None
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        raise ValueError(f"{key}: must be a positive number{'' if required else ' or null'}, got {value!r}")
    return float(value)


def _summary(recording: Recording, force: np.ndarray, threshold: float | None) -> str:
    """One line: frames predicted, the force range, frames at or above the threshold."""
    done = np.isfinite(force)
    line = f"{recording.name}: predicted {int(done.sum())} of {len(force)} frames"
    if done.any():
        line += f", force {np.nanmin(force):+.2f} … {np.nanmax(force):+.2f} N"
    if threshold is not None:
        line += f", {int((np.abs(force[done]) >= threshold).sum())} at or above |F| = {threshold:g} N"
    return line


def score(
    module: ForceLitModule,
    dm: ForceDataModule,
    reference: np.ndarray,
    force: np.ndarray,
    bin_width: float | None = None,
) -> dict[str, Any]:
    """Metrics of the predicted frames against the measured force, scored as ``forcevision.cli.eval`` does:
    the checkpoint's training max |force| and bin width (``bin_width`` overrides it), the median baseline."""
    targets = module.targets
    width = float(bin_width or targets.bin_width)
    scored = np.isfinite(force)
    return {
        "all": evaluate_arrays(reference[scored], force[scored], targets.max_abs_force, width),
        "baselines": baselines(dm, targets.max_abs_force, width, train_median=targets.median),
        "max_abs_force": targets.max_abs_force,
        "model": to_container(module.hparams.model),
    }


def run(cfg: DictConfig) -> dict[str, Any]:
    """Predict ``cfg.source`` with ``cfg.ckpt_path``; write the outputs to ``cfg.out``; return a summary."""
    from forcevision.utils.progress import quiet_mode

    with quiet_mode(cfg.get("quiet")):  # quiet=true: no bars (CI logs); the summary is still printed
        return _run(cfg)


def _run(cfg: DictConfig) -> dict[str, Any]:
    started = time.perf_counter()
    threshold, max_force, _ = (_positive(cfg, k) for k in ("threshold_n", "max_force_n", "fps"))
    trace_s = _positive(cfg, "trace_s", required=True) or 0.0  # required: never None
    discovery.discover(plugin_dirs=list(cfg.plugins.dirs or []))
    source = detect_source(cfg.source)
    module = load_checkpoint(cfg.ckpt_path)
    recording = read_source(source, cfg, module)
    precision = canonical_precision(cfg.extract.precision or module.provenance["extract_precision"])
    extract = {**to_container(cfg.extract), "precision": precision, "cache": False}
    predictions, dm = predict_frames(module, recording, extract)
    force = predictions["force"]
    reference = np.asarray(recording.target, np.float64) if has_force(recording) else None

    out_dir = Path(str(cfg.out)).expanduser() if cfg.out is not None else run_output_dir(cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    options = OmegaConf.masked_copy(cfg, [key for key in cfg if key != "hydra"])  # the tool's, not Hydra's
    atomic_write_text(out_dir / "config.yaml", OmegaConf.to_yaml(options, resolve=True))
    time_s = (np.asarray(recording.t, np.int64) - int(recording.t[0])) / 1e9
    paths: dict[str, Path] = {
        "predictions": write_prediction_csv(out_dir / PREDICTION_FILE, time_s, predictions, reference)
    }
    from forcevision.evaluation import plots

    interval = (predictions["lower"], predictions["upper"]) if "lower" in predictions else None
    fig = force_figure(time_s, force, reference, threshold, f"{recording.name} ({source.kind})", interval)
    paths["figure force_over_time"] = plots.save(fig, out_dir / "force_over_time.png")
    if cfg.overlay:
        full_scale = max_force or float(module.targets.max_abs_force)
        paths["overlay"] = write_overlay_video(
            out_dir / "overlay.mp4",
            recording.rgb,
            force,
            _frame_rate(recording),
            threshold,
            full_scale,
            trace_s,
        )
    result: dict[str, Any] = {
        "recording": recording.name,
        "source": str(source.path),
        "kind": source.kind,
        "n_frames": len(recording),
        "n_predicted": int(np.isfinite(force).sum()),
        "paths": paths,
    }
    from rich.console import Console

    Console().print(_summary(recording, force, threshold), highlight=False)
    if reference is not None:
        metrics = score(module, dm, reference, force, cfg.metrics.bin_width)
        metrics.update(
            checkpoint=str(Path(str(cfg.ckpt_path)).resolve()),
            source=str(source.path),
            recording=recording.name,
            extract_precision=precision,
            wall_time_s=round(time.perf_counter() - started, 2),
        )
        paths["metrics"] = write_metrics(out_dir / "metrics.json", metrics)
        result["metrics"] = metrics
        print_summary(metrics, paths)
    else:
        console = Console()
        for name, path in paths.items():
            console.print(f"{name}: {path}", soft_wrap=True, highlight=False)
    return result


def _task(cfg: DictConfig) -> int:
    """Hydra task: predict, exit code 0."""
    run(cfg)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/predict.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("predict", _task, argv)


if __name__ == "__main__":
    raise SystemExit(main())
