"""What the streaming bench times per composition: its sequential and pipelined configurations, resolved for a device.

A configuration names what each encoder slot runs at: a torch precision (``32``, ``bf16``, ``auto``),
``int8`` (an onnxruntime int8 graph of an image slot), or a torch engine
(:data:`~forcevision.inference.torch_slots.INDUCTOR`, :data:`~forcevision.inference.torch_slots.INT8_INDUCTOR`),
and which slots (and the head) run in onnxruntime. :func:`resolved_configs` resolves ``auto`` for a device and
drops the twins it makes; :func:`plan` lists the runs of a composition, sequential then pipelined.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from forcevision.inference.torch_slots import ENGINES as TORCH_ENGINES
from forcevision.inference.torch_slots import INDUCTOR, INT8_INDUCTOR
from forcevision.utils.precision import auto_precision, resolve_precision

__all__ = ["PIPELINE_CONFIGS", "STREAM_CONFIGS", "Backends", "PlannedRun", "plan", "resolved_configs"]

#: streaming configurations timed per composition: (name, precision per slot, channels_last, slots in
#: onnxruntime). The first of each is the reference the others are compared with. ``auto`` is bf16 where
#: this CPU computes it natively, else fp32 (``forcevision.utils.precision``), and ``{auto}`` in a name is
#: what it resolved to: on an AVX2-only CPU, where bf16 is emulated (~150× slower), the ``auto``
#: configurations run fp32, and one that is then another's twin is not timed twice. ``int8`` runs the image
#: slot as an int8 onnxruntime graph (static QDQ, calibrated on the bench's frames; ``forcevision.benchmarks.stream.backend_for``).
STREAM_CONFIGS: dict[str, list[tuple[str, dict[str, str], bool, tuple[str, ...]]]] = {
    "lite_pointnet_causal": [
        ("torch fp32", {}, True, ()),
        ("onnxruntime fp32", {}, False, ("rgb", "points", "head")),
        ("onnxruntime lite0 + head, torch PointNet {auto}", {"points": "auto"}, False, ("rgb", "head")),
        ("torch, PointNet {auto}", {"points": "auto"}, True, ()),
        (
            "onnxruntime int8 lite0 + fp32 head, torch PointNet {auto}",
            {"rgb": "int8", "points": "auto"},
            False,
            ("head",),
        ),
        ("onnxruntime int8 lite0 + fp32 PointNet + head", {"rgb": "int8"}, False, ("points", "head")),
        ("torch, lite0 compiled (inductor)", {"rgb": INDUCTOR}, False, ()),
        (
            "torch, lite0 compiled, PointNet int8 (inductor)",
            {"rgb": INDUCTOR, "points": INT8_INDUCTOR},
            False,
            (),
        ),
    ],
    "rpctcn_vgg16": [
        ("torch VGG16 fp32", {}, True, ()),
        ("torch VGG16 {auto}", {"rgb": "auto"}, True, ()),
        ("torch VGG16 {auto}, PointNet {auto}", {"rgb": "auto", "points": "auto"}, True, ()),
        ("onnxruntime int8 VGG16, torch PointNet {auto}", {"rgb": "int8", "points": "auto"}, False, ()),
        (
            "torch int8 VGG16 + PointNet (inductor)",
            {"rgb": INT8_INDUCTOR, "points": INT8_INDUCTOR},
            False,
            (),
        ),
    ],
    "dh_tcn_causal": [
        ("torch fp32", {}, False, ()),
        ("onnxruntime fp32", {}, False, ("deformation", "head")),
    ],
}


#: pipelined configurations (``forcevision.inference.stream_pipeline.PipelinedStream``) timed per composition
#: beside the sequential ones: (name, the STREAM_CONFIGS entry whose backends it pipelines,
#: onnxruntime intra-op threads per session (None: torch's count), PipelinedStream keywords). Stage
#: ``prepare`` decodes, computes the points and runs ``early_slots``; stage ``model`` the rest and the head.
PIPELINE_CONFIGS: dict[str, list[tuple[str, str, int | None, dict[str, Any]]]] = {
    "lite_pointnet_causal": [
        (
            "pipelined: decode, points, PointNet {auto} (1 thread) → onnxruntime lite0 + head (1 thread)",
            "onnxruntime lite0 + head, torch PointNet {auto}",
            1,
            {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 1},
        ),
        (
            "pipelined: decode, points, PointNet {auto} (1 thread) → onnxruntime lite0 + head (2 threads)",
            "onnxruntime lite0 + head, torch PointNet {auto}",
            2,
            {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 1},
        ),
        (
            "pipelined, 3 stages: decode, points → PointNet {auto} (1 thread) → onnxruntime lite0 + head "
            "(1 thread)",
            "onnxruntime lite0 + head, torch PointNet {auto}",
            1,
            {"early_slots": ["points"], "early_thread": True, "prepare_threads": 1, "model_threads": 1},
        ),
        (
            "pipelined: decode, points → PointNet {auto} + onnxruntime lite0 + head (2 threads)",
            "onnxruntime lite0 + head, torch PointNet {auto}",
            2,
            {"early_slots": [], "prepare_threads": 1, "model_threads": 2},
        ),
        (
            "pipelined: decode, points, PointNet {auto} (1 thread) → onnxruntime int8 lite0 + head (1 thread)",
            "onnxruntime int8 lite0 + fp32 head, torch PointNet {auto}",
            1,
            {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 1},
        ),
        (
            "pipelined, 3 stages: decode, points → PointNet {auto} (1 thread) → onnxruntime int8 lite0 + head "
            "(1 thread)",
            "onnxruntime int8 lite0 + fp32 head, torch PointNet {auto}",
            1,
            {"early_slots": ["points"], "early_thread": True, "prepare_threads": 1, "model_threads": 1},
        ),
        (
            "pipelined: decode, points, onnxruntime PointNet fp32 (1 thread) → onnxruntime int8 lite0 + head "
            "(1 thread)",
            "onnxruntime int8 lite0 + fp32 PointNet + head",
            1,
            {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 1},
        ),
    ],
    "rpctcn_vgg16": [
        (
            "pipelined: decode, points (1 thread) → torch int8 VGG16 + PointNet (inductor) + head (2 threads)",
            "torch int8 VGG16 + PointNet (inductor)",
            None,
            {"early_slots": [], "prepare_threads": 1, "model_threads": 2},
        ),
        (
            "pipelined: decode, points, PointNet (1 thread) → VGG16 {auto} + head (2 threads)",
            "torch VGG16 {auto}",
            None,
            {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 2},
        ),
        (
            "pipelined: decode, points, PointNet {auto} (1 thread) → onnxruntime int8 VGG16 (2 threads) + head",
            "onnxruntime int8 VGG16, torch PointNet {auto}",
            2,
            {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 1},
        ),
    ],
}


#: a sequential stream's backends: torch precision per slot, channels_last, slots in onnxruntime
Backends = tuple[dict[str, str], bool, tuple[str, ...]]
#: one timed run: label, the sequential stream it pipelines, onnxruntime threads, PipelinedStream keywords
PlannedRun = tuple[str, str | None, int | None, Mapping[str, Any] | None]


def _auto_name(device: str) -> str:
    """How a configuration's name shows what ``auto`` resolved to on ``device``: ``bf16`` or ``fp32``."""
    return "bf16" if auto_precision(device) == "bf16" else "fp32"


def resolved_configs(name: str, device: str = "cpu") -> tuple[dict[str, Backends], dict[str, str]]:
    """:data:`STREAM_CONFIGS` ``[name]`` on ``device``: ``{label: (precision per slot, channels_last, onnx
    slots)}`` with ``auto`` resolved in the precisions and the labels, and ``{label: twin}`` for the
    entries (resolved labels) that resolved to an earlier entry's backends and are not timed again."""
    kept: dict[str, Backends] = {}
    twins: dict[str, str] = {}
    for label, precision, channels_last, onnx_slots in STREAM_CONFIGS[name]:
        resolved = {
            slot: p if p in TORCH_ENGINES else resolve_precision(p, device, f"STREAM_CONFIGS['{name}']")
            for slot, p in precision.items()
        }
        spec = ({k: v for k, v in resolved.items() if v != "32"}, bool(channels_last), tuple(onnx_slots))
        label = label.format(auto=_auto_name(device))
        twin = next((other for other, seen in kept.items() if seen == spec), None)
        if twin is not None:
            if twin != label:  # an entry resolved to the very one before it (VGG16 auto as fp32): not a row
                twins[label] = twin
        else:
            kept[label] = spec
    return kept, twins


def plan(
    name: str, pipelined: bool, device: str = "cpu"
) -> tuple[dict[str, Backends], list[PlannedRun], dict[str, str]]:
    """The sequential backends, the runs (label, the sequential stream it pipelines, onnxruntime threads,
    PipelinedStream keywords) and the twins not timed again, of composition ``name``."""
    sequential, twins = resolved_configs(name, device)
    plan: list[PlannedRun] = [(label, None, None, None) for label in sequential]
    shown = _auto_name(device)
    for label, base, ort_threads, pipeline in PIPELINE_CONFIGS.get(name, []) if pipelined else []:
        label, base = label.format(auto=shown), base.format(auto=shown)
        base = twins.get(base, base)
        if base not in sequential:
            raise ValueError(
                f"PIPELINE_CONFIGS['{name}']: '{label}' pipelines '{base}', which is not one of "
                f"STREAM_CONFIGS['{name}'] ({sorted(sequential)})"
            )
        plan.append((label, base, ort_threads, pipeline))
    return sequential, plan, twins
