"""Replay a recording through a checkpoint as a camera would deliver it (``python -m forcevision stream``).

:func:`run` replays one recording of ``source`` frame by frame through a
:class:`~forcevision.inference.stream.StreamingPredictor` (or, with ``pipeline=true``, a
:class:`~forcevision.inference.stream_pipeline.PipelinedStream`), at the recording's frame rate with
``realtime=true``; it prints latency percentiles and the frame rate, and writes ``stream.csv`` (frame,
force, latency_ms; lower, upper where the checkpoint carries a calibrated interval) to the run folder.
:func:`stream_backend` is the torch or ONNX backend the config asks for.
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from forcevision.data.recording import Recording
from forcevision.inference.backends import InferenceBackend
from forcevision.inference.stream import Prediction, PushTiming, StreamingPredictor, recording_frame

__all__ = ["int8_calibration", "run", "stream_backend"]


def _pick(recordings: Sequence[Recording], which: Any) -> Recording:
    """The recording named (or indexed) by ``recording``; the first when None."""
    if which is None:
        return recordings[0]
    names = [r.name for r in recordings]
    if str(which) in names:
        return recordings[names.index(str(which))]
    if isinstance(which, int) and 0 <= which < len(recordings):
        return recordings[which]
    raise ValueError(f"recording: no recording {which!r} in source; it holds {names}")


def _rest_frames(recording: Recording, frames: int | None) -> np.ndarray:
    """The first ``frames`` frame indices of the recording (None: all), for a rest-state estimate."""
    n = len(recording) if frames is None else int(frames)
    if n < 1:
        raise ValueError(f"rest_frames: must be a positive number of frames, got {frames}")
    return np.arange(min(n, len(recording)))


def _rest_depth(recording: Recording, frames: int | None) -> np.ndarray:
    """The recording's rest depth: its own, else the per-pixel median of its first ``frames`` (None: all)."""
    from forcevision.data.deformation import estimate_rest_depth

    if recording.rest_depth is not None:
        return recording.rest_depth
    return estimate_rest_depth(recording.depth, _rest_frames(recording, frames))


def _rest_image(recording: Recording, frames: int | None) -> np.ndarray:
    """The recording's rest image: its own, else the per-pixel median of its first ``frames`` (None: all)."""
    from forcevision.data.deformation import estimate_rest_image

    if recording.rest_rgb is not None:
        return recording.rest_rgb
    return estimate_rest_image(recording.rgb, _rest_frames(recording, frames))


def stream_backend(module: Any, cfg: DictConfig, recording: Recording | None = None) -> InferenceBackend:
    """The backend ``cfg`` asks for: torch at ``precision`` (a string or per slot), or the ``onnx`` export's
    graphs for ``onnx_slots`` (default all, and the head) with torch for the rest. ``int8`` slots (image
    encoders) run as int8 graphs calibrated on ``recording`` (:func:`int8_calibration`)."""
    from omegaconf import OmegaConf

    from forcevision.inference.backends import FrameConverter, TorchBackend, onnx_where_asked
    from forcevision.inference.int8_slots import split_precision, with_int8
    from forcevision.inference.torch_slots import split_engines, torch_slot_runners

    precision = cfg.precision or module.provenance["extract_precision"]
    if OmegaConf.is_config(precision):
        precision = OmegaConf.to_container(precision)
    slots = {slot: enc.input_key for slot, enc in module.estimator.encoders.items()}
    precision, engines = split_engines(precision)
    in_torch, int8 = split_precision(precision if isinstance(precision, Mapping) else str(precision), slots)
    torch_backend = TorchBackend(module, precision=in_torch, channels_last=bool(cfg.channels_last))
    backend: InferenceBackend = torch_backend
    if cfg.get("onnx"):
        from forcevision.inference.onnx_backend import OnnxBackend

        onnx_slots = list(cfg.onnx_slots) if cfg.get("onnx_slots") is not None else None
        backend = onnx_where_asked(torch_backend, OnnxBackend(cfg.onnx, threads=cfg.threads), onnx_slots)
    if not int8 and not engines:
        return backend
    if recording is None:
        raise ValueError(
            f"precision: slot(s) {[*int8, *engines]} are calibrated on frames of the recording; give recording="
        )
    runners = int8_calibration(module, cfg, recording, int8, torch_backend.points) if int8 else {}
    if engines:
        frames = _calibration_frames(cfg, recording)
        camera = _camera(recording, cfg, set(slots.values()), torch_backend.points)

        def inputs(slot: str) -> torch.Tensor:
            key = slots[slot]
            convert = FrameConverter([key], torch_backend.points, **camera)
            return torch.cat([convert(recording_frame(recording, int(i)))[key] for i in frames])

        runners = {**runners, **torch_slot_runners(module.estimator.encoders, engines, inputs)}
    return with_int8(backend, runners)


def _calibration_frames(cfg: DictConfig, recording: Recording) -> np.ndarray:
    """``int8_calibration_frames`` frame indices evenly spread over the replayed recording."""
    from forcevision.inference.int8_slots import CALIBRATION_FRAMES

    n = int(cfg.get("int8_calibration_frames") or CALIBRATION_FRAMES)
    return np.linspace(0, len(recording) - 1, min(n, len(recording))).round().astype(np.int64)


def int8_calibration(
    module: Any, cfg: DictConfig, recording: Recording, slots: Sequence[str], points: Any
) -> dict[str, Any]:
    """An int8 runner per slot, calibrated on ``int8_calibration_frames`` frames evenly spread over the
    replayed recording (a live camera has no training frames at hand), converted as the stream converts
    them; kept in ``int8_cache_dir`` (null: quantised for this run only)."""
    from forcevision.inference.backends import FrameConverter
    from forcevision.inference.int8 import quantize_image_encoder

    picked = _calibration_frames(cfg, recording)
    runners = {}
    for slot in slots:
        enc = module.estimator.encoders[slot]
        rest = _rest_image(recording, cfg.get("rest_frames")) if enc.input_key == "rgb_change" else None
        convert = FrameConverter([enc.input_key], points, rest_rgb=rest)
        frames = torch.cat([convert(recording_frame(recording, int(i)))[enc.input_key] for i in picked])
        runners[slot] = quantize_image_encoder(enc, frames, cfg.get("int8_cache_dir"), threads=cfg.threads)
    return runners


def _camera(recording: Recording, cfg: DictConfig, keys: set[str], points: Any) -> dict[str, Any]:
    """What a frame's conversion needs beside the frame (``FrameConverter`` keywords): the rest depth and
    rest image where ``keys`` read them (of ``rest_frames``), the intrinsics, depth scale and meta."""
    from forcevision.data.deformation import REST_IMAGE_INPUTS
    from forcevision.data.features import uses_rest_depth

    needs_rest = any(uses_rest_depth(key, points) for key in keys - set(REST_IMAGE_INPUTS))
    return {
        "rest_depth": _rest_depth(recording, cfg.rest_frames) if needs_rest else None,
        "rest_rgb": _rest_image(recording, cfg.rest_frames) if keys & set(REST_IMAGE_INPUTS) else None,
        "intrinsics": recording.intrinsics,
        "depth_scale": recording.depth_scale,
        "meta": recording.meta,
    }


def _pipeline(backend: InferenceBackend, cfg: DictConfig, camera: Mapping[str, Any]) -> Any:
    """The ``pipeline=true`` stream: a PipelinedStream with ``pipeline_early_slots``,
    ``pipeline_early_thread`` and ``pipeline_threads`` (``[prepare, model]`` torch threads) from ``cfg``."""
    from forcevision.inference.stream_pipeline import PipelinedStream

    threads = cfg.get("pipeline_threads")
    if threads is not None and (isinstance(threads, str | int) or len(threads) != 2):
        raise ValueError(
            f"pipeline_threads: expected [prepare, model] torch threads (e.g. [1, 1]) or null, got {threads}"
        )
    prepare, model = (None, None) if threads is None else (int(threads[0]), int(threads[1]))
    return PipelinedStream(
        backend,
        cfg.lookahead,
        early_slots=list(cfg.get("pipeline_early_slots") or []),
        early_thread=bool(cfg.get("pipeline_early_thread")),
        prepare_threads=prepare,
        model_threads=model,
        **camera,
    )


def _percentile(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q)) if values else float("nan")


def run(cfg: DictConfig) -> int:
    """Hydra task: replay ``cfg.source`` through a StreamingPredictor; print latency and fps, write stream.csv."""
    from forcevision.utils.runtime import keep_freed_memory

    keep_freed_memory()  # no page-fault storm from large activations re-mapped on every push
    from hydra.core.hydra_config import HydraConfig

    from forcevision.data.features import resolve_device
    from forcevision.data.loading import load_recordings
    from forcevision.inference.checkpoint import load_checkpoint
    from forcevision.registry import discovery
    from forcevision.utils.outputs import atomic_write_text

    if cfg.threads is not None:
        torch.set_num_threads(int(cfg.threads))
    discovery.discover(plugin_dirs=list(cfg.plugins.dirs or []))
    module = load_checkpoint(cfg.ckpt_path).to(resolve_device(str(cfg.device)))
    recording = _pick(load_recordings({"root": str(cfg.source)}), cfg.recording)
    backend = stream_backend(module, cfg, recording)
    camera = _camera(recording, cfg, set(backend.slots.values()), backend.points)
    pipeline = _pipeline(backend, cfg, camera) if cfg.get("pipeline") else None
    predictor = pipeline.predictor if pipeline else StreamingPredictor(backend, cfg.lookahead, **camera)
    n = len(recording) if cfg.max_frames is None else min(int(cfg.max_frames), len(recording))
    if n < 1:
        raise ValueError(f"max_frames: must be a positive number of frames, got {cfg.max_frames}")
    t = recording.t.astype(np.int64)
    interval_s = float(np.median(np.diff(t[:n]))) * 1e-9 if n > 1 else float("nan")
    print(f"{recording.name}: {n} frames at {1 / interval_s:.1f} fps; {(pipeline or predictor).describe()}")
    rows: list[Prediction] = []
    timings: list[PushTiming] = []
    start = time.perf_counter()
    try:
        for i in range(n):
            if cfg.realtime:
                delay = (t[i] - t[0]) * 1e-9 - (time.perf_counter() - start)
                if delay > 0:
                    time.sleep(delay)
            if pipeline is not None:
                rows += pipeline.push(recording_frame(recording, i))
                continue
            out = predictor.push(recording_frame(recording, i))
            timings.append(predictor.last_timing)
            if out is not None:
                rows.append(out)
        if pipeline is not None:
            rows += pipeline.flush()
            timings = [p.timing for p in rows]  # per output: compute of its completing frame, both stages
    finally:
        if pipeline is not None:
            pipeline.close()
    elapsed = time.perf_counter() - start
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    bounded = bool(rows) and rows[0].lower is not None  # the checkpoint carries a calibrated interval
    writer.writerow(["frame", "force", "latency_ms", *(["lower", "upper"] if bounded else [])])
    writer.writerows(
        [
            p.frame,
            f"{p.force:.6g}",
            f"{p.latency_ms:.3f}",
            *([f"{p.lower:.6g}", f"{p.upper:.6g}"] if bounded else []),
        ]
        for p in rows
    )
    path = atomic_write_text(f"{HydraConfig.get().runtime.output_dir}/stream.csv", text.getvalue())
    total = [tm.total_ms for tm in timings]
    if pipeline is not None:  # latency_ms: arrival → force, waiting between the stages included
        arrival = [p.latency_ms for p in rows]
        print(
            f"pipelined, arrival → force: p50 {_percentile(arrival, 50):.2f} ms, p99 "
            f"{_percentile(arrival, 99):.2f} ms; compute (both stages) below"
        )
    print(
        f"latency per frame: p50 {_percentile(total, 50):.2f} ms, p99 {_percentile(total, 99):.2f} ms "
        f"(encode p50 {_percentile([tm.encode_ms for tm in timings], 50):.2f} ms, head p50 "
        f"{_percentile([p.timing.head_ms for p in rows], 50):.2f} ms); "
        f"{n / max(elapsed, 1e-9):.1f} fps over {n} frames "
        f"({'real time' if cfg.realtime else 'as fast as possible'})"
    )
    wait = predictor.waits_for
    print(
        f"each output waits for {wait} future frame(s) ({wait * interval_s * 1e3:.0f} ms at the recording's "
        f"rate) plus the latency; {len(rows)} outputs → {path}"
    )
    return 0
