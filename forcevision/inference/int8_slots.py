"""``precision: int8`` for a model's encoder slots: which slots run int8, their calibration frames, the runners.

``int8`` quantises the image encoders (``rgb`` / ``rgb_change`` slots) with
:func:`~forcevision.inference.int8.quantize_image_encoder`; the other slots (PointNet, depth, state) run
in fp32, so a global ``precision: int8`` means "image encoders int8, the rest fp32", and a per-slot
mapping may name int8 for image slots only. Calibration frames are a fixed, evenly spread sample of the
training frames (:data:`CALIBRATION_FRAMES` of them), so the same data gives the same quantised graph.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from forcevision.data.frames import PointCloudSpec, frame_inputs
from forcevision.data.recording import Recording
from forcevision.data.windows import evenly_spaced
from forcevision.inference.backends import InferenceBackend, SlotBackends
from forcevision.inference.int8 import IMAGE_INPUTS, Int8Encoder, Int8Options, quantize_image_encoder

__all__ = [
    "CALIBRATION_FRAMES",
    "INT8",
    "Int8Backend",
    "calibration_inputs",
    "calibration_sample",
    "int8_slots",
    "quantize_slots",
    "split_precision",
    "with_int8",
]

INT8 = "int8"
#: calibration frames per image encoder: enough for stable activation ranges, a few seconds to run
CALIBRATION_FRAMES = 32


def _is_int8(value: object) -> bool:
    return str(value).strip().lower() == INT8


def split_precision(
    precision: str | Mapping[str, str], slots: Mapping[str, str], key: str = "precision"
) -> tuple[str | dict[str, str], list[str]]:
    """``(what torch runs, the int8 slots)`` for a precision (a string or per slot) over ``slots``
    (slot → modality): int8 slots run ``"32"`` in torch (their int8 runner replaces them); ``int8`` on a
    slot that is not an image encoder is an error naming ``key.<slot>``."""
    if not isinstance(precision, Mapping):
        if not _is_int8(precision):
            return str(precision), []
        return "32", [slot for slot, modality in slots.items() if modality in IMAGE_INPUTS]
    wanted = {str(slot): str(value) for slot, value in precision.items()}
    int8 = [slot for slot, value in wanted.items() if _is_int8(value)]
    for slot in int8:
        if slot in slots and slots[slot] not in IMAGE_INPUTS:
            raise ValueError(
                f"{key}.{slot}: int8 quantises image encoders ({', '.join(IMAGE_INPUTS)} input) only; slot "
                f"'{slot}' reads {slots[slot]!r}: use 32, bf16 or auto"
            )
    return {slot: ("32" if slot in int8 else value) for slot, value in wanted.items()}, int8


def int8_slots(estimator: Any) -> list[str]:
    """The encoder slots ``precision: int8`` quantises: those reading images."""
    return [slot for slot, enc in estimator.encoder_slots().items() if enc.input_key in IMAGE_INPUTS]


def calibration_sample(
    frames: Mapping[int, np.ndarray], at_most: int = CALIBRATION_FRAMES
) -> dict[int, np.ndarray]:
    """At most ``at_most`` of the given frames in all, evenly spread over each recording's (deterministic)."""
    total = sum(len(v) for v in frames.values())
    if total <= at_most:
        return {rec: np.asarray(idx) for rec, idx in frames.items()}
    return {
        rec: evenly_spaced(np.asarray(idx), max(1, round(len(idx) * at_most / total)))
        for rec, idx in frames.items()
        if len(idx)
    }


def calibration_inputs(
    recordings: Sequence[Recording], frames: Mapping[int, np.ndarray], input_key: str, points: PointCloudSpec
) -> Tensor:
    """The model inputs (``[N, C, H, W]`` uint8) of ``frames`` (per recording index) for ``input_key``."""
    parts = [
        frame_inputs(recordings[rec], np.asarray(idx, np.int64), (input_key,), points)[input_key]
        for rec, idx in sorted(frames.items())
        if len(idx)
    ]
    if not parts:
        raise ValueError("precision int8: no frames to calibrate the quantised image encoder on")
    return torch.from_numpy(np.concatenate(parts))


def quantize_slots(
    estimator: Any,
    recordings: Sequence[Recording],
    frames: Mapping[int, np.ndarray],
    points: PointCloudSpec,
    cache_dir: str | os.PathLike[str] | None = None,
    *,
    at_most: int = CALIBRATION_FRAMES,
    options: Int8Options | None = None,
    log: Any = None,
) -> dict[str, Int8Encoder]:
    """An int8 runner per image slot of ``estimator``, calibrated on a spread sample of ``frames`` (the
    training frames, per recording index); cached under ``cache_dir`` (None: not kept)."""
    sample = calibration_sample(frames, at_most)
    encoders = estimator.encoder_slots()
    return {
        slot: quantize_image_encoder(
            encoders[slot],
            calibration_inputs(recordings, sample, encoders[slot].input_key, points),
            cache_dir,
            options=options,
            log=log,
        )
        for slot in int8_slots(estimator)
    }


class Int8Backend:
    """The int8 runners of some slots as an :class:`~forcevision.inference.backends.InferenceBackend`
    (encoders only: a :class:`~forcevision.inference.backends.SlotBackends` gives the head to another)."""

    def __init__(self, like: InferenceBackend, runners: Mapping[str, Int8Encoder]) -> None:
        self.slots: dict[str, str] = dict(like.slots)
        self.lookbehind: int = int(like.lookbehind)
        self.lookahead: int = int(like.lookahead)
        self.runners = dict(runners)

    def encode(self, slot: str, x: Tensor) -> Tensor:
        """``[N, C, H, W]`` uint8 frames of an int8 slot → ``[N, D]`` raw float32 features."""
        if slot not in self.runners:
            raise ValueError(f"encode: slot '{slot}' has no int8 runner; int8 slots: {sorted(self.runners)}")
        return self.runners[slot](x)

    def head(self, features: Mapping[str, Tensor]) -> Tensor:
        raise NotImplementedError("Int8Backend runs encoders only; the head runs in the model's backend")


def with_int8(backend: InferenceBackend, runners: Mapping[str, Int8Encoder]) -> InferenceBackend:
    """``backend`` with the ``runners``' slots run int8 (``backend`` itself when there are none)."""
    if not runners:
        return backend
    int8 = Int8Backend(backend, runners)
    return SlotBackends(dict.fromkeys(runners, int8), head=backend, default=backend)
