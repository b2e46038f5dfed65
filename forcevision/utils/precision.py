"""Which precision a part runs at: the canonical names, and ``auto`` resolved to what the device runs natively.

Precision is part of a feature (the cache key, the checkpoint and evaluation record it), so ``auto`` is
resolved once, where a part is built, and only the resolved name is ever stored: ``"bf16"`` where the
device computes bf16 in hardware (a CPU with AMX or AVX-512-bf16 that torch dispatches to, see
:func:`forcevision.utils.cpu.native_bf16`; a GPU with ``torch.cuda.is_bf16_supported()``), else ``"32"``.
"""

from __future__ import annotations

import torch

from forcevision.utils.cpu import cpu_auto_precision

__all__ = [
    "AUTO",
    "CHOICES",
    "PASS_THROUGH",
    "PRECISIONS",
    "auto_precision",
    "canonical_precision",
    "resolve_precision",
    "torch_precision",
]

#: the precisions a torch encoder runs at, canonical names
PRECISIONS = ("32", "bf16")
#: names :func:`resolve_precision` hands back as given, for a caller that runs them (e.g. int8 quantisation)
PASS_THROUGH = ("int8",)
AUTO = "auto"
#: every value a precision key accepts
CHOICES = (AUTO, *PRECISIONS, *PASS_THROUGH)

_ALIASES = {
    "32": "32",
    "32-true": "32",
    "fp32": "32",
    "float32": "32",
    "bf16": "bf16",
    "bf16-mixed": "bf16",
    "bfloat16": "bf16",
}


def canonical_precision(precision: object, key: str = "extract.precision") -> str:
    """``32 | "32" | "32-true" | fp32`` → ``"32"``; ``bf16 | bf16-mixed`` → ``"bf16"``; else an error naming ``key``.

    Precision is part of a feature: the cache key, the checkpoint and evaluation all use this form.
    """
    text = str(precision).strip().lower()
    if text in _ALIASES:
        return _ALIASES[text]
    raise ValueError(f"{key}: unknown precision {precision!r}; valid: {', '.join(PRECISIONS)}")


def _device_type(device: str | torch.device) -> str:
    """``"cuda"`` for a CUDA device (``auto`` where one is available), else the device's type."""
    text = str(device.type if isinstance(device, torch.device) else device).strip().lower()
    if text == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return text.partition(":")[0]


def auto_precision(device: str | torch.device = "cpu") -> str:
    """What ``auto`` is on ``device``: ``"bf16"`` where it computes bf16 natively, else ``"32"``."""
    kind = _device_type(device)
    if kind == "cuda":
        return "bf16" if torch.cuda.is_available() and torch.cuda.is_bf16_supported() else "32"
    if kind == "cpu":
        return cpu_auto_precision()
    return "32"  # mps, xpu, …: fp32 is always right; bf16 there is a choice to measure


def resolve_precision(value: object, device: str | torch.device = "cpu", key: str = "precision") -> str:
    """``auto`` → :func:`auto_precision` of ``device``; ``32``/``bf16`` aliases → canonical; a
    :data:`PASS_THROUGH` name (``int8``) as given, for the caller to run or refuse; else an error
    naming the config ``key`` and the valid values."""
    text = str(value).strip().lower()
    if text == AUTO:
        return auto_precision(device)
    if text in PASS_THROUGH:
        return text
    if text in _ALIASES:
        return _ALIASES[text]
    raise ValueError(f"{key}: unknown precision {value!r}; valid: {', '.join(CHOICES)}")


def torch_precision(value: object, device: str | torch.device = "cpu", key: str = "precision") -> str:
    """A torch encoder's precision: ``"32"`` or ``"bf16"`` (``auto`` resolved for ``device``); a
    :data:`PASS_THROUGH` name, which torch autocast does not run, is refused naming ``key``."""
    resolved = resolve_precision(value, device, key)
    if resolved not in PRECISIONS:
        raise ValueError(
            f"{key}: {value!r} is not run by torch autocast here; valid: {AUTO}, {', '.join(PRECISIONS)}"
        )
    return resolved
