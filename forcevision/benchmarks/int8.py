"""int8 against fp32 and bf16 image encoders, side by side in one process: ms per frame, feature difference, MAE.

:func:`encoder_precisions` times one registered image encoder at each batch size in torch fp32, torch bf16
autocast (as ``extract.precision=bf16`` runs it), onnxruntime fp32 (the same graph unquantised: what the
runtime alone gives) and onnxruntime int8 (:func:`forcevision.inference.int8.quantize_image_encoder`), in
interleaved rounds so that a busy machine slows them alike, and measures each one's relative feature
difference to torch fp32 on held-out frames. :func:`int8_mae` trains a composition on fp32 features and
evaluates the checkpoint with ``extract.precision=32`` and ``int8`` through the command line.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from forcevision.inference.int8 import Int8Options, quantize_image_encoder, relative_difference
from forcevision.inference.onnx_backend import ort_session
from forcevision.inference.onnx_graph import FEATURES_OUTPUT, export_graph
from forcevision.inference.onnx_ops import AA_RESIZE_OPSET
from forcevision.registry import ENCODERS

__all__ = ["PRECISIONS", "encoder_precisions", "int8_mae", "liver_frames"]

#: what is timed, in this order within each round
PRECISIONS = ("torch_fp32", "torch_bf16_autocast", "onnx_fp32", "onnx_int8")


def liver_frames(n: int = 64, seed: int = 0) -> Tensor:
    """``n`` consecutive synthetic liver frames as uint8 model inputs ``[n, 3, 224, 224]``."""
    from forcevision.synth.generate import generate_recordings

    rec = generate_recordings("liver", n_recordings=1, frames=n, seed=seed)[0]
    return torch.from_numpy(np.ascontiguousarray(rec.rgb.transpose(0, 3, 1, 2)))


def _runners(encoder: torch.nn.Module, onnx_path: Path, int8: Any) -> dict[str, Callable[[Tensor], Tensor]]:
    session = ort_session(onnx_path, spinning=False)
    name = session.get_inputs()[0].name

    def torch_fp32(x: Tensor) -> Tensor:
        with torch.inference_mode():
            return encoder(x)

    def torch_bf16(x: Tensor) -> Tensor:
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            return encoder(x).float()

    def onnx_fp32(x: Tensor) -> Tensor:
        return torch.from_numpy(session.run(None, {name: x.numpy()})[0])

    return dict(zip(PRECISIONS, (torch_fp32, torch_bf16, onnx_fp32, int8), strict=True))


def encoder_precisions(
    name: str,
    frames: Tensor,
    *,
    calibration: int = 32,
    batches: Sequence[int] = (1, 8),
    repeats: int = 5,
    cache_dir: str | os.PathLike[str] | None = None,
    options: Int8Options | None = None,
) -> dict[str, Any]:
    """Times and feature differences of encoder ``name`` (registry name, default config) per precision.

    The first ``calibration`` of ``frames`` (every other one) calibrate the int8 graph, the others are held
    out: the difference is the median over them of ||f − f_fp32|| / ||f_fp32||, the times the median over
    ``repeats`` interleaved rounds of one call per precision and batch (after one warm-up call each), with
    freed memory kept in the heap as training and the stream run (else fp32's large activations are
    re-mapped and page-faulted on every call: up to 20× slower at batch 1 in this VM).
    """
    from forcevision.utils.runtime import keep_freed_memory

    keep_freed_memory()
    encoder = ENCODERS.build({"name": name}, config_key=name).eval()
    cal, held_out = frames[: 2 * calibration : 2], frames[1 : 2 * calibration : 2]
    held_out = torch.cat([held_out, frames[2 * calibration :]])
    started = time.perf_counter()
    int8 = quantize_image_encoder(encoder, cal, cache_dir, options=options)
    quantise_s = time.perf_counter() - started
    with tempfile.TemporaryDirectory(prefix="forcevision-bench-int8-") as work:
        path = Path(work) / "fp32.onnx"
        axes = {encoder.input_key: {0: "N"}, FEATURES_OUTPUT: {0: "N"}}
        export_graph(
            encoder, (cal[:2],), path, [encoder.input_key], FEATURES_OUTPUT, axes, AA_RESIZE_OPSET, name
        )
        runners = _runners(encoder, path, int8)
    reference = runners["torch_fp32"](held_out).numpy()
    difference = {p: relative_difference(run(held_out).numpy(), reference) for p, run in runners.items()}
    times: dict[str, dict[int, list[float]]] = {p: {b: [] for b in batches} for p in runners}
    for batch in batches:
        for run in runners.values():
            run(held_out[:batch])  # warm-up: first-call allocation and kernel selection
    for _ in range(max(1, int(repeats))):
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
        "ms_per_frame": ms,
        "min_ms_per_frame": best,  # the least-disturbed round: on a shared machine noise only adds time
        "speedup_vs_torch_fp32": {
            p: {b: round(ms["torch_fp32"][b] / max(v, 1e-9), 2) for b, v in by.items()}
            for p, by in ms.items()
        },
        "relative_difference_vs_torch_fp32": {p: round(v, 5) for p, v in difference.items()},
        "int8": {**int8.info, "quantise_s": round(quantise_s, 1)},
        "repeats": repeats,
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
