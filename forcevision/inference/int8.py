"""Static int8 image encoders: onnxruntime's QDQ quantiser over the encoder's ONNX graph, calibrated on frames.

``precision: int8`` runs an image encoder (``rgb`` / ``rgb_change`` input) as an int8 graph in onnxruntime:
the encoder is exported as ``python -m forcevision export`` does (uint8 frames in, raw features out, the
preprocessing inside), quantised statically (per-channel int8 weights, uint8 activations whose ranges come
from calibration frames) and run by :class:`Int8Encoder`, which has the fp32 encoder's call contract. Why:
on the AVX-512-VNNI EPYC this was measured on (bench/int8.py), VGG16 runs several times faster than fp32
and EfficientNet-Lite0 about twice as fast, where bf16 autocast gains little or loses.

Leading convolutions stay in float where int8 would change the features too much (EfficientNet-Lite0's
first layers see per-channel ranges a per-tensor activation scale cannot hold): with ``float_convs=None``
the fewest of :data:`FLOAT_CONV_LADDER` are kept whose features on the calibration frames differ from fp32
by at most ``tolerance`` (median of ||f_int8 − f_fp32|| / ||f_fp32||). A quantised graph is cached on disk,
keyed by the encoder (config name, weights, input spec), the calibration frames and the options, so a
feature cache, an evaluation and a stream that quantise the same encoder on the same frames share it.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import json
import logging
import os
import tempfile
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from forcevision.data.features import weights_fingerprint
from forcevision.inference.onnx_backend import ort_session
from forcevision.inference.onnx_graph import FEATURES_OUTPUT, export_graph
from forcevision.inference.onnx_ops import AA_RESIZE_OPSET
from forcevision.utils.cpu import cpu_flags
from forcevision.utils.outputs import atomic_write_text
from forcevision.utils.progress import logger_level

__all__ = [
    "FLOAT_CONV_LADDER",
    "IMAGE_INPUTS",
    "INT8_FORMAT",
    "Int8Encoder",
    "Int8Options",
    "has_vnni",
    "import_quantization",
    "int8_key",
    "quantize_image_encoder",
    "relative_difference",
]

#: the encoder inputs int8 quantisation is for: uint8 frames (and frame ⊕ rest image)
IMAGE_INPUTS = ("rgb", "rgb_change")
#: bumped when the graph a key names would change (export, quantiser settings): old entries are not read
INT8_FORMAT = 1
#: the op types quantised; the preprocessing (Cast, Sub, Div, Resize) and the shape arithmetic of
#: "same" padding stay float (quantising the pad sizes' Div/Mul breaks the graph's shapes)
QUANTISED_OPS = (
    "Conv",
    "MatMul",
    "Gemm",
    "Add",
    "Clip",
    "Relu",
    "MaxPool",
    "GlobalAveragePool",
    "AveragePool",
    "Flatten",
)
#: leading convolutions kept in float, tried in this order until the features are within tolerance
FLOAT_CONV_LADDER = (0, 2, 4, 8, 16, 32)
_WEIGHTED_OPS = ("Conv", "Gemm", "MatMul")
_CALIBRATION_BATCH = 8
#: the CPU flags of an int8 dot product without intermediate saturation (onnxruntime's u8s8 kernels)
_VNNI_FLAGS = ("avx512_vnni", "avx_vnni", "amx_int8")
log = logging.getLogger(__name__)


def import_quantization() -> tuple[Any, Any]:
    """``(onnx, onnxruntime.quantization)``, or an ImportError that names the extra to install."""
    try:
        import onnx
        import onnxruntime
        from onnxruntime import quantization
    except ImportError as exc:
        raise ImportError(
            "precision int8 quantises the image encoder with onnxruntime, which is not installed: "
            "pip install 'forcevision[onnx]' (onnx and onnxruntime)"
        ) from exc
    onnxruntime.set_default_logger_severity(3)
    return onnx, quantization


def has_vnni(flags: list[str] | None = None) -> bool:
    """Whether the CPU has a VNNI int8 dot product (else onnxruntime's u8s8 kernels can saturate: weights
    are then quantised to 7 bits, ``reduce_range``)."""
    return any(flag in _VNNI_FLAGS for flag in (cpu_flags() if flags is None else flags))


@dataclass(frozen=True)
class Int8Options:
    """How an encoder is quantised. ``reduce_range`` None → 7-bit weights where the CPU has no VNNI;
    ``float_convs`` None → searched on :data:`FLOAT_CONV_LADDER` against ``tolerance``."""

    reduce_range: bool | None = None
    float_convs: int | None = None
    tolerance: float = 0.07  # about bf16 autocast's difference for EfficientNet-Lite0 (0.054, bench/int8.py)

    def resolved(self) -> Int8Options:
        """The options with ``reduce_range`` decided for this CPU (what the cache key records)."""
        reduce = (not has_vnni()) if self.reduce_range is None else bool(self.reduce_range)
        if self.float_convs is not None and int(self.float_convs) < 0:
            raise ValueError(f"float_convs: expected a number of convolutions ≥ 0, got {self.float_convs!r}")
        if not float(self.tolerance) > 0:
            raise ValueError(f"tolerance: expected a positive relative difference, got {self.tolerance!r}")
        return Int8Options(reduce, self.float_convs, float(self.tolerance))


def relative_difference(features: np.ndarray, reference: np.ndarray) -> float:
    """Median over frames of ``||features − reference|| / ||reference||`` (0 for identical features)."""
    a, b = np.asarray(features, np.float64), np.asarray(reference, np.float64)
    norm = np.maximum(np.linalg.norm(b, axis=1), 1e-12)
    return float(np.median(np.linalg.norm(a - b, axis=1) / norm))


def _check_frames(encoder: nn.Module, frames: Tensor) -> Tensor:
    key = getattr(encoder, "input_key", None)
    if key not in IMAGE_INPUTS:
        raise ValueError(
            f"precision int8: only image encoders ({', '.join(IMAGE_INPUTS)} input) are quantised; "
            f"{getattr(encoder, 'component_name', type(encoder).__name__)} reads {key!r}"
        )
    frames = torch.as_tensor(frames)
    if frames.dtype != torch.uint8 or frames.ndim != 4 or len(frames) == 0:
        raise ValueError(
            f"calibration_frames: expected uint8 model inputs [N ≥ 1, C, H, W] as the data layer delivers "
            f"them, got {frames.dtype} {tuple(frames.shape)}"
        )
    return frames.contiguous()


def int8_key(encoder: nn.Module, calibration_frames: Tensor, options: Int8Options) -> str:
    """The cache key of a quantised encoder: component, weights, input spec, calibration frames, options,
    onnxruntime version (its quantiser writes the graph)."""
    frames = _check_frames(encoder, calibration_frames)
    h = hashlib.blake2b(digest_size=8)
    h.update(frames.numpy().tobytes())
    spec = {
        "format": INT8_FORMAT,
        "encoder": getattr(encoder, "component_name", type(encoder).__name__),
        "weights": weights_fingerprint(encoder),
        "input": getattr(encoder, "input_spec", None),
        "calibration": {"shape": list(frames.shape), "hash": h.hexdigest()},
        "options": asdict(options),
        "onnxruntime": _version("onnxruntime"),
    }
    digest = hashlib.blake2b(json.dumps(spec, sort_keys=True, default=str).encode(), digest_size=10)
    return digest.hexdigest()


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


class Int8Encoder:
    """An int8 encoder graph in onnxruntime with the fp32 encoder's contract: ``[N, C, H, W]`` uint8 → ``[N, D]``.

    ``info`` says how it was made (the key, ``float_convs`` kept in float, the calibration frames'
    ``relative_difference`` to fp32, the options). ``cache_token`` is what a feature cache keys its
    features by. Runs on the CPU; the output is a float32 CPU tensor.
    """

    def __init__(
        self, path: Path, info: dict[str, Any], input_key: str, out_dim: int, threads: int | None = None
    ) -> None:
        self.path = Path(path)
        self.info = dict(info)
        self.input_key = input_key
        self.out_dim = int(out_dim)
        self.frame_shape = tuple(int(d) for d in info["frame_shape"])
        self.cache_token = str(info["key"])
        self.session = ort_session(self.path, threads, spinning=False)
        self.input_name = self.session.get_inputs()[0].name

    def __call__(self, x: Tensor) -> Tensor:
        """``[N, C, H, W]`` uint8 frames → ``[N, D]`` float32 features (CPU)."""
        if x.ndim != 4 or tuple(x.shape[1:]) != self.frame_shape:
            raise ValueError(
                f"int8 encoder: expects frames [N, {', '.join(map(str, self.frame_shape))}] (the calibration "
                f"frames' shape), got {tuple(x.shape)}; quantise again for other frames"
            )
        if x.shape[0] == 0:
            return torch.zeros(0, self.out_dim)
        array = np.ascontiguousarray(x.detach().cpu().to(torch.uint8).numpy())
        (out,) = self.session.run(None, {self.input_name: array})
        return torch.from_numpy(out)


def _quiet_quantiser() -> contextlib.AbstractContextManager[None]:
    """onnxruntime's quantiser logs advice through the root logger on every call: silence it meanwhile."""
    return logger_level(None, logging.ERROR)


class _Frames:
    """A CalibrationDataReader over uint8 frames in batches (onnxruntime asks for ``get_next``)."""

    def __init__(self, name: str, frames: np.ndarray) -> None:
        self._batches = iter(
            [{name: frames[i : i + _CALIBRATION_BATCH]} for i in range(0, len(frames), _CALIBRATION_BATCH)]
        )

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._batches, None)


def _features(path: Path, name: str, frames: np.ndarray) -> np.ndarray:
    """The graph's features of ``frames``, a calibration batch at a time (bounded activation memory)."""
    session = ort_session(path, spinning=False)
    step = _CALIBRATION_BATCH
    return np.concatenate(
        [session.run(None, {name: frames[i : i + step]})[0] for i in range(0, len(frames), step)]
    )


def _weighted_nodes(onnx: Any, path: Path) -> list[str]:
    """The names of the graph's convolutions and matrix products, in graph order."""
    graph = onnx.load(str(path), load_external_data=False).graph
    return [node.name for node in graph.node if node.op_type in _WEIGHTED_OPS]


def _build(
    encoder: nn.Module, frames: Tensor, options: Int8Options, work: Path, say: Any
) -> tuple[Path, dict[str, Any]]:
    """Export, pre-process and quantise in ``work``; the chosen graph and how it was chosen."""
    onnx, quantization = import_quantization()
    key = encoder.input_key
    fp32, pre = work / "fp32.onnx", work / "pre.onnx"
    axes = {key: {0: "N"}, FEATURES_OUTPUT: {0: "N"}}
    was_training = encoder.training
    try:
        export_graph(
            encoder.eval(), (frames[:2],), fp32, [key], FEATURES_OUTPUT, axes, AA_RESIZE_OPSET, "int8"
        )
    finally:
        encoder.train(was_training)
    with _quiet_quantiser():
        quantization.shape_inference.quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
    array = frames.numpy()
    reference = _features(pre, key, array)
    nodes = _weighted_nodes(onnx, pre)
    ladder = [options.float_convs] if options.float_convs is not None else list(FLOAT_CONV_LADDER)
    tried: dict[int, float] = {}
    # the activation ranges are computed once and reused by every try (where quantize_static can: recent
    # onnxruntime has calibration_cache_path; older ones calibrate again per try)
    reuse = "calibration_cache_path" in inspect.signature(quantization.quantize_static).parameters
    calibration = {"calibration_cache_path": str(work / "ranges.json")} if reuse else {}
    for lead in sorted({min(int(k), len(nodes)) for k in ladder}):
        out = work / f"int8-{lead}.onnx"
        with _quiet_quantiser():
            quantization.quantize_static(
                str(pre),
                str(out),
                _Frames(key, array),
                **calibration,
                quant_format=quantization.QuantFormat.QDQ,
                per_channel=True,
                reduce_range=bool(options.reduce_range),
                activation_type=quantization.QuantType.QUInt8,
                weight_type=quantization.QuantType.QInt8,
                op_types_to_quantize=list(QUANTISED_OPS),
                nodes_to_exclude=nodes[:lead],
                calibrate_method=quantization.CalibrationMethod.MinMax,
            )
        tried[lead] = relative_difference(_features(out, key, array), reference)
        say(f"int8: {lead} leading convolution(s) in float → relative difference {tried[lead]:.4f}")
        if tried[lead] <= options.tolerance:
            break
    chosen = next((k for k, v in tried.items() if v <= options.tolerance), min(tried, key=tried.get))
    if tried[chosen] > options.tolerance:
        log.warning(
            "int8: %s differs from fp32 by %.3f (> tolerance %.3f) even with %d leading convolution(s) in "
            "float; its features are those of the closest graph tried",
            getattr(encoder, "component_name", type(encoder).__name__),
            tried[chosen],
            options.tolerance,
            chosen,
        )
    info = {
        "float_convs": chosen,
        "convs": len(nodes),
        "relative_difference": round(tried[chosen], 6),
        "tried": {str(k): round(v, 6) for k, v in tried.items()},
        "within_tolerance": tried[chosen] <= options.tolerance,
    }
    return work / f"int8-{chosen}.onnx", info


def _load(path: Path, meta: Path) -> dict[str, Any] | None:
    """A complete cache entry's info (its JSON is written after the graph), else None."""
    if not (path.is_file() and meta.is_file()):
        return None
    try:
        info = json.loads(meta.read_text())
    except (OSError, ValueError):
        return None
    return info if isinstance(info, dict) and info.get("format") == INT8_FORMAT else None


def quantize_image_encoder(
    encoder: nn.Module,
    calibration_frames: Tensor | np.ndarray,
    cache_dir: str | os.PathLike[str] | None = None,
    *,
    options: Int8Options | None = None,
    threads: int | None = None,
    log: Any = None,
) -> Int8Encoder:
    """An int8 runner of ``encoder`` (an image encoder) calibrated on ``calibration_frames`` (its uint8 model
    inputs ``[N, C, H, W]``, e.g. 32 training frames); cached under ``cache_dir`` (None: not kept).

    The graph is written under a temporary name and renamed, its JSON after it: an entry cut short is
    never read. ``threads``: onnxruntime intra-op threads (default torch's count).
    """
    frames = _check_frames(encoder, torch.as_tensor(calibration_frames))
    opts = (options or Int8Options()).resolved()
    say = log or (lambda _msg: None)
    key = int8_key(encoder, frames, opts)
    name = str(getattr(encoder, "component_name", type(encoder).__name__))
    out_dim = int(getattr(encoder, "out_dim"))  # noqa: B009 - every Encoder declares it
    if cache_dir is None:
        with tempfile.TemporaryDirectory(prefix="forcevision-int8-") as work:
            path, info = _build(encoder, frames, opts, Path(work), say)
            info = _info(info, key, opts, frames)
            return Int8Encoder(path, info, encoder.input_key, out_dim, threads)  # the session holds the graph
    root = Path(cache_dir)
    path, meta = root / f"{name}-{key}.onnx", root / f"{name}-{key}.json"
    info = _load(path, meta)
    if info is None:
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=".int8-", dir=root) as work:
            built, info = _build(encoder, frames, opts, Path(work), say)
            info = _info(info, key, opts, frames)
            os.replace(built, path)
        atomic_write_text(meta, json.dumps(info, indent=2) + "\n")
        say(f"int8: quantised {name} → {path}")
    return Int8Encoder(path, info, encoder.input_key, out_dim, threads)


def _info(built: dict[str, Any], key: str, options: Int8Options, frames: Tensor) -> dict[str, Any]:
    """What a cache entry records beside the graph."""
    return {
        "format": INT8_FORMAT,
        "key": key,
        **built,
        "options": asdict(options),
        "calibration_frames": len(frames),
        "frame_shape": list(frames.shape[1:]),
        "onnxruntime": _version("onnxruntime"),
    }
