"""Every benchmark, side by side in one run: what ``python -m forcevision bench`` does (:func:`run`).

Measures what issue 11 asks of prediction on this machine: encoding once per frame against once per window,
the fully convolutional TCN against per-window heads, the all-in streaming rate of the lite image backbone +
PointNet + causal TCN, of the paper's VGG16 RPC-TCN and of the vision-only deformation histogram (sequential
and, where :data:`~forcevision.benchmarks.stream.PIPELINE_CONFIGS` has one, pipelined), VGG16's extraction
rate against this CPU's bf16 matmul rate, and the ONNX export's agreement and latency ratio; on a GPU, the
streams there too. Writes the result as JSON (``bench.json`` in the run's folder, or ``out``) with the
machine's record, prints the tables and, with ``docs=<file>``, writes them between the bench markers.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig

from forcevision.benchmarks.extract import extract_speedup
from forcevision.benchmarks.inputs import (
    DH_TCN_CAUSAL,
    LITE_POINTNET_CAUSAL,
    RPCTCN_VGG16,
    resolve_source,
    sample_frames,
)
from forcevision.benchmarks.machine import machine_record
from forcevision.benchmarks.matmul import matmul_gflops
from forcevision.benchmarks.onnx_agreement import onnx_agreement
from forcevision.benchmarks.sequence_head import sequence_head_speed
from forcevision.benchmarks.stream import stream_comparison, stream_rate
from forcevision.benchmarks.tables import tables, write_docs
from forcevision.benchmarks.vgg16 import vgg16_extraction
from forcevision.utils.outputs import atomic_write_text, json_safe

__all__ = ["measure", "output_path", "run"]

#: the result's file name in the run's output folder when ``out`` is null
RESULT_FILE = "bench.json"


def output_path(cfg: DictConfig) -> Path:
    """Where the result goes: ``out`` as given, else ``bench.json`` in the run's output folder (Hydra's
    ``runtime.output_dir``; ``outputs/bench`` outside a Hydra run)."""
    if cfg.get("out"):
        return Path(str(cfg.out)).expanduser()
    try:
        from hydra.core.hydra_config import HydraConfig

        folder = Path(HydraConfig.get().runtime.output_dir)
    except ValueError:  # not inside a Hydra run (a test calling run() on a composed config)
        folder = Path("outputs") / "bench"
    return folder / RESULT_FILE


def _streams(
    frames: Sequence[dict[str, Any]], rec: Any, warmup: int, pipelined: bool
) -> dict[str, dict[str, Any]]:
    """Every composition's streaming configurations on the CPU (:func:`stream_comparison`)."""
    from forcevision.data.deformation import estimate_rest_depth

    return {
        "lite_pointnet_causal": stream_comparison(
            "lite_pointnet_causal", LITE_POINTNET_CAUSAL, frames, rec, warmup, pipelined
        ),
        "rpctcn_vgg16": stream_comparison("rpctcn_vgg16", RPCTCN_VGG16, frames, rec, warmup, pipelined),
        # the rest depth from the streamed recording's own frames, label-free, as `stream rest_frames=` does
        "dh_tcn_causal": stream_comparison(
            "dh_tcn_causal",
            DH_TCN_CAUSAL,
            frames,
            rec,
            warmup,
            pipelined,
            rest_depth=estimate_rest_depth(rec.depth),
        ),
    }


def _gpu_streams(frames: Sequence[dict[str, Any]], rec: Any, warmup: int) -> dict[str, dict[str, Any]]:
    """The lite and VGG16 streams on the GPU (batch 1, synchronised per frame)."""
    streams = {
        "lite_pointnet_causal": stream_rate(LITE_POINTNET_CAUSAL, frames, rec, warmup=warmup, device="cuda"),
        "rpctcn_vgg16": stream_rate(
            RPCTCN_VGG16, frames, rec, precision={"rgb": "bf16"}, warmup=warmup, device="cuda"
        ),
    }
    for stream in streams.values():
        stream.pop("forces")
    return streams


def measure(cfg: DictConfig) -> dict[str, Any]:
    """Every measurement at the sizes ``cfg`` asks (``quick``: tiny ones), with the machine's record."""
    quick = bool(cfg.quick)
    source = resolve_source(cfg.get("source"))
    frames, rec = sample_frames(source, 40 if quick else int(cfg.frames))
    result: dict[str, Any] = {
        "machine": machine_record(),
        "source": str(source) if source is not None else "synthetic",
        "quick": quick,
    }
    result["matmul_fp32_gflops"] = matmul_gflops(torch.float32, 1024 if quick else 2048)
    result["matmul_bf16_gflops"] = matmul_gflops(torch.bfloat16, 1024 if quick else 2048)
    result["vgg16"] = vgg16_extraction(batch=2 if quick else 8, repeats=1 if quick else 3)
    result["vgg16_fraction_of_matmul_peak"] = result["vgg16"]["bf16_gflops"] / result["matmul_bf16_gflops"]
    seq = sequence_head_speed(frames=200 if quick else 1000, repeats=2 if quick else 5)
    result["sequence_head"] = seq
    result["sequence_head_speedup"], result["sequence_head_max_abs_diff"] = (
        seq["speedup"],
        seq["max_abs_diff"],
    )
    result["extract"] = extract_speedup(frames[: 24 if quick else int(cfg.extract_frames)], rec)
    result["extract_speedup"] = result["extract"]["speedup"]
    warmup = 4 if quick else 20
    result["streams"] = _streams(frames, rec, warmup, bool(cfg.get("pipelined", True)))
    if torch.cuda.is_available():
        result["streams_gpu"] = _gpu_streams(frames, rec, warmup)
    for name, stream in result["streams"].items():
        # throughput of the best configuration, and that configuration's latency (arrival → force)
        result[f"stream_fps_{name}"] = stream["fps_p50"]
        result[f"stream_fps_p99_{name}"] = stream["fps_p99"]
        result[f"stream_latency_ms_{name}"] = stream["latency_ms_p50"]
        result[f"stream_latency_ms_p99_{name}"] = stream["latency_ms_p99"]
        result[f"stream_latency_fps_{name}"] = stream["latency_fps_p50"]
        result[f"stream_fps_sequential_{name}"] = stream["sequential_fps_p50"]
    result["onnx"] = onnx_agreement(LITE_POINTNET_CAUSAL, runs=3 if quick else 20)
    result["onnx_max_abs_diff"] = float(result["onnx"].get("onnx_max_abs_diff", float("nan")))
    return result


def run(cfg: DictConfig) -> int:
    """The bench app: every measurement, then the JSON result (and the docs tables); exit code 0."""
    from forcevision.utils.runtime import keep_freed_memory

    keep_freed_memory()  # as training does: PointNet's 8 MB activations re-mapped per call cost 2× here
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    result = measure(cfg)
    out = output_path(cfg)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(json_safe(result), indent=2) + "\n")
    text = tables(result)
    print(text)
    print(f"bench.json: {out}")
    if cfg.get("docs"):
        write_docs(Path(cfg.docs), text)
    return 0
