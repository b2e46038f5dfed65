"""All-in streaming rates: decode, preprocessing, points, encoders and head, per frame, sequential and pipelined.

Each composition's configurations (:data:`STREAM_CONFIGS`, :data:`PIPELINE_CONFIGS`) are timed side by side
in one run. Throughput is 1000 / the median interval between outputs, latency a frame's arrival to its force;
each configuration's forces are compared with the composition's first (fp32) configuration's. A slot at
precision ``int8`` (an image encoder) runs as an int8 onnxruntime graph calibrated on the bench's own frames
(:func:`forcevision.benchmarks.int8.bench_int8_runners`: every other one of the first ``2 × int8_calibration``,
deterministic), cached in ``int8_cache_dir``; quantising (or loading) it is recorded as ``int8_prepare_s``,
never inside a rate. A slot at :data:`INDUCTOR` runs compiled by inductor in fp32, one at
:data:`INT8_INDUCTOR` as static int8 in torch (PT2E, oneDNN kernels; :mod:`forcevision.inference.torch_slots`),
calibrated on the same frames and compiled before its first timed frame: every kernel of those slots obeys
the CPU limits (``ATEN_CPU_CAPABILITY``, ``ONEDNN_MAX_CPU_ISA``), unlike onnxruntime's.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from forcevision.benchmarks.inputs import decode, untrained_module
from forcevision.benchmarks.onnx_agreement import export_untrained
from forcevision.benchmarks.stream_configs import PIPELINE_CONFIGS, STREAM_CONFIGS, plan, resolved_configs
from forcevision.inference.torch_slots import INDUCTOR, INT8_INDUCTOR, split_engines, torch_slot_runners

__all__ = [
    "INDUCTOR",
    "INT8_INDUCTOR",
    "PIPELINE_CONFIGS",
    "STREAM_CONFIGS",
    "backend_for",
    "difference_to",
    "resolved_configs",
    "stream_comparison",
    "stream_rate",
    "stream_timing",
    "within_budget",
]


def stream_timing(
    arrived: Sequence[float], done: Sequence[float], compute_ms: Sequence[float]
) -> dict[str, float]:
    """Rates of a stream's outputs (oldest first): ``arrived`` and ``done`` are when each output's
    completing frame was handed in and its force came out (``time.perf_counter()`` s).

    Throughput ``fps_p50`` / ``fps_p99`` is 1000 / the median (99th percentile) interval in ms between
    successive outputs; latency is ``done − arrived`` (``latency_fps_*`` its inverse, what a stream
    that waits for each force before the next frame would give); ``compute_ms_*`` the compute alone.
    """
    intervals = np.diff(np.asarray(done, dtype=np.float64)) * 1e3
    latency = (np.asarray(done, dtype=np.float64) - np.asarray(arrived, dtype=np.float64)) * 1e3
    if len(intervals) < 1:
        raise ValueError(f"stream timing: needs at least 2 timed outputs, got {len(done)}")
    p50, p99 = (float(np.percentile(intervals, q)) for q in (50, 99))
    lat50, lat99 = (float(np.percentile(latency, q)) for q in (50, 99))
    return {
        "fps_p50": 1e3 / p50,
        "fps_p99": 1e3 / p99,
        "interval_ms_p50": p50,
        "interval_ms_p99": p99,
        "latency_ms_p50": lat50,
        "latency_ms_p99": lat99,
        "latency_fps_p50": 1e3 / lat50,
        "latency_fps_p99": 1e3 / lat99,
        "compute_ms_p50": float(np.percentile(compute_ms, 50)),
        "compute_ms_p99": float(np.percentile(compute_ms, 99)),
        # the per-frame time as earlier benches reported it: the latency
        "ms_p50": lat50,
        "ms_p99": lat99,
    }


def within_budget(frames: Sequence[Any], budget_s: float | None, at_least: int) -> Iterator[Any]:
    """``frames`` in order, until ``budget_s`` seconds have passed since the first was taken and at least
    ``at_least`` were: a stream whose frames are slow on this machine times fewer of the same frames."""
    start = time.perf_counter()
    for i, frame in enumerate(frames):
        if budget_s is not None and i >= at_least and time.perf_counter() - start >= budget_s:
            return
        yield frame


def stream_rate(
    model: Mapping[str, Any],
    frames: Sequence[Mapping[str, str]],
    recording: Any,
    precision: str | Mapping[str, str] = "32",
    channels_last: bool = False,
    warmup: int = 20,
    device: str = "cpu",
    onnx_slots: Sequence[str] = (),
    pipeline: Mapping[str, Any] | None = None,
    ort_threads: int | None = None,
    rest_depth: np.ndarray | None = None,
    budget_s: float | None = None,
    min_frames: int = 20,
    int8_calibration: int = 32,
    int8_cache_dir: str | Path | None = None,
) -> dict[str, Any]:
    """All-in streaming rate: for every frame, decode its PNGs and ``push`` it (points, encoders, head).

    ``onnx_slots`` (encoder slots and/or ``head``) run in onnxruntime (fp32, from an export of the same
    module, ``ort_threads`` intra-op threads per session; None: torch's count), the rest in torch at
    ``precision``. ``pipeline`` (``PipelinedStream`` keywords: ``early_slots``, ``prepare_threads``,
    ``model_threads``, ``in_flight``) pipelines the stream, decode included, frames pushed as fast as
    it takes them; None: the sequential ``StreamingPredictor``, decode then push, one after the other.
    Returns :func:`stream_timing` over the outputs of frames from ``warmup`` on, the wait (lookahead
    frames) and the forces (to compare configurations). On a GPU each push ends in a host copy of the
    force, so the time includes the synchronisation. ``rest_depth``: for compositions that read one.
    ``budget_s``: no frame is handed in once that many seconds have passed since the first, if at least
    ``min_frames`` after the warm-up were (a slow stream times fewer of the same frames; None: all).
    ``int8`` slots (:func:`backend_for`) are calibrated on ``frames`` and kept in ``int8_cache_dir``.
    """
    from forcevision.inference.stream import StreamingPredictor
    from forcevision.inference.stream_pipeline import PipelinedStream

    module = untrained_module(model).to(device)
    arrived: list[float] = []
    done: list[float] = []
    compute: list[float] = []
    forces: list[float] = []
    with tempfile.TemporaryDirectory(prefix="forcevision-bench-stream-") as tmp:
        backend, precisions, int8_info = backend_for(
            module,
            precision,
            channels_last,
            onnx_slots,
            ort_threads,
            frames=frames,
            export=lambda: export_untrained(
                untrained_module(model), Path(tmp), depth_hw=recording.depth.shape[1:]
            ),
            int8_calibration=int8_calibration,
            int8_cache_dir=int8_cache_dir,
            intrinsics=recording.intrinsics,
        )
        lookahead = int(backend.lookahead)
        first_out = max(warmup, int(backend.lookbehind) + lookahead)  # the first timed output's push
        handed = within_budget(frames, budget_s, first_out + max(2, min_frames))
        if pipeline is None:
            predictor = StreamingPredictor(backend, intrinsics=recording.intrinsics, rest_depth=rest_depth)
            for i, frame in enumerate(handed):
                start = time.perf_counter()
                out = predictor.push(decode(frame))
                end = time.perf_counter()
                if out is not None:
                    forces.append(out.force)
                    if i >= warmup:
                        arrived.append(start)
                        done.append(end)
                        compute.append((end - start) * 1e3)
        else:
            with PipelinedStream(
                backend,
                decode=decode,
                intrinsics=recording.intrinsics,
                rest_depth=rest_depth,
                **dict(pipeline),
            ) as stream:
                for out in stream.run(handed):
                    forces.append(out.force)
                    if out.frame + lookahead >= warmup:
                        arrived.append(out.arrived_s)
                        done.append(out.done_s)
                        compute.append(out.timing.total_ms)
    return {
        **stream_timing(arrived, done, compute),
        "frames": len(done),
        "lookahead_frames": lookahead,
        "precision": precisions,
        "int8": int8_info,
        "onnx_slots": list(onnx_slots),
        "ort_threads": ort_threads,
        "channels_last": channels_last,
        "pipeline": dict(pipeline) if pipeline is not None else None,
        "forces": forces,
    }


def backend_for(
    module: Any,
    precision: str | Mapping[str, str],
    channels_last: bool = False,
    onnx_slots: Sequence[str] = (),
    ort_threads: int | None = None,
    *,
    frames: Sequence[Mapping[str, str]] = (),
    export: Callable[[], Path] | None = None,
    int8_calibration: int = 32,
    int8_cache_dir: str | Path | None = None,
    intrinsics: Any = None,
) -> tuple[Any, dict[str, str], dict[str, Any] | None]:
    """A stream's backend of ``module``: torch at ``precision`` (a string or per slot), ``onnx_slots`` in
    onnxruntime (fp32 graphs from ``export()``, an export folder), ``int8`` slots (image encoders) as
    int8 graphs calibrated on ``frames`` (:func:`~forcevision.benchmarks.int8.bench_int8_runners`,
    ``ort_threads`` threads), and the torch engines' slots (:data:`INDUCTOR`, :data:`INT8_INDUCTOR`) as torch runners
    (:func:`bench_torch_runners`; ``intrinsics``: the recording's, for a points slot's calibration clouds).
    Returns the backend, the precision per slot (``int8`` where it runs so, the engine's name for a torch
    runner) and how the int8 graphs and runners were made (None without any)."""
    from forcevision.inference.backends import TorchBackend, onnx_where_asked
    from forcevision.inference.int8_slots import split_precision, with_int8

    slots = {slot: enc.input_key for slot, enc in module.estimator.encoders.items()}
    precision, engines = split_engines(precision)
    in_torch, int8 = split_precision(precision if isinstance(precision, Mapping) else str(precision), slots)
    torch_backend = TorchBackend(module, precision=in_torch, channels_last=channels_last)
    backend: Any = torch_backend
    if onnx_slots:
        from forcevision.inference.onnx_backend import OnnxBackend

        if export is None:
            raise ValueError(f"onnx_slots {list(onnx_slots)}: give export= (a function making the export)")
        backend = onnx_where_asked(backend, OnnxBackend(export(), threads=ort_threads), onnx_slots)
    precisions = {**torch_backend.precisions, **dict.fromkeys(int8, "int8"), **engines}
    if not int8 and not engines:
        return backend, precisions, None
    from forcevision.benchmarks.int8 import bench_int8_runners

    runners, info = bench_int8_runners(
        module, int8, frames, int8_calibration, int8_cache_dir, threads=ort_threads
    )
    if engines:
        compiled, compiled_info = bench_torch_runners(module, engines, frames, int8_calibration, intrinsics)
        runners, info = {**runners, **compiled}, {**info, **compiled_info}
    prepare = sum(part["prepare_s"] for part in info.values())
    return with_int8(backend, runners), precisions, {"slots": info, "int8_prepare_s": round(prepare, 1)}


def bench_torch_runners(
    module: Any,
    engines: Mapping[str, str],
    frames: Sequence[Mapping[str, str]],
    calibration: int = 32,
    intrinsics: Any = None,
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """:func:`~forcevision.inference.torch_slots.torch_slot_runners` of ``engines`` calibrated on the same
    bench frames as the onnxruntime int8 graphs (every other one of the first ``2 × calibration``), and per
    slot how each was made (``prepare_s``: building and compiling, never inside a rate)."""
    from forcevision.benchmarks.int8 import bench_slot_inputs, calibration_split
    from forcevision.inference.backends import checkpoint_points

    encoders = module.estimator.encoders

    def inputs(slot: str) -> Any:
        every = bench_slot_inputs(
            frames[: 2 * max(1, int(calibration))],
            encoders[slot].input_key,
            points=checkpoint_points(module),
            intrinsics=intrinsics,
        )
        return calibration_split(every, calibration)[0]

    runners = torch_slot_runners(encoders, engines, inputs)
    return dict(runners), {slot: dict(r.info) for slot, r in runners.items()}


def difference_to(reference: Mapping[str, Any], other: Mapping[str, Any]) -> dict[str, float]:
    """How far a stream's forces are from a reference stream's over the frames both streamed (same
    weights; a budgeted stream may stop early): the largest absolute difference, and it over the
    reference forces' spread (std over those frames)."""
    n = min(len(reference["forces"]), len(other["forces"]))
    ref, out = np.asarray(reference["forces"][:n], float), np.asarray(other["forces"][:n], float)
    diff = float(np.abs(ref - out).max()) if len(ref) else float("nan")
    spread = float(ref.std()) if len(ref) > 1 else float("nan")
    return {"max_abs_diff": diff, "relative_to_spread": diff / spread if spread > 0 else float("nan")}


def stream_comparison(
    name: str,
    model: Mapping[str, Any],
    frames: Sequence[Mapping[str, str]],
    recording: Any,
    warmup: int,
    pipelined: bool = True,
    rest_depth: np.ndarray | None = None,
    budget_s: float | None = None,
    int8_calibration: int = 32,
    int8_cache_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Every configuration of :data:`STREAM_CONFIGS` ``[name]`` and (``pipelined``) of
    :data:`PIPELINE_CONFIGS` ``[name]``, side by side: throughput and latency, each one's force
    difference to the first, and a pipelined one's to the sequential stream it pipelines (same backends:
    0 unless the thread counts change the kernels' sums). ``best`` names the highest throughput at the
    median, ``best_sequential`` the best without a pipeline; the latency is ``best``'s. ``twins``: the
    configurations that resolved to another's backends on this CPU (``auto`` as fp32) and were not
    timed again; ``budget_s`` bounds each stream's time (:func:`stream_rate`); ``int8`` slots are
    calibrated on ``int8_calibration`` of ``frames`` and kept in ``int8_cache_dir``."""
    sequential, runs_planned, twins = plan(name, pipelined)
    runs: dict[str, dict[str, Any]] = {}
    for label, base, ort_threads, pipeline in runs_planned:
        precision, channels_last, onnx_slots = sequential[base or label]
        runs[label] = stream_rate(
            model,
            frames,
            recording,
            precision=precision,
            channels_last=channels_last,
            warmup=warmup,
            onnx_slots=onnx_slots,
            pipeline=pipeline,
            ort_threads=ort_threads,
            rest_depth=rest_depth,
            budget_s=budget_s,
            int8_calibration=int8_calibration,
            int8_cache_dir=int8_cache_dir,
        )
        if base is not None:
            runs[label]["pipelines"] = base
            runs[label]["difference_to_sequential"] = difference_to(runs[base], runs[label])
    reference = next(iter(runs.values()))
    for run in runs.values():
        run["difference_to_first"] = difference_to(reference, run)
    for run in runs.values():
        run.pop("forces")
    best = max(runs, key=lambda k: runs[k]["fps_p50"])
    best_sequential = max(sequential, key=lambda k: runs[k]["fps_p50"])
    return {
        "configs": runs,
        "twins": twins,
        "best": best,
        "fps_p50": runs[best]["fps_p50"],
        "fps_p99": runs[best]["fps_p99"],
        "latency_ms_p50": runs[best]["latency_ms_p50"],
        "latency_ms_p99": runs[best]["latency_ms_p99"],
        "latency_fps_p50": runs[best]["latency_fps_p50"],
        "best_sequential": best_sequential,
        "sequential_fps_p50": runs[best_sequential]["fps_p50"],
    }
