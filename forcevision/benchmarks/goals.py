"""Issue 29's goals for a 2-core AVX2 CPU, read off one bench result: each number, its goal, met or not.

A stream configuration's *precision class* is what its slots run at (:func:`precision_class`): ``int8``
when an image slot runs as an int8 graph, else ``bf16`` when any slot runs bf16, else ``fp32`` (torch or
onnxruntime). :func:`best_by_precision` is each class's best throughput (sequential or pipelined) of a
composition, the rows of the stream × precision table; :func:`goals_record` puts the goal numbers under
stable names (:data:`GOALS_AVX2`) in ``bench.json``'s ``goals_avx2``, with the goal and whether it is met
beside each, and the int8 image slot's accuracy cost (its relative feature difference to fp32 on the
bench's held-out frames; the force-MAE cost only where ``bench/int8.py --mae`` wrote it to a file).
The goals are for a 2-core AVX2 CPU: on another CPU ``met`` says how that machine compares.

Kernel limits (``ATEN_CPU_CAPABILITY``, ``ONEDNN_MAX_CPU_ISA``, ``MKL_ENABLE_INSTRUCTIONS``) make torch,
oneDNN, MKL and inductor's generated code compute as an AVX2 CPU does, but not onnxruntime: its MLAS
kernels choose their instruction set from the CPU itself. Under such limits each goal is read off the best
configuration that runs in torch alone (``torch_only``; the inductor-compiled and torch-int8 slots
included) and says ``kernels: "limited"``; the best with onnxruntime is beside it as
``onnxruntime_unlimited``, not an AVX2 CPU's number. Without any torch configuration of a goal's class, the
goal is read off onnxruntime's and says ``kernels: "onnxruntime unlimited"``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = [
    "CLASSES",
    "GOALS_AVX2",
    "avx2_only",
    "best_by_precision",
    "extraction_fractions",
    "goals_record",
    "precision_class",
    "uses_onnxruntime",
]

#: the precision classes of a stream configuration, in the order tables show them
CLASSES = ("fp32", "bf16", "int8")
#: goal name → (what it reads: a stream's precision class, or an extraction fraction; the goal, ≥)
#: the fraction goals are issue 29's: VGG16 extraction at ≥ 70 % of the matmul rate of the precision it runs in
GOALS_AVX2: dict[str, tuple[str, str, float]] = {
    "lite_stream_fp32_fps": ("lite_pointnet_causal", "fp32", 30.0),
    "lite_stream_int8_fps": ("lite_pointnet_causal", "int8", 45.0),
    "vgg16_stream_fp32_fps": ("rpctcn_vgg16", "fp32", 4.0),
    "vgg16_stream_int8_fps": ("rpctcn_vgg16", "int8", 10.0),
    "vgg16_extract_fraction_fp32_peak": ("extraction", "fp32", 0.70),
    "vgg16_extract_int8_fraction_int8_peak": ("extraction", "int8", 0.70),
}


def precision_class(precision: Mapping[str, str] | str) -> str:
    """``int8`` if any slot runs int8 (onnxruntime's or torch's), else ``bf16`` if any runs bf16, else
    ``fp32`` (an inductor-compiled slot included)."""
    values = set(precision.values()) if isinstance(precision, Mapping) else {str(precision)}
    return "int8" if any(v.startswith("int8") for v in values) else "bf16" if "bf16" in values else "fp32"


def best_by_precision(stream: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """A composition's best configuration per precision class (fps p50), ``{class: {label, fps_p50,
    fps_p99, latency_ms_p50, difference_to_first}}``; a class without a configuration is absent."""
    best: dict[str, dict[str, Any]] = {}
    for label, run in stream["configs"].items():
        kind = precision_class(run.get("precision") or {})
        if kind not in best or run["fps_p50"] > best[kind]["fps_p50"]:
            best[kind] = {
                "label": label,
                "fps_p50": run["fps_p50"],
                "fps_p99": run["fps_p99"],
                "latency_ms_p50": run["latency_ms_p50"],
                "difference_to_first": (run.get("difference_to_first") or {}).get("relative_to_spread"),
            }
    return best


def extraction_fractions(result: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """VGG16's extraction rate over the matmul rate of its precision: fp32 (``vgg16`` over the fp32 matmul),
    bf16 where it ran (over the bf16 matmul) and int8 (``int8.vgg16``'s int8 graph at the batch of those
    timed with the fewest ms per frame, as an extraction would choose it, VGG16's multiply-add count ÷ its
    time, over the int8 GEMM rate; its leading convolutions kept in float, if any, count as int8 work), and
    ``int8_torch`` the same for torch's int8 VGG16 (inductor, oneDNN) over torch's int8 GEMM rate.
    ``{precision: {gflops, peak_gflops, fraction, ms_per_frame, batch}}``."""
    vgg, rates = result["vgg16"], result["matmul"]
    out: dict[str, dict[str, Any]] = {
        "fp32": _fraction(vgg["fp32_gflops"], rates["fp32_gflops"], vgg["fp32_ms_per_frame"], vgg["batch"])
    }
    if vgg.get("precision") == "bf16":
        out["bf16"] = _fraction(vgg["gflops"], rates["bf16_gflops"], vgg["ms_per_frame"], vgg["batch"])
    int8 = (result.get("int8") or {}).get("vgg16")
    for kind, precision, rate in (
        ("int8", "onnx_int8", "int8_gops"),
        ("int8_torch", "torch_int8", "int8_torch_gops"),
    ):
        if int8 and rate in rates and precision in int8["ms_per_frame"]:
            timed = {str(b): float(ms) for b, ms in int8["ms_per_frame"][precision].items()}
            batch = min(timed, key=lambda b: (timed[b], -int(b)))
            ms = timed[batch]
            gops = float(vgg["gflop_per_frame"]) / (ms * 1e-3)
            out[kind] = _fraction(gops, rates[rate], ms, int(batch))
    return out


def _fraction(rate: float, peak: float, ms: float, batch: int) -> dict[str, Any]:
    return {"gflops": rate, "peak_gflops": peak, "fraction": rate / peak, "ms_per_frame": ms, "batch": batch}


def avx2_only(machine: Mapping[str, Any]) -> bool:
    """Whether the result's machine is the goals' kind: torch dispatches to AVX2 (no AVX-512 kernels)."""
    return str(machine.get("cpu_capability") or "").upper() == "AVX2"


def _entry(value: float | None, goal: float, source: str) -> dict[str, Any]:
    finite = value is not None and math.isfinite(value)
    return {"value": value, "goal": goal, "met": bool(finite and value >= goal), "from": source}


def uses_onnxruntime(run: Mapping[str, Any]) -> bool:
    """Whether a stream configuration runs any onnxruntime graph (an exported slot or head, an int8 slot)."""
    return bool(run.get("onnx_slots")) or "int8" in set((run.get("precision") or {}).values())


def _kernels(limited: bool, onnxruntime: bool) -> str:
    """What computed a goal's number: this CPU's full ISA, the limited kernels, or onnxruntime unlimited."""
    if not limited:
        return "this CPU's own"
    return "onnxruntime unlimited" if onnxruntime else "limited"


def _torch_only(stream: Mapping[str, Any], kind: str) -> dict[str, Any] | None:
    """The best configuration of precision class ``kind`` that runs no onnxruntime graph."""
    runs = {k: r for k, r in stream["configs"].items() if not uses_onnxruntime(r)}
    best = best_by_precision({"configs": runs}).get(kind)
    return {"value": best["fps_p50"], "label": best["label"]} if best else None


def _extraction_entry(
    fractions: Mapping[str, Mapping[str, Any]], kind: str, goal: float, limited: bool
) -> dict[str, Any]:
    """An extraction fraction's goal entry: fp32 over the fp32 matmul; int8 over the int8 GEMM, torch's
    (inductor int8 over ``torch._int_mm``) under the kernel limits, where it is measured, else onnxruntime's."""
    if kind == "fp32":
        got, source, onnxruntime = fractions.get("fp32"), "vgg16 ÷ matmul.fp32_gflops", False
    elif limited and "int8_torch" in fractions:
        got, source, onnxruntime = (
            fractions["int8_torch"],
            "int8.vgg16 torch_int8 ÷ matmul.int8_torch_gops",
            False,
        )
    else:
        got, source, onnxruntime = fractions.get("int8"), "int8.vgg16 onnx_int8 ÷ matmul.int8_gops", True
    entry = _entry(got["fraction"] if got else None, goal, source)
    entry["kernels"] = _kernels(limited, onnxruntime)
    if limited and not onnxruntime and kind != "fp32" and "int8" in fractions:
        entry["onnxruntime_unlimited"] = {"value": fractions["int8"]["fraction"], "label": "onnx_int8"}
    return entry


def goals_record(result: Mapping[str, Any]) -> dict[str, Any]:
    """``goals_avx2``: each of :data:`GOALS_AVX2` as ``{value, goal, met, from}`` (``from``: where in the
    result the value is), the int8 image slots' accuracy cost, and the machine they were measured on."""
    machine = result.get("machine") or {}
    fractions = extraction_fractions(result)
    out: dict[str, Any] = {
        "machine": f"{machine.get('cpu')} ({machine.get('cpu_capability')}), {machine.get('threads')} threads",
        "machine_is_avx2_only": avx2_only(machine),
        "note": "goals for a 2-core AVX2 CPU, ≥ each goal; on another CPU, met says how it compares",
    }
    limited = bool(machine.get("kernel_limits"))
    if limited:
        out["onnxruntime_limited"] = False
        out["note"] += (
            "; the kernel limits bind torch, oneDNN, MKL and inductor's code, not onnxruntime (MLAS picks its "
            "instruction set from the CPU): each goal is read off the best configuration in torch alone "
            "(kernels 'limited'), the onnxruntime one beside it is not an AVX2 CPU's"
        )
    for key, (what, kind, goal) in GOALS_AVX2.items():
        if what == "extraction":
            out[key] = _extraction_entry(fractions, kind, goal, limited)
            continue
        stream = result["streams"][what]
        best = best_by_precision(stream).get(kind)
        alone = _torch_only(stream, kind)
        if limited and alone is not None:  # under the limits, only torch's numbers are an AVX2 CPU's
            out[key] = _entry(alone["value"], goal, f"streams.{what}.configs[{alone['label']!r}].fps_p50")
            out[key]["kernels"] = "limited"
            out[key]["torch_only"] = alone
            if best and best["label"] != alone["label"]:
                out[key]["onnxruntime_unlimited"] = {"value": best["fps_p50"], "label": best["label"]}
            continue
        source = f"streams.{what}.configs[{best['label']!r}].fps_p50" if best else f"no {kind} stream"
        out[key] = _entry(best["fps_p50"] if best else None, goal, source)
        if best:
            out[key]["kernels"] = _kernels(limited, uses_onnxruntime(stream["configs"][best["label"]]))
            out[key]["torch_only"] = alone
    for name, section in (result.get("int8") or {}).items():
        if isinstance(section, Mapping) and "relative_difference_vs_torch_fp32" in section:
            out[f"{name}_int8_relative_feature_difference"] = {
                "value": section["relative_difference_vs_torch_fp32"].get("onnx_int8"),
                "goal": None,
                "met": None,
                "from": f"int8.{name}: median ||f_int8 − f_fp32|| / ||f_fp32|| over held-out bench frames",
            }
    mae = (result.get("int8") or {}).get("mae")
    if mae:
        costs = [m["test_mae_int8_minus_fp32"] for m in mae["runs"] if "test_mae_int8_minus_fp32" in m]
        out["int8_test_mae_cost_n"] = {
            "value": sum(costs) / len(costs) if costs else None,
            "goal": None,
            "met": None,
            "from": f"{mae['file']} (bench/int8.py --mae, not run by the bench)",
        }
    return out
