"""forcevision.cli.bench: the tables it writes into docs, and its pieces on tiny inputs (no timing asserted)."""

from __future__ import annotations

import math

import pytest

from forcevision.cli import bench

RESULT = {
    "extract": {"speedup": 12.3, "frames": 80},
    "sequence_head_speedup": 16.0,
    "sequence_head_max_abs_diff": 2e-8,
    "stream_fps_lite_pointnet_causal": 70.0,
    "stream_fps_rpctcn_vgg16": 16.0,
    "streams": {
        "lite_pointnet_causal": {
            "fps_p99": 50.0,
            "latency_ms_p50": 31.5,
            "latency_ms_p99": 40.3,
            "best": "pipelined onnxruntime fp32",
            "configs": {
                "torch fp32": {
                    "fps_p50": 40.0,
                    "fps_p99": 30.0,
                    "latency_ms_p50": 25.0,
                    "latency_ms_p99": 33.3,
                    "difference_to_first": {"relative_to_spread": 0.0},
                },
                "pipelined onnxruntime fp32": {
                    "fps_p50": 70.0,
                    "fps_p99": 50.0,
                    "latency_ms_p50": 31.5,
                    "latency_ms_p99": 40.3,
                    "difference_to_first": {"relative_to_spread": 2e-6},
                },
            },
        },
        "rpctcn_vgg16": {
            "fps_p99": 12.0,
            "latency_ms_p50": 62.5,
            "latency_ms_p99": 83.3,
            "best": "torch VGG16 bf16",
            "configs": {
                "torch VGG16 bf16": {
                    "fps_p50": 16.0,
                    "fps_p99": 12.0,
                    "latency_ms_p50": 62.5,
                    "latency_ms_p99": 83.3,
                    "difference_to_first": {"relative_to_spread": 0.0},
                }
            },
        },
    },
    "vgg16_fraction_of_matmul_peak": 0.45,
    "vgg16": {"bf16_gflops": 800.0, "bf16_relative_feature_difference": 0.007},
    "matmul_bf16_gflops": 1780.0,
    "onnx_max_abs_diff": 1e-5,
    "onnx": {"graphs": {"head": {"ort_vs_torch_latency_ratio": 0.6}}},
}


def test_tables_go_between_the_markers_and_nothing_else_changes(tmp_path):
    doc = tmp_path / "performance.md"
    doc.write_text(f"# Performance\nbefore\n{bench.START}\nold table\n{bench.END}\nafter\n")
    bench._write_docs(doc, bench.tables(RESULT))
    text = doc.read_text()
    assert text.startswith("# Performance\nbefore\n") and text.endswith("\nafter\n")
    assert "old table" not in text and "| `extract_speedup`" in text and "12.3×" in text
    assert "70.0 / 50.0 fps" in text and "0.45 (800 / 1780 GFLOP/s)" in text
    assert "(pipelined onnxruntime fp32)" in text  # the configuration behind the headline rate is named
    # the latency of the same configuration is shown beside its throughput
    latency = "| `stream_latency_ms_lite_pointnet_causal` p50 / p99 (arrival → force, same configuration) |"
    assert f"{latency} 31.5 / 40.3 ms |" in text
    assert (
        "| lite_pointnet_causal | pipelined onnxruntime fp32 | 70.0 | 50.0 | 31.5 | 40.3 | 2.0e-06 |" in text
    )
    assert "| lite_pointnet_causal | torch fp32 | 40.0 | 30.0 | 25.0 | 33.3 | — |" in text
    fresh = tmp_path / "new.md"
    bench._write_docs(fresh, "| a |")
    assert fresh.read_text() == f"\n\n{bench.START}\n| a |\n{bench.END}\n"


def test_sequence_head_measure_reports_agreement():
    out = bench.sequence_head_speed(frames=64, in_dim=32, repeats=1)
    assert out["max_abs_diff"] <= 1e-5 and out["frames"] == 64 and math.isfinite(out["speedup"])


def test_flop_count_of_a_known_layer():
    import torch

    conv = torch.nn.Sequential(
        torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.Flatten(), torch.nn.Linear(8 * 16, 4)
    )
    flops = bench._flops(conv, torch.zeros(1, 3, 4, 4))
    assert flops == pytest.approx(2 * (8 * 16 * 27) + 2 * 4 * 128)


def test_stream_difference_is_relative_to_the_reference_spread():
    ref = {"forces": [0.0, 2.0, 4.0]}  # std 1.633
    out = bench.difference_to(ref, {"forces": [0.0, 2.0, 4.1633]})
    assert out["max_abs_diff"] == pytest.approx(0.1633, abs=1e-9)
    assert out["relative_to_spread"] == pytest.approx(0.1, rel=1e-3)


def test_stream_comparison_compares_every_configuration_with_the_first(monkeypatch):
    # (fps, forces) of "a", "b", then the pipelined "b"
    runs = iter([(10.0, [0.0, 1.0, 2.0]), (30.0, [0.0, 1.0, 2.5]), (45.0, [0.0, 1.0, 2.5])])
    monkeypatch.setitem(
        bench.STREAM_CONFIGS, "toy", [("a", {}, False, ()), ("b", {"points": "bf16"}, False, ("rgb",))]
    )
    pipeline = {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 1}
    monkeypatch.setitem(bench.PIPELINE_CONFIGS, "toy", [("b pipelined", "b", 1, pipeline)])
    calls = []

    def fake_rate(*_args, **kwargs):
        calls.append(kwargs)
        fps, forces = next(runs)
        return {
            "fps_p50": fps,
            "fps_p99": fps / 2,
            "latency_ms_p50": 2e3 / fps,
            "latency_ms_p99": 3e3 / fps,
            "latency_fps_p50": fps / 2,
            "forces": forces,
        }

    monkeypatch.setattr(bench, "stream_rate", fake_rate)
    out = bench.stream_comparison("toy", {}, [], None, 0)
    assert out["configs"]["a"]["difference_to_first"]["max_abs_diff"] == 0.0
    assert out["configs"]["b"]["difference_to_first"]["max_abs_diff"] == pytest.approx(0.5)
    piped = out["configs"]["b pipelined"]
    assert piped["pipelines"] == "b" and piped["difference_to_sequential"]["max_abs_diff"] == 0.0
    # the pipelined run has the backends of the entry it pipelines, and its thread split
    assert {k: calls[2][k] for k in ("precision", "onnx_slots", "pipeline", "ort_threads")} == {
        "precision": {"points": "bf16"},
        "onnx_slots": ("rgb",),
        "pipeline": pipeline,
        "ort_threads": 1,
    }
    assert all("forces" not in run for run in out["configs"].values())
    assert (out["best"], out["fps_p50"], out["fps_p99"]) == ("b pipelined", 45.0, 22.5)
    assert out["latency_ms_p50"] == pytest.approx(2e3 / 45) and out["latency_fps_p50"] == 22.5
    assert (out["best_sequential"], out["sequential_fps_p50"]) == ("b", 30.0)
    runs = iter([(10.0, [0.0]), (30.0, [0.0])])
    assert list(bench.stream_comparison("toy", {}, [], None, 0, pipelined=False)["configs"]) == ["a", "b"]
    monkeypatch.setitem(bench.PIPELINE_CONFIGS, "toy", [("c pipelined", "c", 1, pipeline)])
    runs = iter([(10.0, [0.0]), (30.0, [0.0])])
    with pytest.raises(ValueError, match=r"PIPELINE_CONFIGS\['toy'\]: 'c pipelined' pipelines 'c'"):
        bench.stream_comparison("toy", {}, [], None, 0)


def test_stream_timing_is_throughput_from_output_intervals_and_latency_from_arrival():
    done = [1.000, 1.010, 1.020, 1.040, 1.050]  # intervals 10, 10, 20, 10 ms
    arrived = [t - 0.025 for t in done]  # 25 ms from arrival to force each
    out = bench.stream_timing(arrived, done, [12.0] * 5)
    assert out["interval_ms_p50"] == pytest.approx(10.0) and out["fps_p50"] == pytest.approx(100.0)
    assert out["interval_ms_p99"] == pytest.approx(19.7) and out["fps_p99"] == pytest.approx(1e3 / 19.7)
    assert out["latency_ms_p50"] == pytest.approx(25.0) and out["latency_fps_p50"] == pytest.approx(40.0)
    assert out["compute_ms_p50"] == 12.0
    with pytest.raises(ValueError, match="stream timing: needs at least 2 timed outputs, got 1"):
        bench.stream_timing([0.0], [0.01], [1.0])
