"""Live force estimation, one frame at a time: :class:`StreamingPredictor`.

:class:`StreamingPredictor` takes raw frames as a camera delivers them and gives each frame's force as soon
as the head's window around it is complete: at once for a causal head (lookahead 0), ``lookahead`` frames
later for a centred one. Every frame is encoded exactly once per encoder slot; a ring buffer keeps the raw
features of the last ``receptive_field`` frames for the head. ``python -m forcevision stream`` replays a
recording through it (:mod:`forcevision.inference.replay`); :mod:`forcevision.inference.stream_pipeline`
overlaps preparation and the model across frames.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from forcevision.data.frames import PointCloudSpec
from forcevision.data.recording import Intrinsics, Recording
from forcevision.inference.backends import FrameConverter, InferenceBackend

__all__ = ["Prediction", "PushTiming", "StreamingPredictor", "recording_frame"]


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
