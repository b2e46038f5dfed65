"""int8 against fp32 and bf16 image encoders, side by side in one process: ms per frame, feature difference, MAE.

:func:`encoder_precisions` times one image encoder (registered by name, or a module) at each batch size in
torch fp32, torch bf16 autocast (as ``extract.precision=bf16`` runs it), onnxruntime fp32 (the same graph
unquantised: what the runtime alone gives) and onnxruntime int8
(:func:`forcevision.inference.int8.quantize_image_encoder`), in interleaved rounds so that a busy machine
slows them alike, and measures each one's relative feature difference to torch fp32 on held-out frames.
:func:`int8_matmul_rate` is the CPU's int8 GEMM rate (onnxruntime ``MatMulInteger``, uint8 × int8 → int32,
the kernel family its quantised convolutions use), the yardstick of int8 extraction as the fp32 matmul is
of fp32 extraction. :func:`bench_int8_runners` quantises a stream's image slots on the bench's own frames
(:func:`calibration_split`: every other one of the first frames, deterministic). :func:`int8_mae` trains a
composition on fp32 features and evaluates the checkpoint with ``extract.precision=32`` and ``int8``
through the command line.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from forcevision.benchmarks.inputs import decode
from forcevision.benchmarks.machine import budgeted_ms
from forcevision.inference.int8 import (
    Int8Encoder,
    Int8Options,
    import_quantization,
    quantize_image_encoder,
    relative_difference,
)
from forcevision.inference.onnx_backend import ort_session
from forcevision.inference.onnx_graph import FEATURES_OUTPUT, export_graph
from forcevision.inference.onnx_ops import AA_RESIZE_OPSET
from forcevision.registry import ENCODERS

__all__ = [
    "PRECISIONS",
    "bench_slot_inputs",
    "bench_int8_runners",
    "calibration_split",
    "encoder_precisions",
    "int8_mae",
    "int8_matmul_gops",
    "int8_matmul_rate",
    "liver_frames",
    "torch_int8_matmul_rate",
]

#: what is timed, in this order within each round
PRECISIONS = ("torch_fp32", "torch_bf16_autocast", "onnx_fp32", "onnx_int8", "torch_int8")
#: the opset of the int8 GEMM graph (MatMulInteger is in the default domain from opset 10)
_MATMUL_OPSET = 13


def liver_frames(n: int = 64, seed: int = 0) -> Tensor:
    """``n`` consecutive synthetic liver frames as uint8 model inputs ``[n, 3, 224, 224]``."""
    from forcevision.synth.generate import generate_recordings

    rec = generate_recordings("liver", n_recordings=1, frames=n, seed=seed)[0]
    return torch.from_numpy(np.ascontiguousarray(rec.rgb.transpose(0, 3, 1, 2)))


def calibration_split(frames: Tensor, calibration: int) -> tuple[Tensor, Tensor]:
    """``(calibration frames, held-out frames)`` of ``frames``: every other one of the first
    ``2 × calibration`` calibrates, the others and the rest are held out (deterministic: the same frames
    give the same int8 graph, so a stream and :func:`encoder_precisions` share a cached one)."""
    n = max(1, int(calibration))
    held_out = torch.cat([frames[1 : 2 * n : 2], frames[2 * n :]])
    return frames[: 2 * n : 2], held_out


def bench_slot_inputs(
    frames: Sequence[Mapping[str, str]], input_key: str = "rgb", points: Any = None, intrinsics: Any = None
) -> Tensor:
    """The model inputs of bench frames (PNG paths, :func:`decode`) for an encoder reading ``input_key``
    (``[N, C, H, W]`` uint8 for an image; ``[N, P, C]`` clouds of ``points``, the checkpoint's spec, from the
    depth with ``intrinsics``), converted as the stream converts them."""
    from forcevision.inference.backends import FrameConverter

    convert = FrameConverter([input_key], points=points, intrinsics=intrinsics)
    if not frames:
        raise ValueError("bench int8: no frames to convert")
    return torch.cat([convert(decode(frame))[input_key] for frame in frames])


def bench_int8_runners(
    module: Any,
    slots: Sequence[str],
    frames: Sequence[Mapping[str, str]],
    calibration: int = 32,
    cache_dir: str | os.PathLike[str] | None = None,
    threads: int | None = None,
) -> tuple[dict[str, Int8Encoder], dict[str, dict[str, Any]]]:
    """An int8 runner per image slot of ``module`` (a ForceLitModule), calibrated on the bench's frames
    (:func:`calibration_split` of the first ``2 × calibration``), kept in ``cache_dir``; and per slot how
    it was made, with ``prepare_s`` (quantising, or loading a cached graph: ``built`` says which), which a
    stream's rate never includes. ``threads``: onnxruntime intra-op threads (None: torch's count)."""
    runners: dict[str, Int8Encoder] = {}
    info: dict[str, dict[str, Any]] = {}
    for slot in slots:
        encoder = module.estimator.encoders[slot]
        inputs = bench_slot_inputs(frames[: 2 * max(1, int(calibration))], encoder.input_key)
        cal, _ = calibration_split(inputs, calibration)
        said: list[str] = []
        started = time.perf_counter()
        runners[slot] = quantize_image_encoder(encoder, cal, cache_dir, threads=threads, log=said.append)
        info[slot] = {
            "prepare_s": round(time.perf_counter() - started, 1),
            "built": bool(said),  # the quantiser spoke: built now, not read from the cache
            "calibration_frames": len(cal),
            "float_convs": runners[slot].info.get("float_convs"),
            "calibration_relative_difference": runners[slot].info.get("relative_difference"),
            "key": runners[slot].cache_token,
        }
    return runners, info


def _matmul_integer_graph(n: int, path: Path, seed: int = 0) -> None:
    """An ``n × n`` uint8 × int8 → int32 ``MatMulInteger`` graph (weights and zero points constant, as a
    quantised layer's are) written to ``path``."""
    onnx, _ = import_quantization()
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(seed)
    weights = numpy_helper.from_array(rng.integers(-127, 128, (n, n), dtype=np.int8), "B")
    a_zero = numpy_helper.from_array(np.array(128, np.uint8), "a_zero_point")
    b_zero = numpy_helper.from_array(np.array(0, np.int8), "b_zero_point")
    node = helper.make_node("MatMulInteger", ["A", "B", "a_zero_point", "b_zero_point"], ["Y"])
    graph = helper.make_graph(
        [node],
        "int8_gemm",
        [helper.make_tensor_value_info("A", TensorProto.UINT8, [n, n])],
        [helper.make_tensor_value_info("Y", TensorProto.INT32, [n, n])],
        initializer=[weights, a_zero, b_zero],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", _MATMUL_OPSET)])
    onnx.save(model, str(path))


def int8_matmul_rate(
    n: int = 2048, repeats: int = 5, budget_s: float | None = None, threads: int | None = None
) -> dict[str, Any]:
    """The CPU's int8 GEMM rate: an ``n × n`` ``MatMulInteger`` (uint8 activations × int8 constant
    weights → int32) in onnxruntime, ``threads`` intra-op threads (None: torch's count), timed as
    :func:`forcevision.benchmarks.matmul.matmul_rates` times fp32 (two warm-up runs, the median of
    ``repeats``, fewer past ``budget_s``). ``int8_gops``: 2n³ integer operations per second, in G."""
    with tempfile.TemporaryDirectory(prefix="forcevision-int8-gemm-") as work:
        path = Path(work) / "gemm.onnx"
        _matmul_integer_graph(int(n), path)
        session = ort_session(path, threads, spinning=False)
    a = np.random.default_rng(1).integers(0, 256, (n, n), dtype=np.uint8)
    timing = budgeted_ms(lambda: session.run(None, {"A": a}), repeats, budget_s, warmup=2)
    return {
        "n": int(n),
        "int8_gops": 2 * n**3 / (timing.ms * 1e-3) / 1e9,
        "kernel": "onnxruntime MatMulInteger u8 × s8 → s32",
        "threads": int(threads or torch.get_num_threads()),
        "runs": timing.record(),
    }


def torch_int8_matmul_rate(n: int = 2048, repeats: int = 5, budget_s: float | None = None) -> dict[str, Any]:
    """The int8 GEMM rate torch's int8 layers compute at: ``torch._int_mm`` on ``n × n`` int8 matrices
    (→ int32; oneDNN's kernel, so it obeys ``ONEDNN_MAX_CPU_ISA`` as the inductor int8 slots do), timed as
    :func:`int8_matmul_rate`. ``int8_gops``: 2n³ integer operations per second, in G."""
    rng = torch.Generator().manual_seed(1)
    a = torch.randint(-128, 128, (n, n), dtype=torch.int8, generator=rng)
    b = torch.randint(-128, 128, (n, n), dtype=torch.int8, generator=rng)
    timing = budgeted_ms(lambda: torch._int_mm(a, b), repeats, budget_s, warmup=2)
    return {
        "n": int(n),
        "int8_gops": 2 * n**3 / (timing.ms * 1e-3) / 1e9,
        "kernel": "torch._int_mm s8 × s8 → s32 (oneDNN)",
        "threads": int(torch.get_num_threads()),
        "runs": timing.record(),
    }


def int8_matmul_gops(
    n: int = 2048, repeats: int = 5, budget_s: float | None = None, threads: int | None = None
) -> float:
    """:func:`int8_matmul_rate`'s rate alone, GOP/s."""
    return float(int8_matmul_rate(n, repeats, budget_s, threads)["int8_gops"])


class _ByBatch:
    """Static-batch torch int8 runners (one compiled graph per batch: 2-2.5× faster than one graph for any
    batch at VGG16's batch 1-2 here) as one callable; a batch without its own graph runs frame by frame on
    the batch-1 graph."""

    def __init__(self, runners: Mapping[int, Any]) -> None:
        if 1 not in runners:
            raise ValueError(f"torch int8 runners: batch 1 is needed, got batches {sorted(runners)}")
        self.runners = dict(runners)
        prepare = sum(r.info["prepare_s"] for r in self.runners.values())
        self.info = {**self.runners[1].info, "batch": sorted(self.runners), "prepare_s": round(prepare, 1)}

    def __call__(self, x: Tensor) -> Tensor:
        if len(x) in self.runners:
            return self.runners[len(x)](x)
        return torch.cat([self.runners[1](x[i : i + 1]) for i in range(len(x))])


def _torch_int8_by_batch(encoder: nn.Module, calibration: Tensor, batches: Sequence[int]) -> _ByBatch:
    """A torch int8 graph of ``encoder`` per batch of ``batches`` and for batch 1, calibrated on ``calibration``."""
    from forcevision.inference.torch_slots import torch_int8_encoder

    wanted = sorted({1, *(int(b) for b in batches if int(b) <= len(calibration))})
    return _ByBatch({b: torch_int8_encoder(encoder, calibration, batch=b) for b in wanted})


def _runners(
    encoder: nn.Module, onnx_path: Path | None, int8: Any, wanted: Sequence[str], int8_torch: Any = None
) -> dict[str, Callable[[Tensor], Tensor]]:
    """The runners of ``wanted`` (:data:`PRECISIONS`, in that order); ``onnx_path`` only for ``onnx_fp32``,
    ``int8`` (onnxruntime) and ``int8_torch`` (inductor) only for theirs."""
    session = ort_session(onnx_path, spinning=False) if onnx_path is not None else None

    def torch_fp32(x: Tensor) -> Tensor:
        with torch.inference_mode():
            return encoder(x)

    def torch_bf16(x: Tensor) -> Tensor:
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            return encoder(x).float()

    def onnx_fp32(x: Tensor) -> Tensor:
        assert session is not None
        return torch.from_numpy(session.run(None, {session.get_inputs()[0].name: x.numpy()})[0])

    every = dict(zip(PRECISIONS, (torch_fp32, torch_bf16, onnx_fp32, int8, int8_torch), strict=True))
    return {p: every[p] for p in PRECISIONS if p in wanted}


def _batched(run: Callable[[Tensor], Tensor], x: Tensor, step: int = 8) -> np.ndarray:
    """``run`` over ``x`` a few frames at a time (bounded activation memory: VGG16 holds ~13 MB a frame)."""
    return np.concatenate([run(x[i : i + step]).numpy() for i in range(0, len(x), step)])


def encoder_precisions(
    name: str,
    frames: Tensor,
    *,
    calibration: int = 32,
    batches: Sequence[int] = (1, 8),
    repeats: int = 5,
    cache_dir: str | os.PathLike[str] | None = None,
    options: Int8Options | None = None,
    encoder: nn.Module | None = None,
    precisions: Sequence[str] = PRECISIONS,
    held_out_at_most: int | None = None,
    budget_s: float | None = None,
) -> dict[str, Any]:
    """Times and feature differences of an image encoder per precision: ``encoder`` (a module, e.g. a
    stream's slot; ``name`` labels it) or else the registry's ``name`` with its default config.

    :func:`calibration_split` of ``frames`` calibrates the int8 graph (every other one of the first
    ``2 × calibration``), the others are held out (at most ``held_out_at_most``: None, all): the
    difference is the median over them of ||f − f_fp32|| / ||f_fp32||, the times the median over
    ``repeats`` interleaved rounds of one call per precision and batch (after one warm-up call each;
    no round starts once ``budget_s`` has passed since the first, after at least one), with freed memory
    kept in the heap as training and the stream run (else fp32's large activations are re-mapped and
    page-faulted on every call: up to 20× slower at batch 1 in this VM). ``precisions``: which of
    :data:`PRECISIONS` run (torch fp32 always: it is the reference); e.g. no bf16 where it is emulated.
    """
    from forcevision.utils.runtime import keep_freed_memory

    unknown = sorted(set(precisions) - set(PRECISIONS))
    if unknown:
        raise ValueError(f"precisions: unknown {unknown}; valid: {', '.join(PRECISIONS)}")
    wanted = {"torch_fp32", *precisions}
    keep_freed_memory()
    if encoder is None:
        encoder = ENCODERS.build({"name": name}, config_key=name)
    encoder = encoder.eval()
    cal, held_out = calibration_split(frames, calibration)
    held_out = held_out[:held_out_at_most] if held_out_at_most is not None else held_out
    if len(held_out) == 0:
        raise ValueError(f"frames: {len(frames)} frames leave none held out after {len(cal)} calibrate")
    int8, quantise_s, int8_torch = None, 0.0, None
    if "onnx_int8" in wanted:
        started = time.perf_counter()
        int8 = quantize_image_encoder(encoder, cal, cache_dir, options=options)
        quantise_s = time.perf_counter() - started
    if "torch_int8" in wanted:
        int8_torch = _torch_int8_by_batch(encoder, cal, batches)
    with tempfile.TemporaryDirectory(prefix="forcevision-bench-int8-") as work:
        path = None
        if "onnx_fp32" in wanted:
            path = Path(work) / "fp32.onnx"
            axes = {encoder.input_key: {0: "N"}, FEATURES_OUTPUT: {0: "N"}}
            export_graph(
                encoder, (cal[:2],), path, [encoder.input_key], FEATURES_OUTPUT, axes, AA_RESIZE_OPSET, name
            )
        runners = _runners(encoder, path, int8, sorted(wanted), int8_torch)
    reference = _batched(runners["torch_fp32"], held_out)
    difference = {
        p: 0.0 if p == "torch_fp32" else relative_difference(_batched(run, held_out), reference)
        for p, run in runners.items()
    }
    batches = [b for b in batches if b <= len(held_out)] or [len(held_out)]
    times: dict[str, dict[int, list[float]]] = {p: {b: [] for b in batches} for p in runners}
    for batch in batches:
        for run in runners.values():
            run(held_out[:batch])  # warm-up: first-call allocation and kernel selection
    started = time.perf_counter()
    for i in range(max(1, int(repeats))):
        if i and budget_s is not None and time.perf_counter() - started >= budget_s:
            break
        for batch in batches:
            x = held_out[:batch]
            for precision, run in runners.items():
                start = time.perf_counter()
                run(x)
                times[precision][batch].append(time.perf_counter() - start)
    ms = {
        p: {str(b): round(1e3 * statistics.median(t) / b, 3) for b, t in by.items()}
        for p, by in times.items()
    }
    best = {p: {str(b): round(1e3 * min(t) / b, 3) for b, t in by.items()} for p, by in times.items()}
    return {
        "encoder": name,
        "pretrained": bool(getattr(encoder, "pretrained_loaded", False)),
        "frames": {"calibration": len(cal), "held_out": len(held_out), "shape": list(frames.shape[1:])},
        "batches": list(batches),
        "ms_per_frame": ms,
        "min_ms_per_frame": best,  # the least-disturbed round: on a shared machine noise only adds time
        "speedup_vs_torch_fp32": {
            p: {b: round(ms["torch_fp32"][b] / max(v, 1e-9), 2) for b, v in by.items()}
            for p, by in ms.items()
        },
        "relative_difference_vs_torch_fp32": {p: round(v, 5) for p, v in difference.items()},
        "int8": {**int8.info, "quantise_s": round(quantise_s, 1)} if int8 is not None else None,
        "torch_int8": dict(int8_torch.info) if int8_torch is not None else None,
        "repeats": len(next(iter(next(iter(times.values())).values()))),
    }


def _run(cmd: list[str], cwd: Path) -> float:
    """Run a command line (its output to a log beside the run); its wall time in s, or an error with the tail."""
    started = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env={**os.environ})
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return time.perf_counter() - started


def int8_mae(
    root: str | os.PathLike[str],
    *,
    experiment: str = "rpctcn_lite_liver",
    data: Sequence[str] = (
        "data.synthetic.n_recordings=2",
        "data.synthetic.frames=200",
    ),
    train: Sequence[str] = ("trainer.max_epochs=15",),
    seed: int = 0,
) -> dict[str, Any]:
    """Train ``experiment`` on fp32 features (``data`` overrides: small synthetic liver), then evaluate the
    checkpoint with ``extract.precision=32``, ``bf16`` and ``int8`` (``python -m forcevision eval``); MAE per split."""
    root = Path(root)
    cache = root / "cache"
    common = [*data, f"paths.cache_dir={cache}", "quiet=true"]
    train_cmd = [
        sys.executable, "-m", "forcevision", f"experiment={experiment}", *common, *train, f"seed={seed}",
        "logger=none", "extract.precision=32", f"hydra.run.dir={root / 'train'}",
    ]  # fmt: skip
    out: dict[str, Any] = {"experiment": experiment, "seed": seed, "commands": [" ".join(train_cmd[1:])]}
    out["train_s"] = round(_run(train_cmd, root), 1)
    ckpt = root / "train" / "checkpoints" / "best.ckpt"
    for precision in ("32", "bf16", "int8"):
        run_dir = root / f"eval-{precision}"
        cmd = [
            sys.executable, "-m", "forcevision", "eval", f"ckpt_path={ckpt}", *common,
            f"extract.precision={precision}", f"hydra.run.dir={run_dir}",
        ]  # fmt: skip
        out["commands"].append(" ".join(cmd[1:]))
        wall = _run(cmd, root)
        metrics = json.loads((run_dir / "metrics.json").read_text())
        out[precision] = {
            split: {"mae": metrics[split]["mae"], "n": metrics[split].get("n")}
            for split in ("val", "test")
            if isinstance(metrics.get(split), dict)
        }
        out[precision]["eval_s"] = round(wall, 1)
    for precision in ("bf16", "int8"):
        out[f"test_mae_{precision}_minus_fp32"] = round(
            out[precision]["test"]["mae"] - out["32"]["test"]["mae"], 4
        )
    return out
