"""The ONNX graphs of a checkpoint: what each encoder slot reads, the head graph, and one graph's export.

An encoder slot's graph is the encoder alone (model input ``[N, ...]`` as the data layer delivers it → raw
features ``[N, D]``); the head graph maps raw features ``{slot: [B, W, D]}`` through the standardisers,
fusion and temporal head to force in newtons ``[B]`` (:class:`HeadGraph`). :func:`export_graph` runs the
TorchScript exporter with forcevision's extra rules (:mod:`forcevision.inference.onnx_ops`).
"""

from __future__ import annotations

import io
import os
import re
import warnings
import zlib
from collections.abc import Mapping, Sequence
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from forcevision.inference.onnx_ops import ExportError, onnx_symbolics, traceable
from forcevision.utils.outputs import sibling_tempfile

__all__ = [
    "CHECK_BATCH",
    "DYNAMIC_DIMS",
    "FEATURES_OUTPUT",
    "FORCE_OUTPUT",
    "HEAD_FILE",
    "TRACE_BATCH",
    "HeadGraph",
    "encoder_file",
    "export_graph",
    "frame_shape",
    "graph_generator",
    "input_dtype",
    "sample_frames",
]

HEAD_FILE = "head.onnx"
FEATURES_OUTPUT = "features"
FORCE_OUTPUT = "force"
#: per-frame dimensions (after N) that a graph accepts at any size: the state encoder only gathers columns
DYNAMIC_DIMS: dict[str, dict[int, str]] = {"state": {1: "S"}}
#: batch size the graphs are traced with; the check runs a different one, so a baked-in batch shows up
TRACE_BATCH = 2
CHECK_BATCH = 3


# -- what each encoder reads ---------------------------------------------------------------------
def _positive_ints(value: Any, key: str) -> tuple[int, ...]:
    """``value`` as a tuple of positive ints, or a ValueError naming the config key."""
    try:
        dims = tuple(int(v) for v in value)
    except (TypeError, ValueError):
        dims = ()
    if not dims or any(d < 1 for d in dims) or any(isinstance(v, bool) for v in value):
        raise ValueError(f"{key}: expected a list of positive integers (one frame's shape), got {value!r}")
    return dims


def frame_shape(
    slot: str, encoder: nn.Module, shapes: Mapping[str, Any], points: Mapping[str, Any] | None
) -> tuple[int, ...]:
    """One frame's input shape (without N) for ``slot``: ``shapes[modality]``, else derived from the model.

    points: ``[points.n, 3]`` (4 channels with displacement) from the checkpoint's point-cloud spec;
    indentation: ``[tools]``; state: ``[max(fields) + 1]`` (the graph accepts any wider state).
    """
    from forcevision.data.frames import PointCloudSpec

    modality = encoder.input_key
    given = shapes.get(modality)
    if given is not None:
        return _positive_ints(given, f"shapes.{modality}")
    if modality == "points":
        n = int((points or {}).get("n") or PointCloudSpec().n)
        return (n, int(getattr(encoder, "in_channels", 3)))
    if modality == "indentation" and hasattr(encoder, "tools"):
        return (int(encoder.tools),)
    if modality == "state" and getattr(encoder, "fields", None):
        return (max(int(f) for f in encoder.fields) + 1,)
    raise ValueError(
        f"shapes.{modality}: no frame shape for encoder slot '{slot}' (modality {modality}); "
        f"give one, e.g. shapes.{modality}=[C,H,W]"
    )


def input_dtype(modality: str) -> torch.dtype:
    """The dtype the data layer delivers a modality in: uint8 RGB (and frame ⊕ rest image), float32 otherwise."""
    return torch.uint8 if modality in ("rgb", "rgb_change") else torch.float32


def sample_frames(modality: str, shape: Sequence[int], n: int, generator: torch.Generator) -> Tensor:
    """``n`` random but valid frames ``[n, *shape]`` of a modality, in the dtype the data layer delivers.

    depth has invalid (0) pixels and, with n ≥ 3, one frame with none valid; deformation carries its
    validity mask; points lie in the unit cube (displacement channel in cm).
    """
    size = (n, *shape)
    if modality in ("rgb", "rgb_change"):
        return torch.randint(0, 256, size, generator=generator, dtype=torch.uint8)
    if modality == "depth":
        depth = torch.rand(size, generator=generator) * 0.25 + 0.05
        depth[torch.rand(size, generator=generator) < 0.1] = 0.0
        if n >= 3:
            depth[-1] = 0.0
        return depth
    if modality == "deformation":
        out = torch.randn(size, generator=generator) * 0.005
        if size[1] >= 2:
            out[:, 1] = (torch.rand((n, *shape[1:]), generator=generator) > 0.1).float()
            out[:, 0] *= out[:, 1]
        return out
    if modality == "points":
        out = torch.rand(size, generator=generator) * 2.0 - 1.0
        if shape[-1] > 3:
            out[..., 3:] = torch.randn((*size[:-1], shape[-1] - 3), generator=generator) * 0.5
        return out
    if modality == "indentation":
        return torch.rand(size, generator=generator) * 0.012 - 0.002
    return torch.randn(size, generator=generator) * 0.1


def graph_generator(seed: int, name: str) -> torch.Generator:
    """A generator of its own per graph, so each graph's check inputs depend only on (seed, name)."""
    return torch.Generator().manual_seed(zlib.crc32(f"{seed}:{name}".encode()))


# -- the graphs ----------------------------------------------------------------------------------
class HeadGraph(nn.Module):
    """Raw per-slot features ``[B, W, D]`` (positional, in slot order) → force in newtons ``[B]``."""

    def __init__(self, estimator: nn.Module, slots: Sequence[str], mean: Tensor, std: Tensor) -> None:
        super().__init__()
        self.estimator = estimator
        self.slots = list(slots)
        self.register_buffer("mean", mean.detach().float().clone())
        self.register_buffer("std", std.detach().float().clone())

    def forward(self, *features: Tensor) -> Tensor:
        normalised = self.estimator.head(dict(zip(self.slots, features, strict=True)))
        return normalised * self.std + self.mean


def encoder_file(slot: str) -> str:
    """The graph file of an encoder slot, safe as a file name whatever the slot is called."""
    return "encoder_" + re.sub(r"[^A-Za-z0-9_.-]", "_", slot) + ".onnx"


def export_graph(
    module: nn.Module,
    args: tuple[Tensor, ...],
    path: Path,
    input_names: list[str],
    output_name: str,
    dynamic: Mapping[str, Mapping[int, str]],
    opset: int,
    what: str,
) -> None:
    """``torch.onnx.export`` (TorchScript exporter) to a temporary file beside ``path``, then a rename."""
    fd, tmp = sibling_tempfile(path)  # the mode a plain open() gives, not mkstemp's 0600
    os.close(fd)
    try:
        # stdout: the exporter prints the whole TorchScript graph when an op fails; the error names the op
        with warnings.catch_warnings(), onnx_symbolics(opset), traceable(), redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore", DeprecationWarning)  # the legacy exporter's notice
            warnings.simplefilter("ignore", torch.jit.TracerWarning)  # input-shape checks become constants
            # the check runs another batch size than the trace, so a recurrent head's batch is verified
            warnings.filterwarnings(
                "ignore", message="Exporting a model to ONNX with a batch_size other than 1"
            )
            torch.onnx.export(
                module,
                args,
                tmp,
                input_names=input_names,
                output_names=[output_name],
                dynamic_axes={k: dict(v) for k, v in dynamic.items()},
                opset_version=opset,
                do_constant_folding=True,
                dynamo=False,
            )
        os.replace(tmp, path)
    except Exception as exc:
        Path(tmp).unlink(missing_ok=True)
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ExportError(f"{what}: ONNX export failed at opset {opset}: {message}") from exc
