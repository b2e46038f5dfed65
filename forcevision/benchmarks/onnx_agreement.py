"""The ONNX export of an untrained composition: its agreement with torch and the ORT ÷ torch latency ratio."""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from forcevision.benchmarks.inputs import untrained_module

__all__ = ["export_untrained", "onnx_agreement", "save_checkpoint"]


def save_checkpoint(module: Any, path: Path) -> Path:
    """``module`` saved as a Lightning checkpoint at ``path`` (what the exporter reads); the path."""
    import lightning as L

    trainer = L.Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
    )
    trainer.strategy.connect(module)
    trainer.save_checkpoint(path)
    return path


def export_untrained(module: Any, directory: Path, depth_hw: Sequence[int] = (151, 151)) -> Path:
    """Export an (untrained) module's encoders and head to ONNX under ``directory`` (depth frames of
    ``depth_hw``), without the export's own check; the export folder."""
    from forcevision.inference.export import export_checkpoint

    export_checkpoint(
        save_checkpoint(module, directory / "model.ckpt"),
        directory / "onnx",
        check=False,
        shapes={"rgb": [3, 224, 224], "depth": list(depth_hw), "deformation": [2, *depth_hw]},
    )
    return directory / "onnx"


def onnx_agreement(model: Mapping[str, Any], runs: int = 20) -> dict[str, Any]:
    """Export ``model`` to ONNX and read the export's own check: largest difference, ORT/torch latency."""
    from forcevision.inference.export import export_checkpoint

    with tempfile.TemporaryDirectory(prefix="forcevision-bench-onnx-") as tmp:
        ckpt = save_checkpoint(untrained_module(model), Path(tmp) / "model.ckpt")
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
