"""Export a checkpoint to ONNX: one graph per encoder slot, one head graph and ``manifest.json``.

Writes one ONNX graph per encoder slot (the encoder alone: model input ``[N, ...]`` as the data layer
delivers it → raw features ``[N, D]``), one head graph (raw features ``{slot: [B, W, D]}`` → standardisers
→ fusion → temporal head → force in newtons ``[B]``) and ``manifest.json``, which says what each graph
reads and how the model was built. With ``check=true`` every graph is run in onnxruntime on seeded random
inputs and compared with torch (export fails above ``tolerance``), and both are timed at batch 1.
:func:`export_checkpoint` is ``python -m forcevision export`` from Python; the graphs run in
:class:`~forcevision.inference.onnx_backend.OnnxBackend`.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from torch import Tensor, nn

from forcevision.inference.onnx_backend import MANIFEST, MANIFEST_VERSION, import_onnxruntime, ort_session
from forcevision.inference.onnx_graph import (
    CHECK_BATCH,
    DYNAMIC_DIMS,
    FEATURES_OUTPUT,
    FORCE_OUTPUT,
    HEAD_FILE,
    TRACE_BATCH,
    HeadGraph,
    encoder_file,
    export_graph,
    frame_shape,
    graph_generator,
    input_dtype,
    sample_frames,
)
from forcevision.inference.onnx_ops import AA_RESIZE_OPSET, MIN_OPSET, ExportCheckError, ExportError
from forcevision.utils.outputs import atomic_write_text, json_safe

__all__ = [
    "EXPORT_FORMATS",
    "ExportCheckError",
    "ExportError",
    "check_graph",
    "export_checkpoint",
]

EXPORT_FORMATS = ("onnx",)


def _version(dist: str) -> str | None:
    """The installed version of a distribution (for the manifest), or None."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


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
    gen = graph_generator(check.seed, f"encoder:{slot}")
    path = out_dir / encoder_file(slot)
    what = f"encoder slot '{slot}' ({getattr(enc, 'component_name', type(enc).__name__)})"
    axes = {modality: dynamic, FEATURES_OUTPUT: {0: "N"}}
    trace = sample_frames(modality, shape, TRACE_BATCH, gen)
    export_graph(enc, (trace,), path, [modality], FEATURES_OUTPUT, axes, opset, what)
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
    gen = graph_generator(check.seed, "head")

    def inputs(batch: int) -> list[Tensor]:
        """Raw features that the standardisers map to about N(0, 1)."""
        stats = [(est.standardisers[s].mean, est.standardisers[s].std) for s in slots]
        return [mean + std * torch.randn(batch, window, mean.numel(), generator=gen) for mean, std in stats]

    path = out_dir / HEAD_FILE
    axes = {**{s: {0: "B"} for s in slots}, FORCE_OUTPUT: {0: "B"}}
    export_graph(head, tuple(inputs(TRACE_BATCH)), path, slots, FORCE_OUTPUT, axes, opset, "head")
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
    from forcevision.inference.checkpoint import load_checkpoint  # lightning: only when exporting

    _check_options(format, opset, runs, tolerance, threads)
    say = log or (lambda _msg: None)
    ckpt = Path(ckpt_path)
    module = load_checkpoint(ckpt)
    if check:
        import_onnxruntime()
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
