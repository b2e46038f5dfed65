"""Running an ONNX export: its manifest, onnxruntime sessions, and :class:`OnnxBackend`.

:class:`OnnxBackend` runs the graphs that ``python -m forcevision export`` wrote with the same methods as the
streaming predictor's torch backend (:class:`~forcevision.inference.backends.TorchBackend`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "MANIFEST",
    "MANIFEST_VERSION",
    "OnnxBackend",
    "import_onnxruntime",
    "ort_session",
    "read_manifest",
]

MANIFEST = "manifest.json"
MANIFEST_VERSION = 1


# -- optional dependencies -----------------------------------------------------------------------
def import_onnxruntime() -> Any:
    """The onnxruntime module, or an ImportError that says how to install it."""
    try:
        import onnxruntime
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "forcevision export needs onnx and onnxruntime: pip install onnx onnxruntime "
            "(or the package's 'onnx' extra)"
        ) from exc
    onnxruntime.set_default_logger_severity(3)
    return onnxruntime


def ort_session(
    path: str | os.PathLike[str],
    threads: int | None = None,
    providers: Sequence[str] | None = None,
    spinning: bool = True,
) -> Any:
    """An onnxruntime session on ``path`` with ``threads`` intra-op threads (default: torch's count).

    ``spinning=False`` stops its threads busy-waiting between runs: needed where other sessions or torch
    run work on the same cores right after, whose threads the spinning would otherwise starve.
    """
    ort = import_onnxruntime()
    options = ort.SessionOptions()
    options.intra_op_num_threads = int(threads or torch.get_num_threads())
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    if not spinning:
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(
        str(path), sess_options=options, providers=list(providers or ["CPUExecutionProvider"])
    )


# -- running an export ---------------------------------------------------------------------------
def read_manifest(export_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest of an export folder; a clear error when it is missing or of another version."""
    path = Path(export_dir) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no {MANIFEST}; export with python -m forcevision export first")
    manifest = json.loads(path.read_text())
    if manifest.get("manifest_version") != MANIFEST_VERSION:
        raise ValueError(
            f"{path}: manifest_version {manifest.get('manifest_version')!r}, expected {MANIFEST_VERSION}; "
            "export the checkpoint again"
        )
    return manifest


def _fixed_dims(shape: Sequence[Any]) -> list[int | None]:
    """The dims after the first of a manifest shape, ``None`` where any size is accepted."""
    return [d if isinstance(d, int) else None for d in shape[1:]]


class OnnxBackend:
    """Runs an export in onnxruntime: ``encode(slot, frames)``, ``head(features)``; torch tensors in and out.

    The same methods as the streaming predictor's torch backend: ``slots`` (slot → modality),
    ``lookbehind``, ``lookahead``. ``threads``: intra-op threads per session (default torch's count);
    ``providers``: onnxruntime execution providers (default CPU); ``spinning``: as :func:`ort_session`,
    off by default: the encoder and head sessions run one after another, each with its own thread pool,
    and a pool that spins after its run starves the next session (and torch, in a
    :class:`~forcevision.inference.backends.SlotBackends`).
    """

    def __init__(
        self,
        export_dir: str | os.PathLike[str],
        threads: int | None = None,
        providers: Sequence[str] | None = None,
        spinning: bool = False,
    ) -> None:
        self.export_dir = Path(export_dir)
        self.manifest = read_manifest(self.export_dir)
        self.slots: dict[str, str] = {s: str(i["modality"]) for s, i in self.manifest["slots"].items()}
        self.lookbehind: int = int(self.manifest["lookbehind"])
        self.lookahead: int = int(self.manifest["lookahead"])
        self.receptive_field: int = int(self.manifest["receptive_field"])
        self._encoders = {
            s: ort_session(self.export_dir / i["file"], threads, providers, spinning)
            for s, i in self.manifest["slots"].items()
        }
        self._head = ort_session(
            self.export_dir / self.manifest["head"]["file"], threads, providers, spinning
        )

    def encode(self, slot: str, x: Tensor) -> Tensor:
        """``[N, ...]`` model input of ``slot`` (as the data delivers it) → raw features ``[N, D]``."""
        if slot not in self._encoders:
            raise KeyError(f"OnnxBackend: unknown encoder slot '{slot}'; this export has {list(self.slots)}")
        info = self.manifest["slots"][slot]
        spec = info["input"]
        dims = _fixed_dims(spec["shape"])
        if x.ndim != len(dims) + 1 or any(
            d is not None and d != s for d, s in zip(dims, x.shape[1:], strict=True)
        ):
            want = ", ".join(map(str, spec["shape"][1:]))
            raise ValueError(
                f"OnnxBackend.encode: slot '{slot}' expects {spec['name']} [N, {want}], got shape "
                f"{tuple(x.shape)}; export again with shapes.{info['modality']}=[...] for other frames"
            )
        if x.shape[0] == 0:
            return torch.zeros(0, int(info["output"]["shape"][1]), device=x.device)
        array = _as_numpy(x, spec["dtype"], f"slot '{slot}' ({spec['name']})")
        (out,) = self._encoders[slot].run(None, {spec["name"]: array})
        return torch.from_numpy(out).to(x.device)

    def head(self, features: Mapping[str, Tensor]) -> Tensor:
        """Raw features ``{slot: [B, W, D]}`` → force ``[B]`` in N (standardised, fused, de-normalised)."""
        inputs = self.manifest["head"]["inputs"]
        missing = [s for s in inputs if s not in features]
        if missing:
            raise KeyError(f"OnnxBackend.head: missing slot(s) {missing}; expected {list(inputs)}")
        feeds, device, batch = {}, None, None
        for slot, spec in inputs.items():
            x = features[slot]
            want = spec["shape"][1:]
            if x.ndim != 3 or list(x.shape[1:]) != want or (batch is not None and x.shape[0] != batch):
                raise ValueError(
                    f"OnnxBackend.head: slot '{slot}' expects [B, {want[0]}, {want[1]}] (B as the other "
                    f"slots), got shape {tuple(x.shape)}"
                )
            batch, device = x.shape[0], device or x.device
            feeds[spec["name"]] = _as_numpy(x, "float32", f"head input '{slot}'")
        if batch == 0:
            return torch.zeros(0, device=device)
        (out,) = self._head.run(None, feeds)
        return torch.from_numpy(out).to(device)


def _as_numpy(x: Tensor, dtype: str, what: str) -> np.ndarray:
    """``x`` as a contiguous numpy array of ``dtype``; floats are cast, anything else must match."""
    x = x.detach().cpu()
    want = getattr(torch, dtype)
    if x.dtype != want:
        if not (x.is_floating_point() and want.is_floating_point):
            raise ValueError(
                f"OnnxBackend: {what} must be {dtype} (as the data layer delivers it), got {x.dtype}"
            )
        x = x.to(want)
    return np.ascontiguousarray(x.numpy())
