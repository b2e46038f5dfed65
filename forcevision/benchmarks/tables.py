"""A bench result as markdown tables, and those tables written into a docs file's section for the CPU kind."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from forcevision.benchmarks.goals import CLASSES, best_by_precision
from forcevision.benchmarks.machine import machine_kind, machine_line
from forcevision.benchmarks.matmul import rate_key
from forcevision.utils.outputs import atomic_write_text

__all__ = [
    "END",
    "START",
    "device_table",
    "docs_section",
    "extraction_table",
    "goals_table",
    "markers",
    "precision_table",
    "stream_table",
    "tables",
    "write_docs",
]

#: the prefixes of a CPU kind's section markers in a docs file (:func:`markers`)
START, END = "<!-- bench:start", "<!-- bench:end"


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
        _peak_row(r),
        _feature_difference_row(r["vgg16"]),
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
    text = _table(rows) + "\n\n" + stream_table(r["streams"])
    if "goals_avx2" in r:
        text += "\n\n" + goals_table(r["goals_avx2"])
        text += "\n\n" + precision_table(r["streams"], bool((r.get("machine") or {}).get("native_bf16")))
    if "extraction_fractions" in r:
        text += "\n\n" + extraction_table(r["extraction_fractions"], r.get("matmul") or {})
    for device in ("cuda",):
        if device in r:
            text += "\n\n" + device_table(r[device])
    return text


def _shown(precision: str) -> str:
    """A canonical precision as a table names it: ``fp32`` or ``bf16``."""
    return "fp32" if precision == "32" else precision


def _feature_difference_row(vgg: Mapping[str, Any]) -> tuple[str, str, str]:
    """How far VGG16's features at the precision it ran at are from fp32's (nothing to say when fp32)."""
    if vgg["precision"] == "32":
        return ("VGG16 features at `auto` vs fp32", "— (auto is fp32 here: bf16 is not native)", "stated")
    used = _shown(vgg["precision"])
    return (
        f"VGG16 {used} vs fp32 features (relative L2 difference)",
        f"{vgg['relative_feature_difference']:.4f}",
        "stated",
    )


def _peak_row(r: Mapping[str, Any]) -> tuple[str, str, str]:
    """VGG16's rate over this CPU's matmul rate at the precision VGG16 ran at, naming the faster matmul."""
    used, fastest = r["vgg16"]["precision"], r["matmul"]["fastest"]
    return (
        f"`vgg16_fraction_of_matmul_peak` (VGG16 {_shown(used)} GFLOP/s ÷ {_shown(used)} matmul GFLOP/s; "
        f"fastest matmul here: {_shown(fastest)}, fp32 {r['matmul']['fp32_gflops']:.0f} / "
        f"bf16 {r['matmul']['bf16_gflops']:.0f} GFLOP/s)",
        f"{r['vgg16_fraction_of_matmul_peak']:.2f} ({r['vgg16']['gflops']:.0f} / "
        f"{r['matmul'][rate_key(used)]:.0f} GFLOP/s)",
        "≥ 0.40 (within 2.5×)",
    )


def device_table(section: Mapping[str, Any]) -> str:
    """The device section of a result (``device=cuda``): matmul rates, VGG16 extraction, streams at batch 1."""
    m = section["matmul"]
    rows = [
        (
            "device",
            f"{section['device']}: {section['name']} (auto → {_shown(section['precision_auto'])})",
            "stated",
        ),
        (
            "matmul fp32 / bf16",
            f"{m['fp32_gflops']:.0f} / {m['bf16_gflops']:.0f} GFLOP/s ({m['n']}²)",
            "stated",
        ),
    ]
    if "vgg16" in section:
        v = section["vgg16"]
        rows.append(
            (
                f"VGG16 extraction, {_shown(v['precision'])}, batch {v['batch']} (÷ its matmul rate)",
                f"{v['ms_per_frame']:.2f} ms/frame, {v['gflops']:.0f} GFLOP/s "
                f"({section['vgg16_fraction_of_matmul_peak']:.2f})",
                "stated",
            )
        )
    rows += [
        (
            f"stream {name} (batch 1, {', '.join(f'{k} {_shown(p)}' for k, p in run['precision'].items())})",
            f"{run['fps_p50']:.1f} / {run['fps_p99']:.1f} fps, latency {run['latency_ms_p50']:.1f} ms",
            "stated",
        )
        for name, run in section["streams"].items()
    ]
    return _table(rows)


def _value(value: Any, key: str) -> str:
    if not isinstance(value, int | float):
        return "—"
    return f"{value:.1f} fps" if key.endswith("_fps") else f"{value:.3f}" if value < 1 else f"{value:.2f}"


def goals_table(goals: Mapping[str, Any]) -> str:
    """``goals_avx2`` of a result: each goal's stable name (its key in ``bench.json``), the value, the goal
    and whether it is met, what computed it (``kernels``) and the best torch-only stream beside it, then
    the int8 accuracy costs (stated, no goal); headed by the machine."""
    lines = [
        f"Issue 29's goals for a 2-core AVX2 CPU (`goals_avx2` in bench.json), measured on {goals['machine']}"
        f"{'' if goals.get('machine_is_avx2_only') else ' (not AVX2-only: met says how this CPU compares)'}:",
        "",
    ]
    limited = goals.get("onnxruntime_limited") is False
    if limited:
        lines += [
            "The kernel limits bind torch, oneDNN, MKL and inductor's code but not onnxruntime, whose MLAS "
            "kernels pick their instruction set from the CPU: each value is the best configuration in torch "
            "alone (kernels *limited*); *onnxruntime, unlimited* is the best with onnxruntime, this CPU's "
            "own and not an AVX2 CPU's.",
            "",
        ]
    other = "onnxruntime, unlimited" if limited else "torch only"
    lines += [
        f"| goal (`goals_avx2.<key>`) | value | goal | met | kernels | {other} | from |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, entry in goals.items():
        if not isinstance(entry, Mapping):
            continue
        goal = entry.get("goal")
        met = entry.get("met")
        alone = entry.get("onnxruntime_unlimited" if limited else "torch_only")
        torch_only = "—" if not alone else f"{_value(alone['value'], key)} ({alone['label']})"
        lines.append(
            f"| `{key}` | {_value(entry.get('value'), key)} | "
            f"{'stated' if goal is None else ('≥ ' + _value(goal, key))} | "
            f"{'—' if met is None else ('met' if met else 'not met')} | {entry.get('kernels', '—')} | "
            f"{torch_only} | {entry.get('from', '')} |"
        )
    return "\n".join(lines)


def precision_table(streams: Mapping[str, Any], bf16_native: bool = True) -> str:
    """Each composition's best throughput (fps p50, sequential or pipelined) per precision class: fp32,
    bf16 (where this CPU runs it natively) and int8 (the image slot), the configuration named."""
    classes = [c for c in CLASSES if c != "bf16" or bf16_native]
    lines = [
        "| composition | " + " | ".join(f"{c} fps p50 (best configuration)" for c in classes) + " |",
        "| --- | " + " | ".join("---" for _ in classes) + " |",
    ]
    for name, stream in streams.items():
        best = best_by_precision(stream)
        cells = [f"{best[c]['fps_p50']:.1f} ({best[c]['label']})" if c in best else "—" for c in classes]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def extraction_table(fractions: Mapping[str, Any], matmul: Mapping[str, Any]) -> str:
    """VGG16's extraction per precision against the matmul (GEMM) rate of that precision on this CPU."""
    lines = [
        "| VGG16 extraction | ms / frame (batch) | G(FL)OP/s | matmul rate of the precision | fraction |",
        "| --- | --- | --- | --- | --- |",
    ]
    for precision, f in fractions.items():
        n = matmul.get("n") if precision != "int8" else (matmul.get("runs") or {}).get("int8", {}).get("n")
        kernel = (
            "int8 GEMM, onnxruntime MatMulInteger" if precision == "int8" else f"{precision} torch matmul"
        )
        lines.append(
            f"| {precision} | {f['ms_per_frame']:.1f} ({f['batch']}) | {f['gflops']:.0f} | "
            f"{f['peak_gflops']:.0f} ({kernel}, {n}²) | {f['fraction']:.2f} |"
        )
    return "\n".join(lines)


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
        lines += [
            f"| {name} | {label} | — | — | — | — | same backends as “{twin}” on this CPU: not timed again |"
            for label, twin in (stream.get("twins") or {}).items()
        ]
    return "\n".join(lines)


def markers(kind: str) -> tuple[str, str]:
    """The start and end markers of the section of one CPU kind (``<model> (<capability>)``)."""
    name = " ".join(kind.replace("--", "-").split())
    return f"{START} {name} -->", f"{END} {name} -->"


def docs_section(text: str, result: Mapping[str, Any]) -> str:
    """The tables of one CPU kind as a docs section: headed by the CPU kind, the machine line, the command,
    the date and the bench's wall time."""
    record = result.get("machine") or {}
    took = result.get("wall_time_s")
    when = ", ".join(
        part
        for part in (
            f"`{result['command']}`" if result.get("command") else "",
            str(result.get("date") or ""),
            f"{took // 60:.0f} m {took % 60:02.0f} s" if isinstance(took, int | float) else "",
        )
        if part
    )
    return f"### {machine_kind(record)}\n{machine_line(record)}\n\n{when}\n\n{text}"


def _line_at(text: str, line: str, start: int = 0) -> int:
    """Where ``line`` first stands on a line of its own in ``text`` from ``start``, -1 if nowhere: a marker
    quoted in a sentence is not a marker."""
    found = re.search(rf"^{re.escape(line)}$", text[start:], flags=re.M)
    return -1 if found is None else start + found.start()


def write_docs(path: Path, text: str, result: Mapping[str, Any]) -> None:
    """Put ``text`` (the tables) into ``path``'s section for ``result``'s CPU kind, between that kind's
    markers (each on a line of its own): replaced where the section exists, else added after the last
    bench section (else at the end); other CPU kinds' sections are left as they are."""
    start, end = markers(machine_kind(result.get("machine") or {}))
    old = path.read_text() if path.is_file() else ""
    block = f"{start}\n{docs_section(text, result)}\n{end}"
    head = _line_at(old, start)
    tail = _line_at(old, end, head) if head >= 0 else -1
    last_end = max(
        (m.end() for m in re.finditer(rf"^{re.escape(END)}[^\n]*-->$", old, flags=re.M)), default=-1
    )
    if tail >= 0:
        new = old[:head] + block + old[tail + len(end) :]
    elif last_end >= 0:
        new = old[:last_end] + "\n\n" + block + old[last_end:]
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    atomic_write_text(path, new)
