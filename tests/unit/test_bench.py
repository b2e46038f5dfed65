"""forcevision.benchmarks (``python -m forcevision bench``): the tables it writes into docs, its pieces on tiny
inputs (no timing asserted), the machine record every result carries, and where its inputs and output are."""

from __future__ import annotations

import math

import pytest

from forcevision.benchmarks import machine, sequence_head, stream, tables, vgg16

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
    doc.write_text(f"# Performance\nbefore\n{tables.START}\nold table\n{tables.END}\nafter\n")
    tables.write_docs(doc, tables.tables(RESULT))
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
    tables.write_docs(fresh, "| a |")
    assert fresh.read_text() == f"\n\n{tables.START}\n| a |\n{tables.END}\n"


def test_sequence_head_measure_reports_agreement():
    out = sequence_head.sequence_head_speed(frames=64, in_dim=32, repeats=1)
    assert out["max_abs_diff"] <= 1e-5 and out["frames"] == 64 and math.isfinite(out["speedup"])


def test_flop_count_of_a_known_layer():
    import torch

    conv = torch.nn.Sequential(
        torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.Flatten(), torch.nn.Linear(8 * 16, 4)
    )
    flops = vgg16.count_flops(conv, torch.zeros(1, 3, 4, 4))
    assert flops == pytest.approx(2 * (8 * 16 * 27) + 2 * 4 * 128)


def test_stream_difference_is_relative_to_the_reference_spread():
    ref = {"forces": [0.0, 2.0, 4.0]}  # std 1.633
    out = stream.difference_to(ref, {"forces": [0.0, 2.0, 4.1633]})
    assert out["max_abs_diff"] == pytest.approx(0.1633, abs=1e-9)
    assert out["relative_to_spread"] == pytest.approx(0.1, rel=1e-3)


def test_stream_comparison_compares_every_configuration_with_the_first(monkeypatch):
    # (fps, forces) of "a", "b", then the pipelined "b"
    runs = iter([(10.0, [0.0, 1.0, 2.0]), (30.0, [0.0, 1.0, 2.5]), (45.0, [0.0, 1.0, 2.5])])
    monkeypatch.setitem(
        stream.STREAM_CONFIGS, "toy", [("a", {}, False, ()), ("b", {"points": "bf16"}, False, ("rgb",))]
    )
    pipeline = {"early_slots": ["points"], "prepare_threads": 1, "model_threads": 1}
    monkeypatch.setitem(stream.PIPELINE_CONFIGS, "toy", [("b pipelined", "b", 1, pipeline)])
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

    monkeypatch.setattr(stream, "stream_rate", fake_rate)
    out = stream.stream_comparison("toy", {}, [], None, 0)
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
    assert list(stream.stream_comparison("toy", {}, [], None, 0, pipelined=False)["configs"]) == ["a", "b"]
    monkeypatch.setitem(stream.PIPELINE_CONFIGS, "toy", [("c pipelined", "c", 1, pipeline)])
    runs = iter([(10.0, [0.0]), (30.0, [0.0])])
    with pytest.raises(ValueError, match=r"PIPELINE_CONFIGS\['toy'\]: 'c pipelined' pipelines 'c'"):
        stream.stream_comparison("toy", {}, [], None, 0)


def test_stream_timing_is_throughput_from_output_intervals_and_latency_from_arrival():
    done = [1.000, 1.010, 1.020, 1.040, 1.050]  # intervals 10, 10, 20, 10 ms
    arrived = [t - 0.025 for t in done]  # 25 ms from arrival to force each
    out = stream.stream_timing(arrived, done, [12.0] * 5)
    assert out["interval_ms_p50"] == pytest.approx(10.0) and out["fps_p50"] == pytest.approx(100.0)
    assert out["interval_ms_p99"] == pytest.approx(19.7) and out["fps_p99"] == pytest.approx(1e3 / 19.7)
    assert out["latency_ms_p50"] == pytest.approx(25.0) and out["latency_fps_p50"] == pytest.approx(40.0)
    assert out["compute_ms_p50"] == 12.0
    with pytest.raises(ValueError, match="stream timing: needs at least 2 timed outputs, got 1"):
        stream.stream_timing([0.0], [0.01], [1.0])


def test_every_result_records_the_cpu_model_capability_threads_and_torch(tmp_path):
    import platform

    import torch

    record = machine.machine_record()
    assert record["cpu"] and record["cpu"] != ""
    assert record["cpu_capability"] == str(torch.backends.cpu.get_cpu_capability())
    assert (record["threads"], record["torch"]) == (torch.get_num_threads(), torch.__version__)
    line = machine.machine_line(record)
    assert record["cpu"] in line and f"{record['threads']} torch threads" in line
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Example CPU @ 2.0GHz\n")
    assert machine.cpu_model(cpuinfo) == "Example CPU @ 2.0GHz"
    assert machine.cpu_model(tmp_path / "absent") == (platform.processor() or platform.machine() or "unknown")


def test_median_helpers_take_the_median_of_repeats():
    values = iter([3.0, 1.0, 2.0])
    assert machine.median_of(lambda: next(values), 3) == 2.0
    calls = []
    assert machine.median_ms(lambda: calls.append(1), repeats=3, warmup=2) >= 0 and len(calls) == 5


def test_the_source_key_defaults_to_the_shared_sample_and_a_missing_folder_is_named(tmp_path, capsys):
    from forcevision.benchmarks.inputs import default_source, resolve_source

    assert default_source() == "../shared/data/gao2018-liver-1-1"
    assert resolve_source(None) is None and resolve_source(str(tmp_path)) == tmp_path
    assert resolve_source(str(tmp_path / "absent")) is None
    assert "bench: source=" in capsys.readouterr().err  # the key to change, and the fallback, are said


def test_the_result_goes_to_the_run_folder_unless_out_names_a_file(tmp_path):
    from omegaconf import OmegaConf

    from forcevision.benchmarks.suite import output_path

    given = tmp_path / "b.json"
    assert output_path(OmegaConf.create({"out": str(given)})) == given
    assert output_path(OmegaConf.create({"out": None})).name == "bench.json"  # outside Hydra: outputs/bench


def test_the_app_writes_bench_json_in_the_run_dir_and_the_tables_into_docs(tmp_path, monkeypatch, capsys):
    import json

    from forcevision.benchmarks import suite
    from forcevision.cli.bench import main

    monkeypatch.setattr(suite, "measure", lambda cfg: {**RESULT, "machine": machine.machine_record()})
    doc = tmp_path / "performance.md"
    doc.write_text(f"{tables.START}\n{tables.END}\n")
    assert main([f"hydra.run.dir={tmp_path / 'run'}", f"docs={doc}", "source=null"]) == 0
    written = json.loads((tmp_path / "run" / "bench.json").read_text())
    assert written["machine"]["cpu"] == machine.cpu_model() and "12.3×" in doc.read_text()
    assert f"bench.json: {tmp_path / 'run' / 'bench.json'}" in capsys.readouterr().out
