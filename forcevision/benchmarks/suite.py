"""Every benchmark, side by side in one run: what ``python -m forcevision bench`` does (:func:`run`).

Measures what issue 11 asks of prediction on this machine: encoding once per frame against once per window,
the fully convolutional TCN against per-window heads, the all-in streaming rate of the lite image backbone +
PointNet + causal TCN, of the paper's VGG16 RPC-TCN and of the vision-only deformation histogram (sequential
and, where :data:`~forcevision.benchmarks.stream.PIPELINE_CONFIGS` has one, pipelined), VGG16's extraction
rate against this CPU's matmul rate at the precision it ran at (``auto``: bf16 only where native), and the
ONNX export's agreement and latency ratio; with ``device=cuda``, the streams, VGG16 and the matmul rates on
the GPU too. The streams also run with their image slot in int8 (an onnxruntime graph calibrated on the
bench's own frames, cached in ``int8_cache_dir``; building it is timed apart, never in a rate), the int8
section times both image encoders per precision with their int8 feature difference on held-out bench frames,
and the int8 GEMM rate is the yardstick of int8 extraction; ``goals_avx2`` holds issue 29's goal numbers
side by side (:mod:`forcevision.benchmarks.goals`). Each measurement stops repeating after ``budget_s`` (a
slow CPU times fewer repeats or frames of the same work). Writes the result as JSON (``bench.json`` in the run's folder, or ``out``) with the
machine's record and the bench's own wall time, prints the tables and, with ``docs=<file>``, writes them
into that file's section for this CPU kind.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig

from forcevision.benchmarks.extract import extract_speedup
from forcevision.benchmarks.goals import extraction_fractions, goals_record
from forcevision.benchmarks.inputs import (
    DH_TCN_CAUSAL,
    LITE_POINTNET_CAUSAL,
    RPCTCN_VGG16,
    resolve_source,
    sample_frames,
    untrained_module,
)
from forcevision.benchmarks.int8 import (
    PRECISIONS,
    bench_slot_inputs,
    encoder_precisions,
    int8_matmul_rate,
    torch_int8_matmul_rate,
)
from forcevision.benchmarks.machine import machine_record, native_bf16
from forcevision.benchmarks.matmul import matmul_rates, rate_key
from forcevision.benchmarks.onnx_agreement import onnx_agreement
from forcevision.benchmarks.sequence_head import sequence_head_speed
from forcevision.benchmarks.stream import stream_comparison, stream_rate
from forcevision.benchmarks.tables import tables, write_docs
from forcevision.benchmarks.vgg16 import vgg16_extraction
from forcevision.utils.outputs import atomic_write_text, json_safe
from forcevision.utils.precision import auto_precision

__all__ = [
    "DEVICES",
    "DEVICE_STREAMS",
    "bench_device",
    "device_measures",
    "INT8_ENCODERS",
    "fraction_of_peak",
    "int8_section",
    "measure",
    "output_path",
    "run",
]

#: the result's file name in the run's output folder when ``out`` is null
RESULT_FILE = "bench.json"
#: values of the ``device`` key: where the device section runs (cpu: no section, the CPU suite alone)
DEVICES = ("cpu", "cuda")
#: the compositions ``device=cuda`` streams on the GPU (batch 1, synchronised per frame): (model config,
#: torch precision per slot; ``auto`` is bf16 where the GPU supports it)
DEVICE_STREAMS: dict[str, tuple[Mapping[str, Any], dict[str, str]]] = {
    "lite_pointnet_causal": (LITE_POINTNET_CAUSAL, {}),
    "rpctcn_vgg16": (RPCTCN_VGG16, {"rgb": "auto"}),
}


#: the image encoders the int8 section compares per precision: (name, the composition whose rgb slot it is)
INT8_ENCODERS: dict[str, Mapping[str, Any]] = {
    "efficientnet_lite0": LITE_POINTNET_CAUSAL,
    "vgg16": RPCTCN_VGG16,
}


def output_path(cfg: DictConfig) -> Path:
    """Where the result goes: ``out`` as given, else ``bench.json`` in the run's output folder (Hydra's
    ``runtime.output_dir``; ``outputs/bench`` outside a Hydra run), never into docs/."""
    if cfg.get("out"):
        return Path(str(cfg.out)).expanduser()
    try:
        from hydra.core.hydra_config import HydraConfig

        folder = Path(HydraConfig.get().runtime.output_dir)
    except ValueError:  # not inside a Hydra run (a test calling run() on a composed config)
        folder = Path("outputs") / "bench"
    return folder / RESULT_FILE


def bench_device(value: object) -> str:
    """The ``device`` key checked: ``cpu`` or ``cuda``; ``cuda`` without a CUDA device is an error that says
    so before anything is measured."""
    device = str(value or "cpu").strip().lower()
    if device not in DEVICES:
        raise ValueError(f"device: unknown device {value!r}; valid: {', '.join(DEVICES)}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            "device=cuda: this machine has no CUDA device torch can use (torch.cuda.is_available() is False; "
            f"torch {torch.__version__}, built for CUDA {torch.version.cuda}); run device=cpu here, or the "
            "bench on a machine with a GPU"
        )
    return device


def fraction_of_peak(vgg: Mapping[str, Any], rates: Mapping[str, Any]) -> float:
    """VGG16's extraction rate over the matmul rate of the precision it ran at (fp32 extraction: the fp32
    rate), both measured on the same device in the same run."""
    return float(vgg["gflops"]) / float(rates[rate_key(str(vgg["precision"]))])


def _timer(wall: dict[str, float]) -> Callable[[str, Callable[[], Any]], Any]:
    """``timed(name, fn)``: ``fn()``, its wall time (s) recorded in ``wall[name]``."""

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        start = time.perf_counter()
        try:
            return fn()
        finally:
            wall[name] = round(time.perf_counter() - start, 1)

    return timed


def _command() -> str:
    """The command line that made this run (Hydra's task overrides), as a results table states it."""
    try:
        from hydra.core.hydra_config import HydraConfig

        overrides = list(HydraConfig.get().overrides.task)
    except ValueError:
        overrides = []
    return " ".join(["python -m forcevision bench", *overrides])


def _streams(
    frames: Sequence[dict[str, Any]],
    rec: Any,
    warmup: int,
    pipelined: bool,
    budget_s: float | None,
    int8: Mapping[str, Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """Every composition's streaming configurations on the CPU (:func:`stream_comparison`); ``int8``:
    ``int8_calibration`` and ``int8_cache_dir`` of the int8 image slots."""
    from forcevision.data.deformation import estimate_rest_depth

    common = {"warmup": warmup, "pipelined": pipelined, "budget_s": budget_s, **(int8 or {})}
    return {
        "lite_pointnet_causal": stream_comparison(
            "lite_pointnet_causal", LITE_POINTNET_CAUSAL, frames, rec, **common
        ),
        "rpctcn_vgg16": stream_comparison("rpctcn_vgg16", RPCTCN_VGG16, frames, rec, **common),
        # the rest depth from the streamed recording's own frames, label-free, as `stream rest_frames=` does
        "dh_tcn_causal": stream_comparison(
            "dh_tcn_causal", DH_TCN_CAUSAL, frames, rec, rest_depth=estimate_rest_depth(rec.depth), **common
        ),
    }


def device_measures(
    device: str,
    frames: Sequence[dict[str, Any]],
    rec: Any,
    warmup: int,
    budget_s: float | None = None,
    quick: bool = False,
    streams: Mapping[str, tuple[Mapping[str, Any], dict[str, str]]] = DEVICE_STREAMS,
    extraction: bool = True,
) -> dict[str, Any]:
    """The device section (``device=cuda``; any device runs it): the matmul rates there, VGG16's extraction
    at ``auto`` against the matmul rate of the precision it ran at, and ``streams`` at batch 1 (each push
    ends in a host copy of the force: synchronised)."""
    out: dict[str, Any] = {"device": device, "precision_auto": auto_precision(device)}
    out["name"] = torch.cuda.get_device_name(0) if device.startswith("cuda") else machine_record()["cpu"]
    out["matmul"] = matmul_rates(256 if quick else 4096, budget_s=budget_s, device=device)
    if extraction:
        vgg = vgg16_extraction(
            batch=1 if quick else 16, repeats=1 if quick else 5, budget_s=budget_s, device=device
        )
        out["vgg16"] = vgg
        out["vgg16_fraction_of_matmul_peak"] = fraction_of_peak(vgg, out["matmul"])
    out["streams"] = {}
    for name, (model, precision) in streams.items():
        run = stream_rate(model, frames, rec, precision, warmup=warmup, device=device, budget_s=budget_s)
        run.pop("forces")
        out["streams"][name] = run
    return out


def int8_section(
    frames: Sequence[dict[str, Any]],
    calibration: int,
    cache_dir: str | Path | None,
    quick: bool = False,
    budget_s: float | None = None,
    encoders: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Each image encoder of ``encoders`` (the rgb slot of the composition, its weights as the stream's)
    per precision, torch fp32, bf16 autocast where native and onnxruntime int8
    (:func:`~forcevision.benchmarks.int8.encoder_precisions`), on the bench's frames: the same calibration
    frames as the int8 streams (so the same cached graph), the int8 feature difference on held-out ones
    (at most 4 quick, 16 else); batches 1 and 8 (quick: 1 and 2). ``encoders`` None: :data:`INT8_ENCODERS`."""
    wanted = [p for p in PRECISIONS if p != "onnx_fp32" and (p != "torch_bf16_autocast" or native_bf16())]
    held_out = 4 if quick else 16
    out: dict[str, Any] = {}
    for name, model in (INT8_ENCODERS if encoders is None else encoders).items():
        encoder = untrained_module(model).estimator.encoders["rgb"]
        inputs = bench_slot_inputs(frames[: 2 * calibration + held_out], encoder.input_key)
        out[name] = encoder_precisions(
            name,
            inputs,
            calibration=calibration,
            batches=(1, 2) if quick else (1, 8),
            repeats=1 if quick else 3,
            cache_dir=cache_dir,
            encoder=encoder,
            precisions=wanted,
            held_out_at_most=held_out,
            budget_s=budget_s,
        )
    return out


def _mae_file(value: object) -> dict[str, Any] | None:
    """The force-MAE cost of int8 from a ``bench/int8.py --mae`` output (``int8_mae``), if given: its
    runs and the file; the bench never trains. A missing or unreadable file is said and skipped."""
    if not value:
        return None
    path = Path(str(value)).expanduser()
    try:
        runs = json.loads(path.read_text()).get("mae")
    except (OSError, ValueError, AttributeError) as exc:
        print(f"bench: int8_mae={value}: not read ({exc}); the MAE cost is left out", file=sys.stderr)
        return None
    if not runs:
        print(f"bench: int8_mae={value}: no 'mae' entry (run bench/int8.py --mae)", file=sys.stderr)
        return None
    return {"file": str(path), "runs": list(runs)}


@contextmanager
def _int8_cache(value: object) -> Iterator[str]:
    """The int8 graphs' folder: ``int8_cache_dir`` as given, else a temporary one for this run (each graph
    is still built once per run: the streams and the int8 section share it)."""
    if value:
        yield str(Path(str(value)).expanduser())
        return
    with tempfile.TemporaryDirectory(prefix="forcevision-bench-int8-") as tmp:
        yield tmp


def measure(cfg: DictConfig) -> dict[str, Any]:
    """Every measurement at the sizes ``cfg`` asks (``quick``: tiny ones), with the machine's record; each
    one within ``budget_s`` seconds where it can (fewer repeats or frames of the same work, never others)."""
    quick = bool(cfg.quick)
    bench_device(cfg.get("device"))
    budget = float(cfg.budget_s) if cfg.get("budget_s") is not None else None
    source = resolve_source(cfg.get("source"))
    frames, rec = sample_frames(source, 40 if quick else int(cfg.frames))
    result: dict[str, Any] = {
        "machine": machine_record(),
        "source": str(source) if source is not None else "synthetic",
        "quick": quick,
        "budget_s": budget,
    }
    wall = result["section_wall_s"] = {}  # where the bench's own time goes, per measurement
    timed = _timer(wall)
    with _int8_cache(cfg.get("int8_cache_dir")) as cache:
        calibration = int(cfg.get("int8_calibration") or 32)
        int8 = {"int8_calibration": min(calibration, 8) if quick else calibration, "int8_cache_dir": cache}
        result["int8_calibration"] = {
            "frames": int8["int8_calibration"],
            "sample": "every other one of the bench's first 2 × frames (deterministic)",
            "cache_dir": str(cfg.get("int8_cache_dir")) if cfg.get("int8_cache_dir") else None,
        }
        _measure_all(cfg, result, timed, frames, rec, int8)
    result["extraction_fractions"] = extraction_fractions(result)
    result["goals_avx2"] = goals_record(result)
    return result


def _measure_all(
    cfg: DictConfig,
    result: dict[str, Any],
    timed: Callable[[str, Callable[[], Any]], Any],
    frames: Sequence[dict[str, Any]],
    rec: Any,
    int8: Mapping[str, Any],
) -> None:
    """The measurements of :func:`measure`, into ``result`` (``int8``: the int8 slots' calibration)."""
    quick = bool(cfg.quick)
    device = bench_device(cfg.get("device"))
    budget = float(cfg.budget_s) if cfg.get("budget_s") is not None else None
    result["matmul"] = timed("matmul", lambda: matmul_rates(1024 if quick else 2048, budget_s=budget))
    gemm = timed("matmul_int8", lambda: int8_matmul_rate(1024 if quick else 2048, budget_s=budget))
    result["matmul"]["int8_gops"] = gemm["int8_gops"]
    result["matmul"]["runs"]["int8"] = {**gemm["runs"], "kernel": gemm["kernel"], "n": gemm["n"]}
    gemm = timed(
        "matmul_int8_torch", lambda: torch_int8_matmul_rate(1024 if quick else 2048, budget_s=budget)
    )
    result["matmul"]["int8_torch_gops"] = gemm["int8_gops"]
    result["matmul"]["runs"]["int8_torch"] = {**gemm["runs"], "kernel": gemm["kernel"], "n": gemm["n"]}
    result["matmul_fp32_gflops"] = result["matmul"]["fp32_gflops"]
    result["matmul_bf16_gflops"] = result["matmul"]["bf16_gflops"]
    result["matmul_int8_gops"] = result["matmul"]["int8_gops"]
    result["matmul_fastest_precision"] = result["matmul"]["fastest"]
    vgg = timed(
        "vgg16", lambda: vgg16_extraction(batch=2 if quick else 8, repeats=1 if quick else 3, budget_s=budget)
    )
    result["vgg16"] = vgg
    # against the matmul rate of the precision VGG16 ran at (auto: bf16 only where native), on this CPU
    result["vgg16_fraction_of_matmul_peak"] = fraction_of_peak(vgg, result["matmul"])
    seq = timed(
        "sequence_head", lambda: sequence_head_speed(frames=200 if quick else 1000, repeats=2 if quick else 5)
    )
    result["sequence_head"] = seq
    result["sequence_head_speedup"], result["sequence_head_max_abs_diff"] = (
        seq["speedup"],
        seq["max_abs_diff"],
    )
    extract_frames = frames[: 24 if quick else int(cfg.extract_frames)]
    result["extract"] = timed("extract", lambda: extract_speedup(extract_frames, rec, budget_s=budget))
    result["extract_speedup"] = result["extract"]["speedup"]
    warmup = 4 if quick else 20
    pipelined = bool(cfg.get("pipelined", True))
    result["streams"] = timed("streams", lambda: _streams(frames, rec, warmup, pipelined, budget, int8))
    cal, cache = int(int8["int8_calibration"]), int8["int8_cache_dir"]
    result["int8"] = timed("int8", lambda: int8_section(frames, cal, cache, quick, budget))
    mae = _mae_file(cfg.get("int8_mae"))
    if mae is not None:
        result["int8"]["mae"] = mae
    if device != "cpu":
        result[device] = timed(device, lambda: device_measures(device, frames, rec, warmup, budget, quick))
    for name, stream in result["streams"].items():
        # throughput of the best configuration, and that configuration's latency (arrival → force)
        result[f"stream_fps_{name}"] = stream["fps_p50"]
        result[f"stream_fps_p99_{name}"] = stream["fps_p99"]
        result[f"stream_latency_ms_{name}"] = stream["latency_ms_p50"]
        result[f"stream_latency_ms_p99_{name}"] = stream["latency_ms_p99"]
        result[f"stream_latency_fps_{name}"] = stream["latency_fps_p50"]
        result[f"stream_fps_sequential_{name}"] = stream["sequential_fps_p50"]
    result["onnx"] = timed("onnx", lambda: onnx_agreement(LITE_POINTNET_CAUSAL, runs=3 if quick else 20))
    result["onnx_max_abs_diff"] = float(result["onnx"].get("onnx_max_abs_diff", float("nan")))


def run(cfg: DictConfig) -> int:
    """The bench app: every measurement, then the JSON result (with the bench's wall time) and, with
    ``docs``, the tables in that file's section for this CPU kind; exit code 0."""
    from forcevision.utils.runtime import keep_freed_memory

    started, date = time.perf_counter(), datetime.now().strftime("%Y-%m-%d %H:%M")
    bench_device(cfg.get("device"))  # device=cuda without a GPU fails now, not after the CPU measurements
    keep_freed_memory()  # as training does: PointNet's 8 MB activations re-mapped per call cost 2× here
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    result = measure(cfg)
    result["command"], result["date"] = _command(), date
    result["wall_time_s"] = round(time.perf_counter() - started, 1)
    out = output_path(cfg)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(json_safe(result), indent=2) + "\n")
    text = tables(result)
    print(text)
    print(f"bench.json: {out} (the bench took {result['wall_time_s']:.0f} s)")
    if cfg.get("docs"):
        write_docs(Path(cfg.docs), text, result)
    return 0
