"""Running a checkpoint outside training: inference backends and per-frame model inputs.

An :class:`InferenceBackend` is what a live stream (``forcevision.inference.stream``) and offline prediction run a
model with: ``encode`` turns one encoder slot's model inputs into raw (unstandardised) features, ``head``
turns windows of raw features into force in newtons. :class:`TorchBackend` runs a ``ForceLitModule``; an
ONNX backend implements the same protocol for exported graphs. :class:`FrameConverter` (and
:func:`frame_to_inputs`) turn one raw frame (``rgb`` uint8 HxWx3, ``depth`` uint16 HxW, ``state``) into
each modality's model input with the training preprocessing: ``forcevision.data.frames.frame_inputs`` on
a one-frame recording, so nothing is restated here.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from forcevision.data.deformation import REST_IMAGE_INPUTS
from forcevision.data.features import uses_rest_depth
from forcevision.data.frames import PointCloudSpec, frame_inputs
from forcevision.data.recording import Intrinsics, Recording
from forcevision.models.base import MODALITIES
from forcevision.utils.precision import torch_precision

__all__ = [
    "FRAME_KEYS",
    "FrameConverter",
    "InferenceBackend",
    "SlotBackends",
    "TorchBackend",
    "onnx_where_asked",
    "checkpoint_points",
    "frame_to_inputs",
    "recording_features",
]

#: the raw frame entries each modality is computed from
FRAME_KEYS: dict[str, tuple[str, ...]] = {
    "rgb": ("rgb",),
    "rgb_change": ("rgb",),
    "depth": ("depth",),
    "points": ("depth",),
    "deformation": ("depth",),
    "indentation": ("state",),
    "state": ("state",),
}


@runtime_checkable
class InferenceBackend(Protocol):
    """A model as inference runs it: per-slot encoders of raw features and a head to newtons."""

    slots: dict[str, str]  # encoder slot -> modality (input_key)
    lookbehind: int
    lookahead: int

    def encode(self, slot: str, x: torch.Tensor) -> torch.Tensor:
        """``[N, ...]`` model input of ``slots[slot]`` → ``[N, D]`` raw features."""
        ...

    def head(self, features: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """``{slot: [B, W, D]}`` raw features of ``B`` windows → ``[B]`` force in newtons."""
        ...


def checkpoint_points(module: Any) -> PointCloudSpec:
    """The point-cloud spec a checkpoint was trained with (``provenance["points"]``), for the same clouds.

    A checkpoint without one (built outside the pipeline) gets the default spec, with the displacement
    channel if its points encoder reads one.
    """
    recorded = (getattr(module, "provenance", None) or {}).get("points")
    if recorded:
        return PointCloudSpec.from_config(recorded)
    return PointCloudSpec(displacement=bool(module.estimator.points_displacement))


class TorchBackend:
    """An :class:`InferenceBackend` on a ``ForceLitModule`` (``forcevision.inference.checkpoint.load_checkpoint`` gives one).

    The module is put in eval mode and runs under ``torch.inference_mode`` on the device it is on (move it
    first). ``precision="auto"`` is bf16 where the device computes it natively, else fp32
    (:func:`forcevision.utils.precision.resolve_precision`). ``precision="bf16"`` runs the encoders
    under bf16 autocast, as the staged feature extraction (``extract.precision``) does, with their
    weights cast to bf16 once (so autocast does not re-cast VGG16's 138 M weights on every call: 1.7×
    faster at batch 1 on this CPU); a mapping gives each slot its own (e.g. ``{"rgb": "auto", "points":
    "32"}``: bf16 quantises random PointNet features). The
    head always runs in float32. ``channels_last`` converts the encoders' 4-D weights and image inputs to
    the channels-last memory format (faster convolutions with oneDNN and on GPUs).
    """

    def __init__(
        self, module: Any, precision: str | Mapping[str, str] = "32", channels_last: bool = False
    ) -> None:
        self.module = module.eval()
        self.estimator = module.estimator
        self.slots: dict[str, str] = {slot: enc.input_key for slot, enc in self.estimator.encoders.items()}
        if isinstance(precision, Mapping):
            unknown = sorted(set(precision) - set(self.slots))
            if unknown:
                raise ValueError(
                    f"precision: unknown encoder slot '{unknown[0]}'; slots: {sorted(self.slots)}"
                )
            wanted = {slot: (str(precision.get(slot, "32")), f"precision.{slot}") for slot in self.slots}
        else:
            wanted = {slot: (str(precision), "precision") for slot in self.slots}
        self.device = next(iter(module.parameters()), torch.empty(0)).device
        #: the encoders' precision per slot ("32" | "bf16"; ``auto`` resolved for this device)
        self.precisions: dict[str, str] = {
            s: torch_precision(v, self.device, k) for s, (v, k) in wanted.items()
        }
        self.precision = "bf16" if "bf16" in self.precisions.values() else "32"
        self.channels_last = bool(channels_last)
        self.lookbehind: int = int(self.estimator.lookbehind)
        self.lookahead: int = int(self.estimator.lookahead)
        #: the checkpoint's point-cloud spec (read by the stream to build clouds as in training)
        self.points: PointCloudSpec = checkpoint_points(module)
        for slot, enc in self.estimator.encoders.items():
            if self.precisions[slot] == "bf16":
                enc.to(torch.bfloat16)
            if self.channels_last:
                enc.to(memory_format=torch.channels_last)

    @property
    def receptive_field(self) -> int:
        """Frames in one window of the head: ``lookbehind + 1 + lookahead``."""
        return self.lookbehind + 1 + self.lookahead

    def _autocast(self, slot: str) -> contextlib.AbstractContextManager[Any]:
        if self.precisions[slot] == "bf16":
            return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def encode(self, slot: str, x: torch.Tensor) -> torch.Tensor:
        """``[N, ...]`` model input of the slot's modality → ``[N, D]`` raw float32 features (device)."""
        if slot not in self.slots:
            raise ValueError(
                f"encode: unknown encoder slot '{slot}'; the checkpoint has {sorted(self.slots)}"
            )
        with torch.inference_mode(), self._autocast(slot):
            x = x.to(self.device, non_blocking=True)
            if self.channels_last and x.dim() == 4:
                x = x.contiguous(memory_format=torch.channels_last)
            return self.estimator.encoders[slot](x).float()

    def _on_device(self, features: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        missing = sorted(set(self.slots) - set(features))
        if missing:
            raise ValueError(
                f"features: no features for encoder slot(s) {missing} (needs {sorted(self.slots)})"
            )
        return {slot: features[slot].to(self.device) for slot in self.slots}

    def _newtons(self, normalised: torch.Tensor) -> torch.Tensor:
        return (normalised * self.module.target_std + self.module.target_mean).float()

    def head(self, features: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """``{slot: [B, W, D]}`` raw features → ``[B]`` newtons: standardise, fuse, head, de-normalise."""
        with torch.inference_mode():
            return self._newtons(self.estimator.head(self._on_device(features)))

    def interval(self, features: Mapping[str, torch.Tensor], force: float) -> tuple[float, float] | None:
        """The checkpoint's calibrated interval (N) around ``force`` for one window ``{slot: [1, W, D]}``;
        None without a calibration. An absolute calibration is ±q; a scaled or quantile one runs the
        uncertainty heads on the window."""
        if not getattr(self.module, "calibration", None):
            return None
        extra = None
        if self.estimator.uncertainty != "none":
            with torch.inference_mode():
                extra = self.estimator.head_outputs(self._on_device(features))
                extra.pop("force")
        bounds = self.module.interval(torch.tensor([force]), extra)
        return None if bounds is None else (float(bounds[0][0]), float(bounds[1][0]))

    def sequence(self, features: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """``{slot: [1, L, D]}`` raw features of one sequence → ``[L − rf + 1]`` newtons of every target.

        Entry ``j`` is frame ``j + lookbehind``; ``rf`` is the head's receptive field. One pass of the
        head's ``forward_sequence`` where it has one (the TCN), else every window.
        """
        feats = self._on_device(features)
        batch = {slot: f.shape[0] for slot, f in feats.items() if f.dim() != 3 or f.shape[0] != 1}
        if batch:
            raise ValueError(
                f"sequence: expected features [1, L, D] per slot (one sequence), got batch sizes {batch}"
            )
        with torch.inference_mode():
            return self._newtons(self.estimator.forward_sequence(feats))[0]


class SlotBackends:
    """One model run by several backends: each encoder slot by its own, the head by ``head``.

    E.g. ``SlotBackends({"rgb": onnx}, head=onnx, default=torch)`` runs the image encoder and the head in
    onnxruntime and the PointNet slot in torch (bf16 where ``torch`` was made so); the backends must come
    from the same checkpoint (their slots, lookbehind and lookahead are checked to agree). ``points`` is
    the first backend's that has one (a torch backend carries the checkpoint's spec).
    """

    def __init__(
        self,
        encoders: Mapping[str, InferenceBackend],
        head: InferenceBackend,
        default: InferenceBackend | None = None,
    ) -> None:
        fallback = default or head
        unknown = sorted(set(encoders) - set(head.slots))
        if unknown:
            raise ValueError(
                f"SlotBackends: unknown encoder slot(s) {unknown}; the head reads {sorted(head.slots)}"
            )
        self._encoders = {slot: encoders.get(slot, fallback) for slot in head.slots}
        for backend in {id(b): b for b in [head, fallback, *self._encoders.values()]}.values():
            same = (dict(backend.slots), int(backend.lookbehind), int(backend.lookahead))
            if same != (dict(head.slots), int(head.lookbehind), int(head.lookahead)):
                raise ValueError(
                    "SlotBackends: the backends disagree on slots or window "
                    f"({same} vs {(dict(head.slots), head.lookbehind, head.lookahead)}); "
                    "they must run the same checkpoint"
                )
        self._head = head
        self.slots: dict[str, str] = dict(head.slots)
        self.lookbehind: int = int(head.lookbehind)
        self.lookahead: int = int(head.lookahead)
        self.receptive_field: int = self.lookbehind + 1 + self.lookahead
        self.points = next(
            (b.points for b in [fallback, head, *self._encoders.values()] if getattr(b, "points", None)), None
        )

    def encode(self, slot: str, x: torch.Tensor) -> torch.Tensor:
        """``[N, ...]`` model input of ``slot`` → ``[N, D]`` raw features, by the slot's backend."""
        if slot not in self._encoders:
            raise ValueError(f"encode: unknown encoder slot '{slot}'; slots: {sorted(self._encoders)}")
        return self._encoders[slot].encode(slot, x)

    def head(self, features: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """``{slot: [B, W, D]}`` raw features → ``[B]`` newtons, by the head's backend."""
        return self._head.head(features)


def onnx_where_asked(
    torch_backend: TorchBackend, onnx: InferenceBackend, onnx_slots: Iterable[str] | None = None
) -> InferenceBackend:
    """The onnx backend for ``onnx_slots`` (encoder slots and/or ``head``; None: all of them), the torch
    one for the rest: ``onnx`` itself when it runs everything, else a :class:`SlotBackends`."""
    every = {*torch_backend.slots, "head"}
    wanted = every if onnx_slots is None else set(onnx_slots)
    unknown = sorted(wanted - every)
    if unknown:
        raise ValueError(
            f"onnx_slots: unknown slot(s) {unknown}; this checkpoint has {sorted(torch_backend.slots)} and head"
        )
    if wanted == every:
        return onnx
    encoders = {slot: onnx for slot in torch_backend.slots if slot in wanted}
    return SlotBackends(encoders, head=onnx if "head" in wanted else torch_backend, default=torch_backend)


def _intrinsics(value: Intrinsics | Mapping[str, float] | None) -> Intrinsics | None:
    if value is None or isinstance(value, Intrinsics):
        return value
    try:
        return Intrinsics(**{k: float(value[k]) for k in ("fx", "fy", "cx", "cy")})
    except (KeyError, TypeError) as exc:
        raise ValueError(f"intrinsics: expected fx, fy, cx, cy (pixels), got {value!r}") from exc


class FrameConverter:
    """One raw frame → each modality's model input ``[1, ...]``, with the training preprocessing.

    ``keys`` are the modalities the model reads. ``points`` is the checkpoint's point-cloud spec
    (``provenance["points"]``); ``rest_depth`` (``[h, w]`` in depth units, 0 = invalid) is needed by the
    ``deformation`` and ``indentation`` inputs and by clouds with a displacement channel, ``rest_rgb``
    (``[H, W, 3]`` uint8, the same view's rest image) by ``rgb_change``; ``intrinsics``
    (of the depth image) by ``points`` and ``indentation``; ``meta`` holds what ``indentation`` reads
    (``camera_from_specimen``, ``state_fields``). Requirements are checked here, once, naming the argument.
    The converter keeps one one-frame recording, so what is derived from the rest depth (the rest surface
    of ``indentation``) is built once, not per frame.
    """

    def __init__(
        self,
        keys: Iterable[str],
        points: PointCloudSpec | Mapping[str, Any] | None = None,
        rest_depth: np.ndarray | None = None,
        intrinsics: Intrinsics | Mapping[str, float] | None = None,
        depth_scale: float = 0.001,
        meta: Mapping[str, Any] | None = None,
        rest_rgb: np.ndarray | None = None,
    ) -> None:
        self.keys = tuple(sorted(set(keys)))
        unknown = [k for k in self.keys if k not in MODALITIES]
        if unknown:
            raise ValueError(f"keys: unknown modality {unknown}; valid: {', '.join(MODALITIES)}")
        self.points = points if isinstance(points, PointCloudSpec) else PointCloudSpec.from_config(points)
        self.intrinsics = _intrinsics(intrinsics)
        self.depth_scale = float(depth_scale)
        self.meta = dict(meta or {})
        #: the raw frame entries the modalities need, e.g. ("depth", "rgb")
        self.frame_keys = tuple(sorted({f for k in self.keys for f in FRAME_KEYS[k]}))
        rest_users = [k for k in self.keys if uses_rest_depth(k, self.points) and k not in REST_IMAGE_INPUTS]
        if rest_users and rest_depth is None:
            raise ValueError(
                f"rest_depth: the checkpoint's encoders read {rest_users}, computed from the rest-state "
                "depth; give rest_depth= ([h, w] in depth units, e.g. forcevision.data.deformation."
                "estimate_rest_depth of the recording's frames)"
            )
        self.rest_depth = None if rest_depth is None else np.asarray(rest_depth)
        if self.rest_depth is not None and self.rest_depth.ndim != 2:
            raise ValueError(f"rest_depth: expected [h, w] depth, got shape {self.rest_depth.shape}")
        image_users = [k for k in self.keys if k in REST_IMAGE_INPUTS]
        if image_users and rest_rgb is None:
            raise ValueError(
                f"rest_rgb: the checkpoint's encoders read {image_users}, computed from the rest-state image; "
                "give rest_rgb= ([H, W, 3] uint8 RGB, e.g. forcevision.data.deformation.estimate_rest_image of "
                "the recording's frames)"
            )
        self.rest_rgb = None if rest_rgb is None else np.asarray(rest_rgb)
        if self.rest_rgb is not None and (
            self.rest_rgb.dtype != np.uint8 or self.rest_rgb.ndim != 3 or self.rest_rgb.shape[-1] != 3
        ):
            raise ValueError(
                f"rest_rgb: expected uint8 [H, W, 3] RGB, got {self.rest_rgb.dtype} {self.rest_rgb.shape}"
            )
        geometric = [k for k in self.keys if k in ("points", "indentation")]
        if geometric and self.intrinsics is None:
            raise ValueError(
                f"intrinsics: the checkpoint's encoders read {geometric}, which back-project depth; give "
                "intrinsics= (the depth image's fx, fy, cx, cy in pixels, e.g. recording.intrinsics)"
            )
        self._recording: Recording | None = None

    def _arrays(self, frame: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The frame's entries as one-frame stacks, checked; placeholders for entries the model ignores."""
        missing = [k for k in self.frame_keys if frame.get(k) is None]
        if missing:
            raise ValueError(
                f"frame: no {missing[0]!r} entry, but the checkpoint's encoders read {list(self.keys)} and "
                f"need {list(self.frame_keys)} in every frame (the frame has {sorted(frame)})"
            )
        out = {
            "rgb": np.zeros((1, 1, 1, 3), np.uint8),
            "depth": np.zeros((1, 1, 1), np.uint16),
            "state": None,
        }
        if "rgb" in self.frame_keys:
            rgb = np.asarray(frame["rgb"])
            if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[-1] != 3:
                raise ValueError(
                    f"frame['rgb']: expected uint8 [H, W, 3] in RGB order, got {rgb.dtype} {rgb.shape}"
                )
            if self.rest_rgb is not None and rgb.shape != self.rest_rgb.shape:
                raise ValueError(
                    f"frame['rgb']: shape {rgb.shape} differs from rest_rgb's {self.rest_rgb.shape}"
                )
            out["rgb"] = rgb[None]
        if "depth" in self.frame_keys:
            depth = np.asarray(frame["depth"])
            if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.number):
                raise ValueError(
                    f"frame['depth']: expected [H, W] depth in depth_scale units (uint16), got "
                    f"{depth.dtype} {depth.shape}"
                )
            if self.rest_depth is not None and depth.shape != self.rest_depth.shape:
                raise ValueError(
                    f"frame['depth']: shape {depth.shape} differs from rest_depth's {self.rest_depth.shape}"
                )
            out["depth"] = depth[None]
        if "state" in self.frame_keys:
            state = np.asarray(frame["state"], dtype=np.float32)
            if state.ndim != 1:
                raise ValueError(
                    f"frame['state']: expected a 1-D robot state vector, got shape {state.shape}"
                )
            out["state"] = state[None]
        return out

    def _one_frame_recording(self, arrays: Mapping[str, np.ndarray | None]) -> Recording:
        rec = self._recording
        if rec is None:
            rec = Recording(
                name="stream",
                rgb=arrays["rgb"],
                depth=arrays["depth"],
                force=np.zeros((1, 3), np.float32),
                t=np.zeros(1, np.int64),
                intrinsics=self.intrinsics or Intrinsics(1.0, 1.0, 0.0, 0.0),
                depth_scale=self.depth_scale,
                state=arrays["state"],
                meta=self.meta,
                rest_depth=self.rest_depth,
                rest_rgb=self.rest_rgb,
            )
            self._recording = rec
            return rec
        rec.rgb, rec.depth, rec.state = arrays["rgb"], arrays["depth"], arrays["state"]
        return rec

    def __call__(self, frame: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """``{modality: Tensor[1, ...]}`` for one raw frame (a mapping with ``rgb``, ``depth``, ``state``)."""
        recording = self._one_frame_recording(self._arrays(frame))
        inputs = frame_inputs(recording, np.zeros(1, np.int64), self.keys, self.points)
        return {key: torch.from_numpy(value) for key, value in inputs.items()}


def frame_to_inputs(
    frame: Mapping[str, Any],
    points: PointCloudSpec | Mapping[str, Any] | None,
    rest_depth: np.ndarray | None,
    keys: Iterable[str],
    *,
    intrinsics: Intrinsics | Mapping[str, float] | None = None,
    depth_scale: float = 0.001,
    meta: Mapping[str, Any] | None = None,
    rest_rgb: np.ndarray | None = None,
) -> dict[str, torch.Tensor]:
    """One raw frame → ``{modality: Tensor[1, ...]}`` for ``keys``, preprocessed as in training.

    A one-off :class:`FrameConverter`; for a stream of frames keep one converter instead (it builds what
    depends only on the rest depth once).
    """
    return FrameConverter(keys, points, rest_depth, intrinsics, depth_scale, meta, rest_rgb)(frame)


def recording_features(
    backend: InferenceBackend,
    recording: Recording,
    points: PointCloudSpec | None = None,
    batch_size: int = 64,
) -> dict[str, torch.Tensor]:
    """Raw features of every frame of a recording, ``{slot: [1, T, D]}``, each frame encoded once.

    The offline counterpart of a stream (``TorchBackend.sequence`` takes them); ``points`` defaults to the
    backend's (the checkpoint's) spec. A recording whose encoders need its rest depth must have one set.
    """
    spec = points or getattr(backend, "points", None) or PointCloudSpec()
    n = len(recording)
    out: dict[str, list[torch.Tensor]] = {slot: [] for slot in backend.slots}
    for start in range(0, n, batch_size):
        frames = np.arange(start, min(start + batch_size, n), dtype=np.int64)
        inputs = frame_inputs(recording, frames, set(backend.slots.values()), spec)
        for slot, key in backend.slots.items():
            out[slot].append(backend.encode(slot, torch.from_numpy(inputs[key])))
    return {slot: torch.cat(parts)[None] for slot, parts in out.items()}
