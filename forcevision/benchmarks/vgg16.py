"""VGG16's feature extraction rate, fp32 against ``auto`` (bf16 weights + channels_last where native) or int8, and its flops."""

from __future__ import annotations

from typing import Any

import torch

from forcevision.benchmarks.inputs import RPCTCN_VGG16, untrained_module
from forcevision.benchmarks.machine import Timing, budgeted_ms
from forcevision.benchmarks.matmul import synchronised

__all__ = ["count_flops", "vgg16_extraction"]


def count_flops(encoder: torch.nn.Module, x: torch.Tensor) -> float:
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


def _rate(
    backend: Any, x: torch.Tensor, repeats: int, budget_s: float | None, device: str
) -> tuple[float, Timing]:
    """ms per frame of ``backend``'s rgb encoder on ``x`` (budgeted median) and the timing."""
    timing = budgeted_ms(synchronised(lambda: backend.encode("rgb", x), device), repeats, budget_s)
    return timing.ms / len(x), timing


def _fast_backend(used: str, device: str, x: torch.Tensor, calibration: Any, cache_dir: Any) -> Any:
    """The backend of the non-fp32 run: torch bf16 (channels_last), or the rgb slot as an int8 graph
    calibrated on ``calibration`` (None: the timed frames ``x``), CPU only."""
    from forcevision.inference.backends import TorchBackend

    module = untrained_module(RPCTCN_VGG16).to(device)
    if used != "int8":
        return TorchBackend(module, precision={"rgb": used}, channels_last=True)
    if not str(device).startswith("cpu"):
        raise ValueError(f"precision int8: onnxruntime runs the int8 graph on the CPU, not {device!r}")
    from forcevision.inference.int8 import quantize_image_encoder
    from forcevision.inference.int8_slots import with_int8

    frames = x if calibration is None else calibration
    runner = quantize_image_encoder(module.estimator.encoders["rgb"], frames, cache_dir)
    return with_int8(TorchBackend(module), {"rgb": runner})


def vgg16_extraction(
    batch: int = 8,
    repeats: int = 3,
    size: int = 224,
    precision: str = "auto",
    budget_s: float | None = None,
    device: str = "cpu",
    calibration: torch.Tensor | None = None,
    int8_cache_dir: Any = None,
) -> dict[str, Any]:
    """VGG16 (to ReLU(fc6)) feature extraction at ``batch``: fp32, and at ``precision`` (``auto``: bf16 where
    ``device`` runs it natively) with channels_last, when that is not fp32 (emulated bf16 is not timed).
    ``int8``: the encoder as an int8 onnxruntime graph (CPU) calibrated on ``calibration`` (uint8 frames
    of ``size``; None: the timed random frames, which gives a rate but not a representative accuracy),
    kept in ``int8_cache_dir``; read its rate against the int8 GEMM rate (``rate_key("int8")``).

    Returns ms per frame and GFLOP/s at both (``fp32_*``; ``ms_per_frame``, ``gflops`` at ``precision``, the
    resolved name), GFLOP per frame, the relative feature difference to fp32, and each timing's runs.
    """
    from forcevision.inference.backends import TorchBackend
    from forcevision.utils.precision import resolve_precision

    used = resolve_precision(precision, device, key="bench.vgg16.precision")
    x = torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8)
    fp32 = TorchBackend(untrained_module(RPCTCN_VGG16).to(device))
    flops = count_flops(fp32.estimator.encoders["rgb"], x[:1].to(device))
    ref = fp32.encode("rgb", x)
    fp32_ms, fp32_timing = _rate(fp32, x, repeats, budget_s, device)
    out: dict[str, Any] = {
        "gflop_per_frame": flops / 1e9,
        "fp32_ms_per_frame": fp32_ms,
        "fp32_gflops": flops / (fp32_ms * 1e-3) / 1e9,
        "precision": used,
        "ms_per_frame": fp32_ms,
        "gflops": flops / (fp32_ms * 1e-3) / 1e9,
        "relative_feature_difference": 0.0,
        "batch": batch,
        "device": device,
        "runs": {"32": fp32_timing.record()},
    }
    if used != "32":
        del fp32
        fast = _fast_backend(used, device, x, calibration, int8_cache_dir)
        feats = fast.encode("rgb", x)
        ms, timing = _rate(fast, x, repeats, budget_s, device)
        out.update(
            ms_per_frame=ms,
            gflops=flops / (ms * 1e-3) / 1e9,
            relative_feature_difference=float((feats - ref).norm() / ref.norm()),
        )
        out["runs"][used] = timing.record()
    return out
