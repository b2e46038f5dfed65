"""Encoder slots compiled by inductor, in fp32 or as static int8: the fast slots whose every kernel obeys the CPU limits.

``compiled_encoder`` runs an encoder through ``torch.compile`` (inductor, weights frozen: convolutions
prepacked for oneDNN, BatchNorm folded, elementwise ops fused into C++ loops); ``torch_int8_encoder``
quantises it statically first (PT2E with torchao's ``X86InductorQuantizer``: per-channel int8 weights,
uint8 activations whose ranges come from calibration inputs), so its convolutions and linears are oneDNN's
int8 kernels. Why beside onnxruntime's int8 (``forcevision.inference.int8``): oneDNN and inductor's
generated code take their instruction set from ``ONEDNN_MAX_CPU_ISA`` and ``ATEN_CPU_CAPABILITY``, so on a
machine whose kernels are limited to AVX2 (``make test-avx2``, the bench's AVX2 section) these slots compute
as an AVX2 CPU does, where onnxruntime's MLAS reads the CPU's own flags. PointNet is quantised in its
:meth:`~forcevision.models.encoders.pointnet.PointNetEncoder.linear_form` (1×1 convs as ``nn.Linear``).

Either runner has the encoder's call contract (``[N, ...]`` model input → ``[N, D]`` float32 features) and
plugs into a backend with :func:`~forcevision.inference.int8_slots.with_int8`'s slot routing.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import torch
from torch import Tensor, nn

__all__ = [
    "ENGINES",
    "INDUCTOR",
    "INT8_INDUCTOR",
    "TorchSlotRunner",
    "compiled_encoder",
    "quantisable_form",
    "split_engines",
    "torch_int8_encoder",
    "torch_slot_runners",
]

#: a slot's ``precision`` value for its encoder compiled by inductor, fp32
INDUCTOR = "inductor"
#: a slot's ``precision`` value for static int8 in torch (PT2E), compiled by inductor
INT8_INDUCTOR = "int8-inductor"
#: the per-slot precision values these runners serve
ENGINES = (INDUCTOR, INT8_INDUCTOR)


def split_engines(precision: Any) -> tuple[Any, dict[str, str]]:
    """``(precision for the rest, {slot: engine})``: a per-slot precision's :data:`ENGINES` slots taken out
    (run ``"32"`` in torch, their runner replaces them); a string precision has none."""
    if not isinstance(precision, Mapping):
        return precision, {}
    engines = {str(s): str(v) for s, v in precision.items() if str(v) in ENGINES}
    return {s: ("32" if s in engines else v) for s, v in precision.items()}, engines


def quantisable_form(encoder: nn.Module) -> nn.Module:
    """The module int8 quantisation traces: PointNet's linear form (its 1×1 convs as ``nn.Linear``, which the
    quantiser annotates), else the encoder itself, in eval mode."""
    linear_form = getattr(encoder, "linear_form", None)
    return (linear_form() if callable(linear_form) else encoder).eval()


class TorchSlotRunner:
    """An encoder slot's compiled module as a callable: inputs → float32 features, under ``inference_mode``
    with inductor's weight freezing on (compilation happens on the first call of each input shape, so a
    runner is warmed up before it is timed). ``info``: how it was made (``precision``, ``prepare_s``,
    and for int8 the calibration's size and relative feature difference)."""

    def __init__(self, compiled: Callable[[Tensor], Tensor], info: dict[str, Any]) -> None:
        self.compiled = compiled
        self.info = info

    def __call__(self, x: Tensor) -> Tensor:
        import torch._inductor.config as inductor_config

        with torch.inference_mode(), inductor_config.patch(freezing=True):
            return self.compiled(x).float()


def compiled_encoder(encoder: nn.Module) -> TorchSlotRunner:
    """``encoder`` (eval mode) compiled by inductor with frozen weights, in fp32."""
    return TorchSlotRunner(torch.compile(encoder.eval()), {"precision": "32", "engine": "inductor"})


def torch_int8_encoder(encoder: nn.Module, calibration: Tensor, batch: int | None = 1) -> TorchSlotRunner:
    """``encoder`` as static int8 in torch: exported (:func:`quantisable_form`) for inputs of ``batch``
    (None: any batch, which inductor compiles to slower loops: VGG16 took 2–2.5× the time per frame here),
    quantised by PT2E (``X86InductorQuantizer``'s default: per-channel symmetric int8 weights, per-tensor
    uint8 activations) with activation ranges observed on ``calibration`` (``[N, ...]`` model inputs, in
    chunks of ``batch``; a last partial chunk is left out), compiled by inductor. ``info`` has the
    calibration's relative feature difference to the fp32 encoder (median over its inputs, measured on the
    compiled int8 module)."""
    from torchao.quantization.pt2e.quantize_pt2e import convert_pt2e, prepare_pt2e
    from torchao.quantization.pt2e.quantizer import x86_inductor_quantizer as x86

    from forcevision.inference.int8 import relative_difference

    step = 2 if batch is None else int(batch)  # a dynamic batch is exported at 2: 1 would be a constant
    if step < 1 or calibration.ndim < 2 or len(calibration) < step:
        raise ValueError(
            f"torch int8: give at least {max(step, 1)} calibration inputs [N, ...] (batch={batch}), got shape "
            f"{tuple(calibration.shape)}"
        )
    started = time.perf_counter()
    module = quantisable_form(encoder)
    chunks = [c for c in calibration.split(step) if len(c) == step or batch is None]
    dims = None if batch is not None else ({0: torch.export.Dim("batch", min=1, max=4096)},)
    exported = torch.export.export(module, (chunks[0],), dynamic_shapes=dims).module()
    quantizer = x86.X86InductorQuantizer()
    quantizer.set_global(x86.get_default_x86_inductor_quantization_config())
    prepared = prepare_pt2e(exported, quantizer)
    with torch.no_grad():
        for chunk in chunks:
            prepared(chunk)
    runner = TorchSlotRunner(
        torch.compile(convert_pt2e(prepared)), {"precision": "int8", "engine": "inductor"}
    )
    with torch.no_grad():
        reference = torch.cat([encoder.eval()(chunk) for chunk in chunks])
    features = torch.cat([runner(chunk) for chunk in chunks])
    runner.info.update(
        batch=batch,
        calibration_inputs=sum(len(c) for c in chunks),
        calibration_relative_difference=round(relative_difference(features.numpy(), reference.numpy()), 6),
        prepare_s=round(time.perf_counter() - started, 1),
    )
    return runner


def torch_slot_runners(
    encoders: Mapping[str, nn.Module], engines: Mapping[str, str], calibration: Callable[[str], Tensor]
) -> dict[str, TorchSlotRunner]:
    """A runner per slot of ``engines`` (slot → :data:`INDUCTOR` | :data:`INT8_INDUCTOR`), batch 1 as a
    stream pushes frames: ``calibration(slot)`` gives its ``[N, ...]`` model inputs (int8: the activation
    ranges; fp32: one warm-up call, so no streamed frame compiles). ``info["prepare_s"]``: building and
    compiling it."""
    runners: dict[str, TorchSlotRunner] = {}
    for slot, engine in engines.items():
        if slot not in encoders:
            raise ValueError(f"precision.{slot}: no encoder slot {slot!r}; slots: {sorted(encoders)}")
        if engine not in ENGINES:
            raise ValueError(
                f"precision.{slot}: {engine!r} is not a torch engine; valid: {', '.join(ENGINES)}"
            )
        started = time.perf_counter()
        inputs = calibration(slot)
        if engine == INT8_INDUCTOR:
            runner = torch_int8_encoder(encoders[slot], inputs, batch=1)
        else:
            runner = compiled_encoder(encoders[slot])
            runner(inputs[:1])
        runner.info["prepare_s"] = round(time.perf_counter() - started, 1)
        runners[slot] = runner
    return runners
