"""The ONNX export rules forcevision's encoders need beyond the TorchScript exporter's own, and its errors.

nanmedian (depth_cnn's per-frame median depth), adaptive average pooling to any fixed size (VGG16's 7 × 7
pool after frames that are not a multiple of 224) and antialiased resizing (a timm encoder resizing
frames, opset 18): registered only while exporting (:func:`onnx_symbolics`), so nothing global is left.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import torch
from torch import Tensor

__all__ = [
    "AA_RESIZE_OPSET",
    "MIN_OPSET",
    "ExportCheckError",
    "ExportError",
    "adaptive_pool_matrix",
    "onnx_symbolics",
    "traceable",
]

#: the oldest opset exported to; antialiased resizing (a timm encoder resizing frames) needs 18
MIN_OPSET = 17
AA_RESIZE_OPSET = 18


class ExportError(RuntimeError):
    """A graph could not be exported (the message names the slot, the op and what to change)."""


class ExportCheckError(ExportError):
    """An exported graph disagrees with torch by more than the tolerance."""


# -- ops the TorchScript exporter lacks ----------------------------------------------------------
def _nanmedian_symbolic() -> Callable[..., Any]:
    """``aten::nanmedian(x, dim, keepdim)`` as ONNX ops: the lower median of the non-NaN values.

    NaNs become +inf, TopK sorts ascending, and the value at index ``(count − 1) // 2`` is gathered
    (NaN where a row has no valid value), as torch does. depth_cnn takes each frame's median depth so.
    """
    from torch.onnx import symbolic_helper

    @symbolic_helper.parse_args("v", "i", "i")
    def nanmedian(g: Any, x: Any, dim: int, keepdim: int) -> tuple[Any, Any]:
        rank = x.type().dim()
        if dim < 0 and rank is not None:
            dim += rank

        def const(value: Any, dtype: torch.dtype) -> Any:
            return g.op("Constant", value_t=torch.tensor(value, dtype=dtype))

        isnan = g.op("IsNaN", x)
        filled = g.op("Where", isnan, const(float("inf"), torch.float32), x)
        k = g.op("Shape", x, start_i=dim, end_i=dim + 1)
        values, indices = g.op("TopK", filled, k, axis_i=dim, largest_i=0, sorted_i=1, outputs=2)
        axes = const([dim], torch.int64)
        count = g.op("ReduceSum", g.op("Cast", g.op("Not", isnan), to_i=7), axes, keepdims_i=1)  # int64
        zero, one, two = (const(v, torch.int64) for v in (0, 1, 2))
        pos = g.op("Max", g.op("Div", g.op("Sub", count, one), two), zero)
        value = g.op("GatherElements", values, pos, axis_i=dim)
        index = g.op("GatherElements", indices, pos, axis_i=dim)
        value = g.op("Where", g.op("Equal", count, zero), const(float("nan"), torch.float32), value)
        if not keepdim:
            value, index = g.op("Squeeze", value, axes), g.op("Squeeze", index, axes)
        return value, index

    return nanmedian


def _aa_resize_symbolic(mode: str) -> Callable[..., Any]:
    """``F.interpolate(..., antialias=True)`` (bilinear or bicubic, fixed size) as ONNX Resize (opset 18).

    PIL-style antialiasing as torch does it: cubic coefficient −0.5, weights renormalised inside the image.
    """
    from torch.onnx import symbolic_helper

    @symbolic_helper.parse_args("v", "is", "i", "v")
    def resize(g: Any, x: Any, size: list[int], align_corners: int, scale_factors: Any) -> Any:
        lead = g.op("Shape", x, start_i=0, end_i=2)
        sizes = g.op(
            "Concat", lead, g.op("Constant", value_t=torch.tensor(size, dtype=torch.int64)), axis_i=0
        )
        empty = g.op("Constant", value_t=torch.tensor([], dtype=torch.float32))
        out = g.op(
            "Resize",
            x,
            empty,
            empty,
            sizes,
            mode_s=mode,
            antialias_i=1,
            coordinate_transformation_mode_s="align_corners" if align_corners else "half_pixel",
            cubic_coeff_a_f=-0.5,
            exclude_outside_i=1,
        )
        sizes = x.type().varyingSizes() if x.type().dim() == 4 else None
        if sizes:  # the frame size after it is known, for the ops that need it (adaptive pooling)
            out.setType(x.type().with_sizes([*sizes[:2], *size]))
        return out

    return resize


def adaptive_pool_matrix(size: int, out: int) -> Tensor:
    """``[out, size]`` weights of adaptive average pooling: row i averages ``[floor(i·size/out),
    ceil((i+1)·size/out))``, torch's bins (they overlap where out does not divide size)."""
    weights = torch.zeros(out, size)
    for i in range(out):
        start, end = (i * size) // out, -((-(i + 1) * size) // out)
        weights[i, start:end] = 1.0 / (end - start)
    return weights


def _adaptive_avg_pool2d_symbolic() -> Callable[..., Any]:
    """``aten::adaptive_avg_pool2d`` for any fixed input size as two MatMuls with the pooling matrices.

    The exporter's own handles only output sizes that divide the input (VGG16's 7 × 7 pool after frames
    that are not a multiple of 224 fails there); the frame size is fixed in the graph, so the bins are too.
    """
    from torch.onnx import symbolic_helper

    @symbolic_helper.parse_args("v", "is")
    def adaptive_avg_pool2d(g: Any, x: Any, output_size: list[int]) -> Any:
        if tuple(output_size) == (1, 1):
            return g.op("GlobalAveragePool", x)
        sizes = x.type().varyingSizes() if x.type().dim() else None
        if not sizes or len(sizes) != 4 or sizes[2] is None or sizes[3] is None:
            raise ExportError(f"adaptive_avg_pool2d: needs a fixed [*, *, H, W] input, got sizes {sizes}")
        (h, w), (oh, ow) = sizes[2:], output_size
        rows = g.op("Constant", value_t=adaptive_pool_matrix(h, oh))  # [oh, H]
        cols = g.op("Constant", value_t=adaptive_pool_matrix(w, ow).T.contiguous())  # [W, ow]
        return g.op("MatMul", g.op("MatMul", rows, x), cols)

    return adaptive_avg_pool2d


def _symbolics() -> list[tuple[str, Callable[..., Any], int]]:
    """(aten op, symbolic, oldest opset) of the ops forcevision's encoders need beyond the exporter's own."""
    return [
        ("aten::nanmedian", _nanmedian_symbolic(), MIN_OPSET),
        ("aten::adaptive_avg_pool2d", _adaptive_avg_pool2d_symbolic(), MIN_OPSET),
        ("aten::_upsample_bilinear2d_aa", _aa_resize_symbolic("linear"), AA_RESIZE_OPSET),
        ("aten::_upsample_bicubic2d_aa", _aa_resize_symbolic("cubic"), AA_RESIZE_OPSET),
    ]


@contextmanager
def traceable() -> Iterator[None]:
    """No autograd, and no fused fast path in nn.Transformer layers (an op the exporter lacks)."""
    fastpath = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        with torch.no_grad():
            yield
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)


@contextmanager
def onnx_symbolics(opset: int) -> Iterator[None]:
    """Register forcevision's extra symbolics for ``opset`` while exporting: nanmedian, adaptive average
    pooling to any size, antialiased resize.

    The TorchScript exporter lacks them; they are removed again on exit, so nothing global is left.
    """
    names = []
    for name, fn, oldest in _symbolics():
        # below its oldest opset an op gets a rule that says so (the exporter's own error would be
        # confused by a rule group emptied by an earlier export's unregistering)
        rule = fn if opset >= oldest else _needs_opset(name, oldest)
        torch.onnx.register_custom_op_symbolic(name, rule, opset)
        names.append(name)
    try:
        yield
    finally:
        for name in names:
            torch.onnx.unregister_custom_op_symbolic(name, opset)


def _needs_opset(name: str, oldest: int) -> Callable[..., Any]:
    """A symbolic that fails naming the opset ``name`` needs."""

    def refuse(g: Any, *args: Any) -> Any:
        what = "antialiased resizing" if name.endswith("_aa") else name
        raise ExportError(f"{name}: {what} needs opset={oldest} or later")

    return refuse
