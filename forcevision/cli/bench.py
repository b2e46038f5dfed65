"""One benchmark for inference: ``python -m forcevision bench [quick=true] [out=bench.json]``.

Measures side by side, in one run, what issue 11 asks of prediction on this machine: encoding once per
frame against once per window (the reference code's way), the fully convolutional TCN against
per-window heads, the all-in streaming rate (decode, preprocessing, points, encoders, head) of the
lite image backbone + PointNet + causal TCN and of the paper's VGG16 RPC-TCN, VGG16's feature
extraction rate against this CPU's bf16 matmul rate, and the ONNX export's agreement and latency ratio.
Absolute times hold only on the machine that made them (and a shared machine moves them): read the
ratios. Medians, with p99 for streaming. Each stream runs sequentially (decode, then push) and, where
:data:`PIPELINE_CONFIGS` has one, pipelined (``forcevision.inference.stream_pipeline``: preparation and the model
overlap in two threads); throughput is 1000 / the median interval between outputs, latency a frame's
arrival to its force. Where a GPU is present, the streams are timed on it too.
Writes ``bench.json`` and, with ``docs=<file>``, the tables between ``<!-- bench:start -->`` and
``<!-- bench:end -->`` in that file.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from forcevision.utils.outputs import atomic_write_text, json_safe

__all__ = [
    "extract_speedup",
    "main",
    "matmul_gflops",
    "onnx_agreement",
    "run",
    "sequence_head_speed",
    "stream_rate",
    "stream_timing",
    "vgg16_extraction",
]

#: the paper's composition and the lite one, as model configs (causal: lookahead 0, as for haptics)
RPCTCN_VGG16 = {
    "encoders": {"rgb": {"name": "vgg16", "pretrained": False}, "points": {"name": "pointnet"}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 15},
}
LITE_POINTNET_CAUSAL = {
    "encoders": {"rgb": {"name": "efficientnet_lite0"}, "points": {"name": "pointnet"}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 15, "causal": True},
}
#: the vision-only composition below the median on held-out blocks, causal: depth − rest depth histogram → TCN
DH_TCN_CAUSAL = {
    "encoders": {"deformation": {"name": "deformation_histogram"}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 15, "causal": True},
}
SHARED_SAMPLE = Path("../shared/data/gao2018-liver-1-1")
START, END = "<!-- bench:start -->", "<!-- bench:end -->"


def _median_ms(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``fn`` in milliseconds over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def matmul_gflops(dtype: torch.dtype, n: int = 2048, repeats: int = 5) -> float:
    """Rate of an ``n × n`` matmul in GFLOP/s (2n³ flops), median of ``repeats``: the CPU's practical peak."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    ms = _median_ms(lambda: a @ b, repeats, warmup=2)
    return 2 * n**3 / (ms * 1e-3) / 1e9


def _module(model: Mapping[str, Any]) -> Any:
    """An untrained ForceLitModule of ``model`` (timing does not depend on the weights' values)."""
    from forcevision.lit.module import ForceLitModule

    torch.manual_seed(0)
    return ForceLitModule(model=dict(model)).eval()


def _flops(encoder: torch.nn.Module, x: torch.Tensor) -> float:
    """Multiply-add flops (×2) of the convolutions and linear layers of one forward of ``x``."""
    total = [0.0]

    def count(mod: torch.nn.Module, _inp: Any, out: torch.Tensor) -> None:
        if isinstance(mod, torch.nn.Conv2d):
            k = mod.kernel_size[0] * mod.kernel_size[1] * mod.in_channels // mod.groups
            total[0] += 2.0 * out.numel() * k
        elif isinstance(mod, torch.nn.Linear):
            total[0] += 2.0 * out.numel() * mod.in_features

    hooks = [m.register_forward_hook(count) for m in encoder.modules()]
    try:
        with torch.inference_mode():
            encoder(x)
    finally:
        for h in hooks:
            h.remove()
    return total[0]


def vgg16_extraction(batch: int = 8, repeats: int = 3, size: int = 224) -> dict[str, float]:
    """VGG16 (to ReLU(fc6)) feature extraction at ``batch``: fp32, and bf16 weights + channels_last.

    Returns ms per frame for both, GFLOP per frame, the bf16 rate and the relative feature difference.
    """
    from forcevision.inference.backends import TorchBackend

    x = torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8)
    fp32 = TorchBackend(_module(RPCTCN_VGG16))
    flops = _flops(fp32.estimator.encoders["rgb"], x[:1])
    ref = fp32.encode("rgb", x)
    fp32_ms = _median_ms(lambda: fp32.encode("rgb", x), repeats) / batch
    bf16 = TorchBackend(_module(RPCTCN_VGG16), precision={"rgb": "bf16"}, channels_last=True)
    out = bf16.encode("rgb", x)
    bf16_ms = _median_ms(lambda: bf16.encode("rgb", x), repeats) / batch
    return {
        "gflop_per_frame": flops / 1e9,
        "fp32_ms_per_frame": fp32_ms,
        "bf16_ms_per_frame": bf16_ms,
        "bf16_gflops": flops / (bf16_ms * 1e-3) / 1e9,
        "bf16_relative_feature_difference": float((out - ref).norm() / ref.norm()),
        "batch": batch,
    }


def _sample_frames(source: Path | None, n: int) -> tuple[list[dict[str, Any]], Any]:
    """``n`` frames as a camera delivers them (decoded from PNG when the shared sample is there) and the
    recording they come from (for intrinsics); a synthetic recording otherwise."""
    import cv2

    from forcevision.data.loading import load_recordings

    if source is not None and source.is_dir():
        rec = load_recordings({"root": str(source)})[0]
        rgb_dir = next(source.glob("rgbimage*"))
        depth_dir = next(source.glob("depthimage*"))
        paths = [
            (rgb_dir / f"data{i + 1}.png", depth_dir / f"data{i + 1}.png") for i in range(min(n, len(rec)))
        ]
        return [{"rgb_path": str(r), "depth_path": str(d)} for r, d in paths], rec
    from forcevision.synth.generate import generate_recordings

    rec = generate_recordings(n_recordings=1, frames=max(n, 32), seed=0)[0]
    tmp = Path(tempfile.mkdtemp(prefix="forcevision-bench-"))
    frames = []
    for i in range(n):
        rgb, depth = tmp / f"rgb{i}.png", tmp / f"depth{i}.png"
        cv2.imwrite(str(rgb), cv2.cvtColor(rec.rgb[i], cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(depth), rec.depth[i])
        frames.append({"rgb_path": str(rgb), "depth_path": str(depth)})
    return frames, rec


def _decode(frame: Mapping[str, str]) -> dict[str, np.ndarray]:
    """PNG files → the frame mapping the streaming predictor takes (RGB order, raw depth)."""
    import cv2

    bgr = cv2.imread(frame["rgb_path"], cv2.IMREAD_COLOR)
    depth = cv2.imread(frame["depth_path"], cv2.IMREAD_UNCHANGED)
    return {"rgb": cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), "depth": depth}


def _onnx_export(module: Any, directory: Path, depth_hw: Sequence[int] = (151, 151)) -> Path:
    """Export an (untrained) module's encoders and head to ONNX under ``directory`` (depth frames of
    ``depth_hw``); the export folder."""
    import lightning as L

    from forcevision.cli.export import export_checkpoint

    trainer = L.Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
    )
    trainer.strategy.connect(module)
    ckpt = directory / "model.ckpt"
    trainer.save_checkpoint(ckpt)
    export_checkpoint(
        ckpt,
        directory / "onnx",
        check=False,
        shapes={"rgb": [3, 224, 224], "depth": list(depth_hw), "deformation": [2, *depth_hw]},
    )
    return directory / "onnx"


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
    """
    from forcevision.inference.backends import TorchBackend, onnx_where_asked
    from forcevision.inference.stream import StreamingPredictor
    from forcevision.inference.stream_pipeline import PipelinedStream

    module = _module(model).to(device)
    backend: Any = TorchBackend(module, precision=precision, channels_last=channels_last)
    arrived: list[float] = []
    done: list[float] = []
    compute: list[float] = []
    forces: list[float] = []
    with tempfile.TemporaryDirectory(prefix="forcevision-bench-stream-") as tmp:
        if onnx_slots:
            from forcevision.cli.export import OnnxBackend

            export = _onnx_export(_module(model), Path(tmp), depth_hw=recording.depth.shape[1:])
            backend = onnx_where_asked(backend, OnnxBackend(export, threads=ort_threads), onnx_slots)
        lookahead = int(backend.lookahead)
        if pipeline is None:
            predictor = StreamingPredictor(backend, intrinsics=recording.intrinsics, rest_depth=rest_depth)
            for i, frame in enumerate(frames):
                start = time.perf_counter()
                out = predictor.push(_decode(frame))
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
                decode=_decode,
                intrinsics=recording.intrinsics,
                rest_depth=rest_depth,
                **dict(pipeline),
            ) as stream:
                for out in stream.run(frames):
                    forces.append(out.force)
                    if out.frame + lookahead >= warmup:
                        arrived.append(out.arrived_s)
                        done.append(out.done_s)
                        compute.append(out.timing.total_ms)
    return {
        **stream_timing(arrived, done, compute),
        "frames": len(done),
        "lookahead_frames": lookahead,
        "precision": dict(backend.precisions) if hasattr(backend, "precisions") else precision,
        "onnx_slots": list(onnx_slots),
        "ort_threads": ort_threads,
        "channels_last": channels_last,
        "pipeline": dict(pipeline) if pipeline is not None else None,
        "forces": forces,
    }


def difference_to(reference: Mapping[str, Any], other: Mapping[str, Any]) -> dict[str, float]:
    """How far a stream's forces are from a reference stream's over the same frames (same weights):
    the largest absolute difference, and it over the reference forces' spread (std over frames)."""
    ref, out = np.asarray(reference["forces"], float), np.asarray(other["forces"], float)
    diff = float(np.abs(ref - out).max()) if len(ref) else float("nan")
    spread = float(ref.std()) if len(ref) > 1 else float("nan")
    return {"max_abs_diff": diff, "relative_to_spread": diff / spread if spread > 0 else float("nan")}


#: streaming configurations timed per composition: (name, torch precision per slot, channels_last,
#: slots in onnxruntime). The first of each is the fp32 reference the others are compared with.
STREAM_CONFIGS: dict[str, list[tuple[str, dict[str, str], bool, tuple[str, ...]]]] = {
    "lite_pointnet_causal": [
        ("torch fp32", {}, True, ()),
        ("onnxruntime fp32", {}, False, ("rgb", "points", "head")),
        ("onnxruntime lite0 + head, torch PointNet bf16", {"points": "bf16"}, False, ("rgb", "head")),
        ("torch, PointNet bf16", {"points": "bf16"}, True, ()),
    ],
    "rpctcn_vgg16": [
        ("torch VGG16 bf16", {"rgb": "bf16"}, True, ()),
        ("torch VGG16 bf16, PointNet bf16", {"rgb": "bf16", "points": "bf16"}, True, ()),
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
            "pipelined: decode, points, PointNet bf16 (1 thread) → onnxruntime lite0 + head (1 thread)",
            "onnxruntime lite0 + head, torch PointNet bf16",
            1,
            {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 1},
        ),
        (
            "pipelined: decode, points, PointNet bf16 (1 thread) → onnxruntime lite0 + head (2 threads)",
            "onnxruntime lite0 + head, torch PointNet bf16",
            2,
            {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 1},
        ),
        (
            "pipelined, 3 stages: decode, points → PointNet bf16 (1 thread) → onnxruntime lite0 + head "
            "(1 thread)",
            "onnxruntime lite0 + head, torch PointNet bf16",
            1,
            {"early_slots": ["points"], "early_thread": True, "prepare_threads": 1, "model_threads": 1},
        ),
        (
            "pipelined: decode, points → PointNet bf16 + onnxruntime lite0 + head (2 threads)",
            "onnxruntime lite0 + head, torch PointNet bf16",
            2,
            {"early_slots": [], "prepare_threads": 1, "model_threads": 2},
        ),
    ],
    "rpctcn_vgg16": [
        (
            "pipelined: decode, points, PointNet (1 thread) → VGG16 bf16 + head (2 threads)",
            "torch VGG16 bf16",
            None,
            {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 2},
        ),
    ],
}


def stream_comparison(
    name: str,
    model: Mapping[str, Any],
    frames: Sequence[Mapping[str, str]],
    recording: Any,
    warmup: int,
    pipelined: bool = True,
    rest_depth: np.ndarray | None = None,
) -> dict[str, Any]:
    """Every configuration of :data:`STREAM_CONFIGS` ``[name]`` and (``pipelined``) of
    :data:`PIPELINE_CONFIGS` ``[name]``, side by side: throughput and latency, each one's force
    difference to the first, and a pipelined one's to the sequential stream it pipelines (same backends:
    0 unless the thread counts change the kernels' sums). ``best`` names the highest throughput at the
    median, ``best_sequential`` the best without a pipeline; the latency is ``best``'s."""
    sequential = {entry[0]: entry for entry in STREAM_CONFIGS[name]}
    plan: list[tuple[str, str | None, int | None, Mapping[str, Any] | None]] = [
        (label, None, None, None) for label in sequential
    ]  # (label, the sequential stream it pipelines, onnxruntime threads, PipelinedStream keywords)
    for label, base, ort_threads, pipeline in PIPELINE_CONFIGS.get(name, []) if pipelined else []:
        if base not in sequential:
            raise ValueError(
                f"PIPELINE_CONFIGS['{name}']: '{label}' pipelines '{base}', which is not one of "
                f"STREAM_CONFIGS['{name}'] ({sorted(sequential)})"
            )
        plan.append((label, base, ort_threads, pipeline))
    runs: dict[str, dict[str, Any]] = {}
    for label, base, ort_threads, pipeline in plan:
        _, precision, channels_last, onnx_slots = sequential[base or label]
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
        "best": best,
        "fps_p50": runs[best]["fps_p50"],
        "fps_p99": runs[best]["fps_p99"],
        "latency_ms_p50": runs[best]["latency_ms_p50"],
        "latency_ms_p99": runs[best]["latency_ms_p99"],
        "latency_fps_p50": runs[best]["latency_fps_p50"],
        "best_sequential": best_sequential,
        "sequential_fps_p50": runs[best_sequential]["fps_p50"],
    }


def extract_speedup(
    frames: Sequence[Mapping[str, str]], recording: Any, window: int = 15
) -> dict[str, float]:
    """Encode once per frame then run the head on every window, against the reference code's way of
    encoding each window's frames anew (each frame ``window`` times); same composition, same outputs."""
    from forcevision.inference.backends import TorchBackend, frame_to_inputs

    model = {**LITE_POINTNET_CAUSAL, "temporal": {"name": "tcn", "window": window}}
    backend = TorchBackend(_module(model))
    points = backend.points
    decoded = [_decode(f) for f in frames]
    keys = set(backend.slots.values())

    def inputs(i: int) -> dict[str, torch.Tensor]:
        return frame_to_inputs(decoded[i], points, None, keys, intrinsics=recording.intrinsics)

    per_frame_inputs = [inputs(i) for i in range(len(decoded))]

    def stack(idx: Sequence[int]) -> dict[str, torch.Tensor]:
        return {
            slot: backend.encode(slot, torch.cat([per_frame_inputs[i][key] for i in idx]))
            for slot, key in backend.slots.items()
        }

    n_windows = len(decoded) - window + 1

    def once_per_frame() -> torch.Tensor:
        feats = {}
        for start in range(0, len(decoded), 8):
            part = stack(range(start, min(start + 8, len(decoded))))
            for slot, f in part.items():
                feats.setdefault(slot, []).append(f)
        seq = {slot: torch.cat(f)[None] for slot, f in feats.items()}
        return backend.sequence(seq)

    def once_per_window() -> torch.Tensor:
        out = []
        for start in range(n_windows):
            feats = stack(range(start, start + window))
            out.append(backend.head({slot: f[None] for slot, f in feats.items()}))
        return torch.cat(out)

    fast = once_per_frame()
    t_frame = _median_ms(once_per_frame, 1, warmup=0)
    slow = once_per_window()
    t_window = _median_ms(once_per_window, 1, warmup=0)
    return {
        "speedup": t_window / t_frame,
        "once_per_frame_s": t_frame / 1e3,
        "once_per_window_s": t_window / 1e3,
        "max_abs_diff_n": float((fast - slow).abs().max()),
        "frames": len(decoded),
        "windows": n_windows,
    }


def sequence_head_speed(frames: int = 1000, in_dim: int = 1792, repeats: int = 5) -> dict[str, float]:
    """The TCN's fully convolutional ``forward_sequence`` against its per-window forward on one sequence."""
    from forcevision.registry import TEMPORAL_HEADS

    torch.manual_seed(0)
    tcn = TEMPORAL_HEADS.build({"name": "tcn"}, config_key="bench.head", in_dim=in_dim).eval()
    x = torch.randn(1, frames, in_dim)
    with torch.inference_mode():
        sequence, windows = tcn.forward_sequence(x), tcn.forward_clip(x)
        sequence_ms = _median_ms(lambda: tcn.forward_sequence(x), repeats)
        windows_ms = _median_ms(lambda: tcn.forward_clip(x), repeats)
    return {
        "speedup": windows_ms / sequence_ms,
        "max_abs_diff": float((sequence - windows).abs().max()),
        "sequence_ms": sequence_ms,
        "windows_ms": windows_ms,
        "frames": frames,
        "in_dim": in_dim,
    }


def onnx_agreement(model: Mapping[str, Any], runs: int = 20) -> dict[str, Any]:
    """Export ``model`` to ONNX and read the export's own check: largest difference, ORT/torch latency."""
    import lightning as L

    from forcevision.cli.export import export_checkpoint

    with tempfile.TemporaryDirectory(prefix="forcevision-bench-onnx-") as tmp:
        module = _module(model)
        trainer = L.Trainer(
            logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
        )
        trainer.strategy.connect(module)
        ckpt = Path(tmp) / "model.ckpt"
        trainer.save_checkpoint(ckpt)
        shapes = {"rgb": [3, 224, 224], "depth": [151, 151]}
        manifest = export_checkpoint(
            ckpt, Path(tmp) / "onnx", runs=runs, shapes=shapes, log=lambda _msg: None
        )
    graphs = {f"encoder {slot}": info for slot, info in manifest["slots"].items()} | {
        "head": manifest["head"]
    }
    keys = ("onnx_max_abs_diff", "torch_latency_ms", "ort_latency_ms", "ort_vs_torch_latency_ratio")
    per_graph = {name: {k: info[k] for k in keys} for name, info in graphs.items()}
    return {
        "onnx_max_abs_diff": max(g["onnx_max_abs_diff"] for g in per_graph.values()),
        "graphs": per_graph,
        "threads": manifest["check"]["threads"],
    }


def _table(rows: Sequence[tuple[str, str, str]]) -> str:
    lines = ["| measure | value | target |", "| --- | --- | --- |"]
    return "\n".join(lines + [f"| {a} | {b} | {c} |" for a, b, c in rows])


def tables(result: Mapping[str, Any]) -> str:
    """The markdown tables of a bench result (what goes between the markers in docs)."""
    r = result
    rows = [
        (
            "`extract_speedup` (once per frame vs once per window, lite0 + PointNet, TCN 15)",
            f"{r['extract']['speedup']:.1f}× ({r['extract']['frames']} frames)",
            "≥ 10×",
        ),
        ("`sequence_head_speedup` (TCN, 1000 frames)", f"{r['sequence_head_speedup']:.1f}×", "≥ 5×"),
        ("`sequence_head_max_abs_diff`", f"{r['sequence_head_max_abs_diff']:.1e}", "≤ 1e-5"),
        (
            f"`stream_fps_lite_pointnet_causal` p50 / p99 ({r['streams']['lite_pointnet_causal']['best']})",
            f"{r['stream_fps_lite_pointnet_causal']:.1f} / {r['streams']['lite_pointnet_causal']['fps_p99']:.1f} fps",
            "≥ 60 fps p50",
        ),
        (
            "`stream_latency_ms_lite_pointnet_causal` p50 / p99 (arrival → force, same configuration)",
            f"{r['streams']['lite_pointnet_causal']['latency_ms_p50']:.1f} / "
            f"{r['streams']['lite_pointnet_causal']['latency_ms_p99']:.1f} ms",
            "stated",
        ),
        (
            f"`stream_fps_rpctcn_vgg16` p50 / p99 ({r['streams']['rpctcn_vgg16']['best']}, channels_last)",
            f"{r['stream_fps_rpctcn_vgg16']:.1f} / {r['streams']['rpctcn_vgg16']['fps_p99']:.1f} fps",
            "≥ 15 fps p50",
        ),
        (
            "`stream_latency_ms_rpctcn_vgg16` p50 / p99 (arrival → force, same configuration)",
            f"{r['streams']['rpctcn_vgg16']['latency_ms_p50']:.1f} / "
            f"{r['streams']['rpctcn_vgg16']['latency_ms_p99']:.1f} ms",
            "stated",
        ),
        (
            "`vgg16_fraction_of_matmul_peak` (VGG16 bf16 GFLOP/s ÷ bf16 matmul GFLOP/s)",
            f"{r['vgg16_fraction_of_matmul_peak']:.2f} ({r['vgg16']['bf16_gflops']:.0f} / "
            f"{r['matmul_bf16_gflops']:.0f} GFLOP/s)",
            "≥ 0.40 (within 2.5×)",
        ),
        (
            "VGG16 bf16 vs fp32 features (relative L2 difference)",
            f"{r['vgg16']['bf16_relative_feature_difference']:.4f}",
            "stated",
        ),
        ("`onnx_max_abs_diff`", f"{r['onnx_max_abs_diff']:.1e}", "≤ 1e-4"),
    ]
    rows += [
        (
            f"ONNX Runtime ÷ torch latency, {name} (batch 1)",
            f"{g['ort_vs_torch_latency_ratio']:.2f}",
            "stated",
        )
        for name, g in r["onnx"]["graphs"].items()
    ]
    return _table(rows) + "\n\n" + stream_table(r["streams"])


def stream_table(streams: Mapping[str, Any]) -> str:
    """Every streaming configuration: throughput fps p50 / p99 (1000 / the interval between successive
    outputs), latency p50 / p99 (a frame's arrival to its force), and its force difference to the
    composition's first (fp32) configuration, as the largest |Δ| over the first's spread of forces."""
    lines = [
        "| composition | configuration | fps p50 | fps p99 | latency ms p50 | latency ms p99 | "
        "max \\|Δforce\\| ÷ spread vs first |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, stream in streams.items():
        for label, run in stream["configs"].items():
            diff = run["difference_to_first"]["relative_to_spread"]
            lines.append(
                f"| {name} | {label} | {run['fps_p50']:.1f} | {run['fps_p99']:.1f} | "
                f"{run['latency_ms_p50']:.1f} | {run['latency_ms_p99']:.1f} | "
                f"{'—' if label == next(iter(stream['configs'])) else f'{diff:.1e}'} |"
            )
    return "\n".join(lines)


def _write_docs(path: Path, text: str) -> None:
    """Replace the text between the bench markers of ``path`` (append a marked section when missing)."""
    old = path.read_text() if path.is_file() else ""
    block = f"{START}\n{text}\n{END}"
    if START in old and END in old:
        new = old[: old.index(START)] + block + old[old.index(END) + len(END) :]
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    atomic_write_text(path, new)


def run(cfg: DictConfig) -> int:
    """Hydra task: every measurement, then bench.json (and the docs tables)."""
    from forcevision.utils.runtime import keep_freed_memory

    keep_freed_memory()  # as training does: PointNet's 8 MB activations re-mapped per call cost 2× here
    threads = cfg.get("threads")
    if threads:
        torch.set_num_threads(int(threads))
    quick = bool(cfg.quick)
    source = Path(cfg.source) if cfg.get("source") else None
    n = 40 if quick else int(cfg.frames)
    frames, rec = _sample_frames(source, n)
    result: dict[str, Any] = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "torch": torch.__version__,
            "threads": torch.get_num_threads(),
            "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        },
        "source": str(source) if source is not None and source.is_dir() else "synthetic",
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
    pipelined = bool(cfg.get("pipelined", True))
    from forcevision.data.deformation import estimate_rest_depth

    result["streams"] = {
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
    if torch.cuda.is_available():  # the same streams on the GPU (batch 1, synchronised per frame)
        result["streams_gpu"] = {
            "lite_pointnet_causal": stream_rate(
                LITE_POINTNET_CAUSAL, frames, rec, warmup=warmup, device="cuda"
            ),
            "rpctcn_vgg16": stream_rate(
                RPCTCN_VGG16, frames, rec, precision={"rgb": "bf16"}, warmup=warmup, device="cuda"
            ),
        }
        for stream in result["streams_gpu"].values():
            stream.pop("forces")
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
    out = Path(cfg.out)
    atomic_write_text(out, json.dumps(json_safe(result), indent=2) + "\n")
    text = tables(result)
    print(text)
    print(f"bench.json: {out}")
    if cfg.get("docs"):
        _write_docs(Path(cfg.docs), text)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry (Hydra app on ``conf/bench.yaml``)."""
    from forcevision.config.app import run_app

    return run_app("bench", run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
