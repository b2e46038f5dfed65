"""Export a checkpoint: ``python -m forcevision export ckpt_path=<file> format=onnx out=<dir>``.

Writes one ONNX graph per encoder slot (the encoder alone: model input ``[N, ...]`` as the data layer
delivers it → raw features ``[N, D]``), one head graph (raw features ``{slot: [B, W, D]}`` → standardisers
→ fusion → temporal head → force in newtons ``[B]``) and ``manifest.json``, which says what each graph
reads and how the model was built. With ``check=true`` every graph is run in onnxruntime on seeded random
inputs and compared with torch (export fails above ``tolerance``), and both are timed at batch 1.

:class:`OnnxBackend` runs an export for the streaming predictor (the same methods as its torch backend).
A Hydra app on ``conf/export.yaml``; :func:`export_checkpoint` is the same from Python.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
import re
import statistics
import time
import warnings
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, redirect_stdout
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor, nn

from forcevision.config.app import REPORTED_ERRORS, run_app
from forcevision.utils.outputs import atomic_write_text, json_safe, sibling_tempfile

__all__ = [
    "EXPORT_FORMATS",
    "MANIFEST",
    "MIN_OPSET",
    "ExportCheckError",
    "ExportError",
    "HeadGraph",
    "OnnxBackend",
    "adaptive_pool_matrix",
    "check_graph",
    "export_checkpoint",
    "frame_shape",
    "input_dtype",
    "main",
    "onnx_symbolics",
    "ort_session",
    "read_manifest",
    "sample_frames",
]

EXPORT_FORMATS = ("onnx",)
MANIFEST = "manifest.json"
MANIFEST_VERSION = 1
#: the oldest opset exported to; antialiased resizing (a timm encoder resizing frames) needs 18
MIN_OPSET = 17
AA_RESIZE_OPSET = 18
HEAD_FILE = "head.onnx"
FEATURES_OUTPUT = "features"
FORCE_OUTPUT = "force"
#: per-frame dimensions (after N) that a graph accepts at any size: the state encoder only gathers columns
DYNAMIC_DIMS: dict[str, dict[int, str]] = {"state": {1: "S"}}
#: batch size the graphs are traced with; the check runs a different one, so a baked-in batch shows up
TRACE_BATCH = 2
CHECK_BATCH = 3


class ExportError(RuntimeError):
    """A graph could not be exported (the message names the slot, the op and what to change)."""


class ExportCheckError(ExportError):
    """An exported graph disagrees with torch by more than the tolerance."""


# -- optional dependencies -----------------------------------------------------------------------
def _onnxruntime() -> Any:
    """The onnxruntime module, or an ImportError that says how to install it."""
    try:
        import onnxruntime
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "forcevision.cli.export needs onnx and onnxruntime: pip install onnx onnxruntime "
            "(or the package's 'onnx' extra)"
        ) from exc
    onnxruntime.set_default_logger_severity(3)
    return onnxruntime


def _version(dist: str) -> str | None:
    """The installed version of a distribution (for the manifest), or None."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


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
def _traceable() -> Iterator[None]:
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


def _generator(seed: int, name: str) -> torch.Generator:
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


def _file_name(slot: str) -> str:
    """The graph file of an encoder slot, safe as a file name whatever the slot is called."""
    return "encoder_" + re.sub(r"[^A-Za-z0-9_.-]", "_", slot) + ".onnx"


def _export_graph(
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
        with warnings.catch_warnings(), onnx_symbolics(opset), _traceable(), redirect_stdout(io.StringIO()):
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


def ort_session(
    path: str | os.PathLike[str],
    threads: int | None = None,
    providers: Sequence[str] | None = None,
    spinning: bool = True,
) -> Any:
    """An onnxruntime session on ``path`` with ``threads`` intra-op threads (default: torch's count).

    ``spinning=False`` stops its threads busy-waiting between runs: needed where other sessions or torch
    run work on the same cores right after, whose threads the spinning would otherwise starve.
    """
    ort = _onnxruntime()
    options = ort.SessionOptions()
    options.intra_op_num_threads = int(threads or torch.get_num_threads())
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    if not spinning:
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(
        str(path), sess_options=options, providers=list(providers or ["CPUExecutionProvider"])
    )


# -- the check -----------------------------------------------------------------------------------
def _max_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b|; NaN in the same places counts as equal, elsewhere as infinite, a shape mismatch too."""
    if a.shape != b.shape:
        return float("inf")
    if a.size == 0:
        return 0.0
    diff = np.abs(a.astype(np.float64) - b.astype(np.float64))
    diff[np.isnan(a) & np.isnan(b)] = 0.0
    return float(np.nan_to_num(diff, nan=np.inf).max())


def _median_ms(fn: Callable[[], Any], runs: int) -> float:
    """Median wall time of ``fn`` over ``runs`` calls (after two warm-up calls), in milliseconds."""
    for _ in range(2):
        fn()
    times = []
    for _ in range(max(int(runs), 1)):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times)


@contextmanager
def _torch_threads(threads: int) -> Iterator[None]:
    """torch with ``threads`` intra-op threads, restored on exit (torch and onnxruntime timed alike)."""
    saved = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        torch.set_num_threads(saved)


def check_graph(
    module: nn.Module,
    path: Path,
    names: Sequence[str],
    check_inputs: Sequence[Tensor],
    timing_inputs: Sequence[Tensor],
    runs: int,
    tolerance: float,
    threads: int,
    what: str,
) -> dict[str, Any]:
    """Compare the graph at ``path`` in onnxruntime with torch on ``check_inputs`` (fail above
    ``tolerance``) and time both at ``timing_inputs``' batch.

    torch runs first and the onnxruntime session is made after, so its spinning worker threads never
    slow the torch timing. Returns ``onnx_max_abs_diff``, the median latencies and
    ``ort_vs_torch_latency_ratio`` (onnxruntime / torch: below 1 means onnxruntime is faster).
    """

    def feeds(xs: Sequence[Tensor]) -> dict[str, np.ndarray]:
        return {n: x.numpy() for n, x in zip(names, xs, strict=True)}

    with torch.inference_mode():
        expected = module(*check_inputs).numpy()
        torch_ms = _median_ms(lambda: module(*timing_inputs), runs)
    session = ort_session(path, threads)
    try:
        (got,) = session.run(None, feeds(check_inputs))
    except Exception as exc:
        raise ExportCheckError(
            f"{what}: onnxruntime failed on a batch of {len(check_inputs[0])}: {exc}"
        ) from exc
    diff = _max_abs_diff(got, expected)
    if not diff <= tolerance:
        raise ExportCheckError(
            f"{what}: onnxruntime and torch disagree: max |diff| = {diff:.3g} > tolerance {tolerance:g} "
            f"(shapes {got.shape} vs {expected.shape}); {path} is left for inspection, no {MANIFEST} "
            "was written"
        )
    timing_feeds = feeds(timing_inputs)
    ort_ms = _median_ms(lambda: session.run(None, timing_feeds), runs)
    return {
        "onnx_max_abs_diff": diff,
        "check_batch": len(check_inputs[0]),
        "torch_latency_ms": round(torch_ms, 4),
        "ort_latency_ms": round(ort_ms, 4),
        "ort_vs_torch_latency_ratio": round(ort_ms / max(torch_ms, 1e-9), 4),
    }


# -- export --------------------------------------------------------------------------------------
def _sha256(path: Path) -> str:
    """The file's SHA-256 (the manifest ties the graphs to the checkpoint they came from)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _check_options(fmt: str, opset: int, runs: int, tolerance: float, threads: int | None) -> None:
    """Reject a bad format, opset, run count, tolerance or thread count, naming the config key."""
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"format: unknown export format '{fmt}'; valid: {', '.join(EXPORT_FORMATS)}")
    if isinstance(opset, bool) or not isinstance(opset, int) or opset < MIN_OPSET:
        raise ValueError(f"opset: expected an ONNX opset ≥ {MIN_OPSET}, got {opset!r}")
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs: expected a positive number of timed runs, got {runs!r}")
    if not float(tolerance) >= 0:
        raise ValueError(f"tolerance: expected a non-negative number, got {tolerance!r}")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads: expected a positive number of threads or null, got {threads!r}")


@dataclass(frozen=True)
class _Check:
    """How graphs are checked: on or off, the tolerance, timed runs, threads and the inputs' seed."""

    enabled: bool
    tolerance: float
    runs: int
    threads: int
    seed: int


def _export_encoder(
    slot: str,
    enc: nn.Module,
    out_dir: Path,
    shape: tuple[int, ...],
    opset: int,
    check: _Check,
    say: Callable[[str], None],
) -> dict[str, Any]:
    """Export one encoder slot (checked if asked); its manifest entry."""
    modality = enc.input_key
    dynamic = {0: "N", **DYNAMIC_DIMS.get(modality, {})}
    gen = _generator(check.seed, f"encoder:{slot}")
    path = out_dir / _file_name(slot)
    what = f"encoder slot '{slot}' ({getattr(enc, 'component_name', type(enc).__name__)})"
    axes = {modality: dynamic, FEATURES_OUTPUT: {0: "N"}}
    trace = sample_frames(modality, shape, TRACE_BATCH, gen)
    _export_graph(enc, (trace,), path, [modality], FEATURES_OUTPUT, axes, opset, what)
    info: dict[str, Any] = {
        "modality": modality,
        "file": path.name,
        "input": {
            "name": modality,
            "shape": ["N", *(dynamic.get(i + 1, d) for i, d in enumerate(shape))],
            "traced_shape": list(shape),
            "dtype": str(input_dtype(modality)).removeprefix("torch."),
        },
        "output": {"name": FEATURES_OUTPUT, "shape": ["N", int(enc.out_dim)], "dtype": "float32"},
    }
    if check.enabled:
        wider = tuple(d + 2 if i + 1 in dynamic else d for i, d in enumerate(shape))  # any-size dims
        check_inputs = [sample_frames(modality, wider, CHECK_BATCH, gen)]
        timing_inputs = [sample_frames(modality, shape, 1, gen)]
        stats = check_graph(
            enc,
            path,
            [modality],
            check_inputs,
            timing_inputs,
            check.runs,
            check.tolerance,
            check.threads,
            what,
        )
        info.update(stats)
        say(_summary(f"encoder {slot}", stats))
    return info


def _export_head(
    module: nn.Module, out_dir: Path, opset: int, check: _Check, say: Callable[[str], None]
) -> dict[str, Any]:
    """Export the head graph (standardisers → fusion → head → newtons), checked if asked; its entry."""
    est = module.estimator
    slots = list(est.encoder_slots())
    window = int(est.temporal.receptive_field)
    head = HeadGraph(est, slots, module.target_mean, module.target_std).eval()
    gen = _generator(check.seed, "head")

    def inputs(batch: int) -> list[Tensor]:
        """Raw features that the standardisers map to about N(0, 1)."""
        stats = [(est.standardisers[s].mean, est.standardisers[s].std) for s in slots]
        return [mean + std * torch.randn(batch, window, mean.numel(), generator=gen) for mean, std in stats]

    path = out_dir / HEAD_FILE
    axes = {**{s: {0: "B"} for s in slots}, FORCE_OUTPUT: {0: "B"}}
    _export_graph(head, tuple(inputs(TRACE_BATCH)), path, slots, FORCE_OUTPUT, axes, opset, "head")
    info: dict[str, Any] = {
        "file": HEAD_FILE,
        "inputs": {
            s: {"name": s, "shape": ["B", window, int(est.out_dims[s])], "dtype": "float32"} for s in slots
        },
        "output": {"name": FORCE_OUTPUT, "shape": ["B"], "dtype": "float32", "unit": "N"},
    }
    if check.enabled:
        stats = check_graph(
            head,
            path,
            slots,
            inputs(CHECK_BATCH),
            inputs(1),
            check.runs,
            check.tolerance,
            check.threads,
            "head",
        )
        info.update(stats)
        say(_summary("head", stats))
    return info


def export_checkpoint(
    ckpt_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    format: str = "onnx",  # noqa: A002 - the config key users write
    opset: int = AA_RESIZE_OPSET,
    check: bool = True,
    tolerance: float = 1e-4,
    runs: int = 20,
    threads: int | None = None,
    seed: int = 0,
    shapes: Mapping[str, Any] | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Export the checkpoint's encoders and head to ONNX under ``out`` and write the manifest; return it.

    ``shapes`` gives one frame's shape per modality (the frames the encoders will be fed); ``check``
    compares every graph with torch on seeded random inputs and times both at batch 1 with ``threads``
    threads (default: torch's count). An earlier export's manifest in ``out`` is removed first, so a
    failed export never leaves a manifest describing other graphs.
    """
    from forcevision.cli.eval import load_checkpoint

    _check_options(format, opset, runs, tolerance, threads)
    say = log or (lambda _msg: None)
    ckpt = Path(ckpt_path)
    module = load_checkpoint(ckpt)
    if check:
        _onnxruntime()
    est = module.estimator.eval()
    points = module.provenance.get("points")
    checking = _Check(bool(check), float(tolerance), runs, int(threads or torch.get_num_threads()), int(seed))
    encoders = est.encoder_slots()
    frames = {slot: frame_shape(slot, enc, dict(shapes or {}), points) for slot, enc in encoders.items()}
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / MANIFEST).unlink(missing_ok=True)
    with _torch_threads(checking.threads):
        slots = {
            slot: _export_encoder(slot, enc, out_dir, frames[slot], opset, checking, say)
            for slot, enc in encoders.items()
        }
        head = _export_head(module, out_dir, opset, checking, say)
    manifest = {
        "manifest_version": MANIFEST_VERSION,
        "format": format,
        "opset": opset,
        "exporter": "torch.onnx.export (TorchScript, dynamo=False)",
        "checkpoint": {"path": str(ckpt.resolve()), "sha256": _sha256(ckpt)},
        "versions": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "onnx": _version("onnx"),
            "onnxruntime": _version("onnxruntime"),
            "forcevision": _version("forcevision"),
        },
        "slots": slots,
        "head": head,
        "lookbehind": int(est.lookbehind),
        "lookahead": int(est.lookahead),
        "receptive_field": int(est.temporal.receptive_field),
        "target": {"mean": float(module.target_mean), "std": float(module.target_std), "unit": "N"},
        "points": points,
        "model": OmegaConf.to_container(OmegaConf.create(dict(module.hparams.model)), resolve=True),
        "check": (
            {
                "tolerance": tolerance,
                "runs": runs,
                "threads": checking.threads,
                "seed": seed,
                "timing_batch": 1,
            }
            if check
            else None
        ),
    }
    atomic_write_text(out_dir / MANIFEST, json.dumps(json_safe(manifest), indent=2, allow_nan=False) + "\n")
    return manifest


def _summary(name: str, stats: Mapping[str, Any]) -> str:
    """One line of the check for the console."""
    return (
        f"{name}: max |onnx − torch| {stats['onnx_max_abs_diff']:.2e}; batch 1: onnxruntime "
        f"{stats['ort_latency_ms']:.3f} ms, torch {stats['torch_latency_ms']:.3f} ms "
        f"(ratio {stats['ort_vs_torch_latency_ratio']:.2f})"
    )


# -- running an export ---------------------------------------------------------------------------
def read_manifest(export_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest of an export folder; a clear error when it is missing or of another version."""
    path = Path(export_dir) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no {MANIFEST}; export with python -m forcevision export first")
    manifest = json.loads(path.read_text())
    if manifest.get("manifest_version") != MANIFEST_VERSION:
        raise ValueError(
            f"{path}: manifest_version {manifest.get('manifest_version')!r}, expected {MANIFEST_VERSION}; "
            "export the checkpoint again"
        )
    return manifest


def _fixed_dims(shape: Sequence[Any]) -> list[int | None]:
    """The dims after the first of a manifest shape, ``None`` where any size is accepted."""
    return [d if isinstance(d, int) else None for d in shape[1:]]


class OnnxBackend:
    """Runs an export in onnxruntime: ``encode(slot, frames)``, ``head(features)``; torch tensors in and out.

    The same methods as the streaming predictor's torch backend: ``slots`` (slot → modality),
    ``lookbehind``, ``lookahead``. ``threads``: intra-op threads per session (default torch's count);
    ``providers``: onnxruntime execution providers (default CPU); ``spinning``: as :func:`ort_session`,
    off by default: the encoder and head sessions run one after another, each with its own thread pool,
    and a pool that spins after its run starves the next session (and torch, in a
    :class:`~forcevision.inference.backends.SlotBackends`).
    """

    def __init__(
        self,
        export_dir: str | os.PathLike[str],
        threads: int | None = None,
        providers: Sequence[str] | None = None,
        spinning: bool = False,
    ) -> None:
        self.export_dir = Path(export_dir)
        self.manifest = read_manifest(self.export_dir)
        self.slots: dict[str, str] = {s: str(i["modality"]) for s, i in self.manifest["slots"].items()}
        self.lookbehind: int = int(self.manifest["lookbehind"])
        self.lookahead: int = int(self.manifest["lookahead"])
        self.receptive_field: int = int(self.manifest["receptive_field"])
        self._encoders = {
            s: ort_session(self.export_dir / i["file"], threads, providers, spinning)
            for s, i in self.manifest["slots"].items()
        }
        self._head = ort_session(
            self.export_dir / self.manifest["head"]["file"], threads, providers, spinning
        )

    def encode(self, slot: str, x: Tensor) -> Tensor:
        """``[N, ...]`` model input of ``slot`` (as the data delivers it) → raw features ``[N, D]``."""
        if slot not in self._encoders:
            raise KeyError(f"OnnxBackend: unknown encoder slot '{slot}'; this export has {list(self.slots)}")
        info = self.manifest["slots"][slot]
        spec = info["input"]
        dims = _fixed_dims(spec["shape"])
        if x.ndim != len(dims) + 1 or any(
            d is not None and d != s for d, s in zip(dims, x.shape[1:], strict=True)
        ):
            want = ", ".join(map(str, spec["shape"][1:]))
            raise ValueError(
                f"OnnxBackend.encode: slot '{slot}' expects {spec['name']} [N, {want}], got shape "
                f"{tuple(x.shape)}; export again with shapes.{info['modality']}=[...] for other frames"
            )
        if x.shape[0] == 0:
            return torch.zeros(0, int(info["output"]["shape"][1]), device=x.device)
        array = _as_numpy(x, spec["dtype"], f"slot '{slot}' ({spec['name']})")
        (out,) = self._encoders[slot].run(None, {spec["name"]: array})
        return torch.from_numpy(out).to(x.device)

    def head(self, features: Mapping[str, Tensor]) -> Tensor:
        """Raw features ``{slot: [B, W, D]}`` → force ``[B]`` in N (standardised, fused, de-normalised)."""
        inputs = self.manifest["head"]["inputs"]
        missing = [s for s in inputs if s not in features]
        if missing:
            raise KeyError(f"OnnxBackend.head: missing slot(s) {missing}; expected {list(inputs)}")
        feeds, device, batch = {}, None, None
        for slot, spec in inputs.items():
            x = features[slot]
            want = spec["shape"][1:]
            if x.ndim != 3 or list(x.shape[1:]) != want or (batch is not None and x.shape[0] != batch):
                raise ValueError(
                    f"OnnxBackend.head: slot '{slot}' expects [B, {want[0]}, {want[1]}] (B as the other "
                    f"slots), got shape {tuple(x.shape)}"
                )
            batch, device = x.shape[0], device or x.device
            feeds[spec["name"]] = _as_numpy(x, "float32", f"head input '{slot}'")
        if batch == 0:
            return torch.zeros(0, device=device)
        (out,) = self._head.run(None, feeds)
        return torch.from_numpy(out).to(device)


def _as_numpy(x: Tensor, dtype: str, what: str) -> np.ndarray:
    """``x`` as a contiguous numpy array of ``dtype``; floats are cast, anything else must match."""
    x = x.detach().cpu()
    want = getattr(torch, dtype)
    if x.dtype != want:
        if not (x.is_floating_point() and want.is_floating_point):
            raise ValueError(
                f"OnnxBackend: {what} must be {dtype} (as the data layer delivers it), got {x.dtype}"
            )
        x = x.to(want)
    return np.ascontiguousarray(x.numpy())


# -- command line --------------------------------------------------------------------------------
def run(cfg: DictConfig) -> int:
    """Hydra task: discover plugins (``plugins.dirs``), export ``ckpt_path`` to ``out``, print the check."""
    from forcevision.registry import discovery

    opts = OmegaConf.to_container(cfg, resolve=True)
    discovery.discover(plugin_dirs=[str(d) for d in (opts.get("plugins") or {}).get("dirs") or []])
    manifest = export_checkpoint(
        str(opts["ckpt_path"]),
        str(opts["out"]),
        format=str(opts["format"]),
        opset=opts["opset"],
        check=bool(opts["check"]),
        tolerance=float(opts["tolerance"]),
        runs=opts["runs"],
        threads=opts.get("threads"),
        seed=int(opts["seed"]),
        shapes=opts.get("shapes") or {},
        log=print,
    )
    files = [i["file"] for i in manifest["slots"].values()] + [manifest["head"]["file"], MANIFEST]
    print(f"exported {', '.join(files)} to {Path(str(opts['out'])).resolve()}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/export.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("export", run, argv, errors=(*REPORTED_ERRORS, ExportError, ImportError, KeyError))


if __name__ == "__main__":
    raise SystemExit(main())
