"""A bench result as markdown tables, and those tables written between the bench markers of a docs file."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from forcevision.utils.outputs import atomic_write_text

__all__ = ["END", "START", "stream_table", "tables", "write_docs"]

START, END = "<!-- bench:start -->", "<!-- bench:end -->"


def _table(rows: Sequence[tuple[str, str, str]]) -> str:
    """Rows of (measure, value, target) as a markdown table."""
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


def write_docs(path: Path, text: str) -> None:
    """Replace the text between the bench markers of ``path`` (append a marked section when missing)."""
    old = path.read_text() if path.is_file() else ""
    block = f"{START}\n{text}\n{END}"
    if START in old and END in old:
        new = old[: old.index(START)] + block + old[old.index(END) + len(END) :]
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    atomic_write_text(path, new)
