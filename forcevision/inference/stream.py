"""Live force estimation, one frame at a time: ``python -m forcevision stream ckpt_path=<file> source=<dir>``.

:class:`StreamingPredictor` takes raw frames as a camera delivers them and gives each frame's force as soon
as the head's window around it is complete: at once for a causal head (lookahead 0), ``lookahead`` frames
later for a centred one. Every frame is encoded exactly once per encoder slot; a ring buffer keeps the raw
features of the last ``receptive_field`` frames for the head. The command line replays a recording through
it (at the recording's frame rate with ``realtime=true``), prints latency percentiles and the frame rate,
and writes ``stream.csv`` (frame, force, latency_ms; lower, upper where the checkpoint carries a calibrated
interval) to its run folder. A Hydra app on ``conf/stream.yaml``.
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from forcevision.data.frames import PointCloudSpec
from forcevision.data.recording import Intrinsics, Recording
from forcevision.config.app import run_app
from forcevision.inference.backends import FrameConverter, InferenceBackend

__all__ = ["Prediction", "PushTiming", "StreamingPredictor", "main", "recording_frame", "run"]


@dataclass(frozen=True)
class PushTiming:
    """Wall time of one ``push`` of frame ``frame`` in ms: input preparation, encoders, head, and the total.

    ``head_ms`` is ~0 for the pushes that only fill the window.
    """

    frame: int
    prepare_ms: float
    encode_ms: float
    head_ms: float
    total_ms: float


@dataclass(frozen=True)
class Prediction:
    """The force (newtons) of frame ``frame`` (0 = the first pushed) and the latency of the push giving it.

    ``latency_ms`` is compute time only; a centred head's output also waits ``lookahead`` frame intervals
    for the future frames of its window.
    """

    frame: int
    force: float
    latency_ms: float
    timing: PushTiming
    #: the checkpoint's calibrated interval (N) around ``force``, where it carries one (TorchBackend)
    lower: float | None = None
    upper: float | None = None


class StreamingPredictor:
    """Frame in, force out: ``push(frame)`` → :class:`Prediction` of the frame that just became predictable.

    ``backend`` is an :class:`~forcevision.inference.backends.InferenceBackend` (``TorchBackend(load_checkpoint(p))``
    or an ONNX one). ``lookahead`` None takes the head's; any other value must equal it (the head's window
    is fixed by training: a causal output needs a causal head, e.g. ``model/temporal=tcn_causal``).
    ``points`` defaults to the backend's ``points`` (the checkpoint's spec); ``rest_depth``, ``rest_rgb``,
    ``intrinsics``, ``depth_scale`` and ``meta`` describe the camera and scene as
    :class:`~forcevision.inference.backends.FrameConverter` takes them.

    The first ``receptive_field − 1`` pushes return None (the window fills up); then every push returns
    the force of frame ``pushed − 1 − lookahead``. ``reset()`` starts a new stream.
    """

    def __init__(
        self,
        backend: InferenceBackend,
        lookahead: int | None = None,
        *,
        points: PointCloudSpec | Mapping[str, Any] | None = None,
        rest_depth: np.ndarray | None = None,
        intrinsics: Intrinsics | Mapping[str, float] | None = None,
        depth_scale: float = 0.001,
        meta: Mapping[str, Any] | None = None,
        rest_rgb: np.ndarray | None = None,
    ) -> None:
        head_lookahead = int(backend.lookahead)
        if lookahead is not None and int(lookahead) != head_lookahead:
            raise ValueError(
                f"lookahead: the checkpoint's head needs {head_lookahead} future frame(s) per window "
                f"(lookbehind {backend.lookbehind}), so its outputs cannot come {lookahead} frame(s) after "
                "their frame; leave lookahead unset, or train a head with that lookahead (for 0: a causal "
                "head, e.g. model/temporal=tcn_causal)"
            )
        self.backend = backend
        self.slots = dict(backend.slots)
        self.lookahead = head_lookahead
        self.lookbehind = int(backend.lookbehind)
        self.receptive_field = self.lookbehind + 1 + self.lookahead
        spec = points if points is not None else getattr(backend, "points", None)
        self.converter = FrameConverter(
            self.slots.values(), spec, rest_depth, intrinsics, depth_scale, meta, rest_rgb
        )
        self._buffers: dict[str, torch.Tensor] = {}
        self.pushed = 0
        self.last_timing: PushTiming | None = None

    @property
    def waits_for(self) -> int:
        """Future frames an output waits for (its lookahead): 0 for a causal head."""
        return self.lookahead

    def describe(self) -> str:
        """One line: the window, what an output waits for, and the frames the model reads."""
        return (
            f"window of {self.receptive_field} frames ({self.lookbehind} past, {self.lookahead} future): the "
            f"first output after {self.receptive_field} frames, then one per frame, each {self.lookahead} "
            f"frame(s) behind the newest; reads {list(self.converter.frame_keys)} of each frame"
        )

    def reset(self) -> None:
        """Forget the buffered frames (a new stream starts at frame 0)."""
        self._buffers.clear()
        self.pushed = 0
        self.last_timing = None

    def _store(self, slot: str, feature: torch.Tensor) -> None:
        """Write one frame's raw features ``[1, D]`` into the slot's ring buffer."""
        if feature.dim() != 2 or feature.shape[0] != 1:
            raise ValueError(
                f"backend.encode('{slot}', …) returned shape {tuple(feature.shape)}; expected [1, D]"
            )
        buf = self._buffers.get(slot)
        if buf is None:
            buf = feature.new_zeros(self.receptive_field, feature.shape[1])
            self._buffers[slot] = buf
        buf[self.pushed % self.receptive_field] = feature[0]

    def _window(self) -> dict[str, torch.Tensor]:
        """The buffered features in time order, ``{slot: [1, receptive_field, D]}`` (oldest first)."""
        shift = self.pushed % self.receptive_field  # slot of the oldest frame once the newest is written
        return {slot: torch.roll(buf, -shift, dims=0)[None] for slot, buf in self._buffers.items()}

    @staticmethod
    def _sync(tensors: Sequence[torch.Tensor]) -> None:
        """Wait for queued GPU work so that the timings measure it."""
        for t in tensors:
            if t.is_cuda:
                torch.cuda.synchronize(t.device)
                return

    def push(self, frame: Mapping[str, Any]) -> Prediction | None:
        """Add the next frame; the force of the frame whose window it completes, or None while filling up."""
        start = time.perf_counter()
        return self.push_inputs(self.converter(frame), start=start)

    def encode(self, inputs: Mapping[str, torch.Tensor], slots: Iterable[str]) -> dict[str, torch.Tensor]:
        """Raw features ``{slot: [1, D]}`` of ``slots`` for one frame's model inputs (``converter(frame)``),
        as ``push`` computes them: for a caller that encodes some slots ahead (a pipelined stream)."""
        with torch.inference_mode():
            return {slot: self.backend.encode(slot, inputs[self.slots[slot]]) for slot in slots}

    def push_inputs(
        self,
        inputs: Mapping[str, torch.Tensor],
        encoded: Mapping[str, torch.Tensor] | None = None,
        *,
        start: float | None = None,
    ) -> Prediction | None:
        """``push`` of a frame already converted (``converter(frame)``), with the raw features of the slots
        in ``encoded`` computed ahead (``encode``); ``start`` (``time.perf_counter()``) is when its
        preparation began, for the timing (None: now)."""
        prepared = time.perf_counter()
        start = prepared if start is None else start
        given = dict(encoded or {})
        unknown = sorted(set(given) - set(self.slots))
        if unknown:
            raise ValueError(f"encoded: unknown encoder slot(s) {unknown}; slots: {sorted(self.slots)}")
        with torch.inference_mode():
            features = [
                given[slot] if slot in given else self.backend.encode(slot, inputs[key])
                for slot, key in self.slots.items()
            ]
            for slot, feature in zip(self.slots, features, strict=True):
                self._store(slot, feature)
            self._sync(features)
            encoded = time.perf_counter()
            self.pushed += 1
            force, bounds = None, None
            if self.pushed >= self.receptive_field:
                window = self._window()
                force = float(self.backend.head(window)[0])
                interval = getattr(self.backend, "interval", None)
                bounds = interval(window, force) if callable(interval) else None
        done = time.perf_counter()
        timing = PushTiming(
            frame=self.pushed - 1,
            prepare_ms=(prepared - start) * 1e3,
            encode_ms=(encoded - prepared) * 1e3,
            head_ms=(done - encoded) * 1e3,
            total_ms=(done - start) * 1e3,
        )
        self.last_timing = timing
        if force is None:
            return None
        index = self.pushed - 1 - self.lookahead
        lower, upper = bounds if bounds is not None else (None, None)
        return Prediction(
            frame=index, force=force, latency_ms=timing.total_ms, timing=timing, lower=lower, upper=upper
        )


def recording_frame(recording: Recording, i: int) -> dict[str, Any]:
    """Frame ``i`` of a recording as a camera would deliver it: rgb, depth (raw units), state, t (ns)."""
    frame: dict[str, Any] = {"rgb": recording.rgb[i], "depth": recording.depth[i], "t": int(recording.t[i])}
    if recording.state is not None:
        frame["state"] = recording.state[i]
    return frame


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


def stream_backend(module: Any, cfg: DictConfig) -> InferenceBackend:
    """The backend ``cfg`` asks for: torch at ``precision`` (a string or per slot), or the ``onnx`` export's
    graphs for ``onnx_slots`` (default all, and the head) with torch for the rest."""
    from omegaconf import OmegaConf

    from forcevision.inference.backends import TorchBackend, onnx_where_asked

    precision = cfg.precision or module.provenance["extract_precision"]
    if OmegaConf.is_config(precision):
        precision = OmegaConf.to_container(precision)
    torch_backend = TorchBackend(
        module,
        precision=precision if isinstance(precision, Mapping) else str(precision),
        channels_last=bool(cfg.channels_last),
    )
    if not cfg.get("onnx"):
        return torch_backend
    from forcevision.cli.export import OnnxBackend

    slots = list(cfg.onnx_slots) if cfg.get("onnx_slots") is not None else None
    return onnx_where_asked(torch_backend, OnnxBackend(cfg.onnx, threads=cfg.threads), slots)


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

    from forcevision.registry import discovery
    from forcevision.data.deformation import REST_IMAGE_INPUTS
    from forcevision.data.features import resolve_device, uses_rest_depth
    from forcevision.data.loading import load_recordings
    from forcevision.cli.eval import load_checkpoint
    from forcevision.utils.outputs import atomic_write_text

    if cfg.threads is not None:
        torch.set_num_threads(int(cfg.threads))
    discovery.discover(plugin_dirs=list(cfg.plugins.dirs or []))
    module = load_checkpoint(cfg.ckpt_path).to(resolve_device(str(cfg.device)))
    backend = stream_backend(module, cfg)
    recording = _pick(load_recordings({"root": str(cfg.source)}), cfg.recording)
    keys = set(backend.slots.values())
    needs_rest = any(uses_rest_depth(key, backend.points) for key in keys - set(REST_IMAGE_INPUTS))
    camera = {
        "rest_depth": _rest_depth(recording, cfg.rest_frames) if needs_rest else None,
        "rest_rgb": _rest_image(recording, cfg.rest_frames) if keys & set(REST_IMAGE_INPUTS) else None,
        "intrinsics": recording.intrinsics,
        "depth_scale": recording.depth_scale,
        "meta": recording.meta,
    }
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


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/stream.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("stream", run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
