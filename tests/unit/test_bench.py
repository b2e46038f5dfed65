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
    "vgg16": {"precision": "bf16", "gflops": 800.0, "relative_feature_difference": 0.007},
    "matmul": {"fp32_gflops": 520.0, "bf16_gflops": 1780.0, "fastest": "bf16", "n": 2048},
    "matmul_bf16_gflops": 1780.0,
    "onnx_max_abs_diff": 1e-5,
    "onnx": {"graphs": {"head": {"ort_vs_torch_latency_ratio": 0.6}}},
}


EPYC = {
    "cpu": "AMD EPYC",
    "cpu_capability": "AVX512",
    "cpus": 2,
    "threads": 2,
    "torch": "2.14.1",
    "platform": "Linux",
}
AVX2_EPYC = {
    **EPYC,
    "cpu": "AMD EPYC 7R32",
    "cpu_capability": "AVX2",
    "native_bf16": False,
    "precision_auto": "32",
}


def test_tables_go_into_the_section_of_their_cpu_kind_and_nothing_else_changes(tmp_path):
    doc = tmp_path / "performance.md"
    start, end = tables.markers("AMD EPYC (AVX512)")
    other = "<!-- bench:start Intel Xeon (AVX512) -->\nxeon table\n<!-- bench:end Intel Xeon (AVX512) -->"
    prose = f"The section between `{start}` and `{end}` is replaced.\n"  # a quoted marker is no marker
    doc.write_text(f"# Performance\n{prose}before\n{start}\nold table\n{end}\n{other}\nafter\n")
    result = {
        **RESULT,
        "machine": EPYC,
        "command": "python -m forcevision bench threads=2",
        "date": "2026-12-24",
    }
    tables.write_docs(doc, tables.tables(RESULT), {**result, "wall_time_s": 312.0})
    text = doc.read_text()
    assert text.startswith(
        f"# Performance\n{prose}before\n{start}\n### AMD EPYC (AVX512)\nmachine: AMD EPYC (AVX512)"
    )
    assert text.endswith(f"{end}\n{other}\nafter\n")  # the other CPU kind's section is left as it was
    assert "`python -m forcevision bench threads=2`, 2026-12-24, 5 m 12 s" in text
    assert "old table" not in text and "| `extract_speedup`" in text and "12.3×" in text
    assert "70.0 / 50.0 fps" in text and "0.45 (800 / 1780 GFLOP/s)" in text
    assert "fastest matmul here: bf16, fp32 520 / bf16 1780 GFLOP/s" in text
    assert "(pipelined onnxruntime fp32)" in text  # the configuration behind the headline rate is named
    # the latency of the same configuration is shown beside its throughput
    latency = "| `stream_latency_ms_lite_pointnet_causal` p50 / p99 (arrival → force, same configuration) |"
    assert f"{latency} 31.5 / 40.3 ms |" in text
    assert (
        "| lite_pointnet_causal | pipelined onnxruntime fp32 | 70.0 | 50.0 | 31.5 | 40.3 | 2.0e-06 |" in text
    )
    assert "| lite_pointnet_causal | torch fp32 | 40.0 | 30.0 | 25.0 | 33.3 | — |" in text
    # a CPU kind without a section gets one after the last bench section
    tables.write_docs(doc, "| avx2 |", {"machine": AVX2_EPYC})
    text = doc.read_text()
    start2, end2 = tables.markers("AMD EPYC 7R32 (AVX2)")
    assert (
        text.index(other)
        < text.index(start2)
        < text.index("| avx2 |")
        < text.index(end2)
        < text.index("after")
    )
    assert "bf16 emulated (auto → 32)" in text and "xeon table" in text and "0.45 (800" in text
    fresh = tmp_path / "new.md"
    tables.write_docs(fresh, "| a |", {"machine": EPYC})
    assert fresh.read_text().startswith(f"\n\n{start}\n### AMD EPYC (AVX512)\n")
    assert fresh.read_text().endswith(f"\n\n| a |\n{end}\n")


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
    # a budgeted stream that stopped early is compared over the frames both streamed
    short = stream.difference_to({"forces": [0.0, 2.0, 4.0, 9.0]}, {"forces": [0.0, 2.5]})
    assert short["max_abs_diff"] == pytest.approx(0.5) and short["relative_to_spread"] == pytest.approx(0.5)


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
    doc.write_text("# Performance\n")
    assert main([f"hydra.run.dir={tmp_path / 'run'}", f"docs={doc}", "source=null"]) == 0
    written = json.loads((tmp_path / "run" / "bench.json").read_text())
    record = written[
        "machine"
    ]  # the CPU model, what torch dispatches to and what auto is, beside every number
    assert record["cpu"] == machine.cpu_model() and record["cpu_capability"] and "precision_auto" in record
    assert written["wall_time_s"] >= 0 and written["command"].endswith("docs=" + str(doc) + " source=null")
    text = doc.read_text()
    assert "12.3×" in text and f"### {machine.machine_kind(record)}" in text
    assert f"bench.json: {tmp_path / 'run' / 'bench.json'}" in capsys.readouterr().out


def test_device_cuda_without_a_gpu_fails_before_anything_is_measured(tmp_path, monkeypatch, capsys):
    import torch

    from forcevision.benchmarks import suite
    from forcevision.cli.bench import main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(suite, "measure", lambda cfg: pytest.fail("measured without the device"))
    assert main([f"hydra.run.dir={tmp_path / 'run'}", "device=cuda"]) == 1
    err = capsys.readouterr().err
    assert "bench failed: device=cuda: this machine has no CUDA device" in err and "device=cpu" in err
    with pytest.raises(ValueError, match=r"^device: unknown device 'gpu'; valid: cpu, cuda"):
        suite.bench_device("gpu")
    assert suite.bench_device(None) == "cpu"


def test_the_device_section_runs_on_the_cpu_too():
    """``device=cuda``'s code path, on the CPU at tiny sizes: matmul rates, a stream at batch 1."""
    from forcevision.benchmarks import suite
    from forcevision.benchmarks.inputs import sample_frames

    frames, rec = sample_frames(None, 8)
    depth = {"encoders": {"depth": {"name": "depth_cnn"}}, "fusion": {"name": "concat"},
             "temporal": {"name": "single_frame"}}  # fmt: skip
    streams = {"depth": (depth, {"depth": "auto"})}
    out = suite.device_measures("cpu", frames, rec, warmup=2, quick=True, streams=streams, extraction=False)
    assert out["device"] == "cpu" and out["precision_auto"] == machine.machine_record()["precision_auto"]
    assert out["matmul"]["fp32_gflops"] > 0 and out["matmul"]["fastest"] in ("32", "bf16")
    run = out["streams"]["depth"]
    assert run["frames"] == 6 and run["precision"] == {"depth": out["precision_auto"]} and "forces" not in run
    assert "| device | cpu: " in tables.device_table(
        out
    ) and "stream depth (batch 1, depth" in tables.device_table(out)


def test_the_fraction_of_peak_is_against_the_matmul_rate_of_the_precision_used():
    from forcevision.benchmarks.suite import fraction_of_peak

    rates = {"fp32_gflops": 100.0, "bf16_gflops": 400.0}
    assert (
        fraction_of_peak({"gflops": 50.0, "precision": "32"}, rates) == 0.5
    )  # fp32 extraction: the fp32 rate
    assert fraction_of_peak({"gflops": 200.0, "precision": "bf16"}, rates) == 0.5


def test_vgg16_is_timed_in_bf16_only_where_bf16_is_native(monkeypatch):
    from forcevision.utils import cpu

    small = {"encoders": {"rgb": {"name": "resnet18", "pretrained": False}}, "fusion": {"name": "concat"},
             "temporal": {"name": "single_frame"}}  # fmt: skip
    monkeypatch.setattr(vgg16, "RPCTCN_VGG16", small)
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    monkeypatch.setattr(cpu, "cpu_flags", lambda *_: ["avx2"])
    monkeypatch.setattr(cpu, "cpu_capability", lambda: "AVX2")
    emulated = vgg16.vgg16_extraction(batch=1, repeats=1, size=32)
    assert emulated["precision"] == "32" and list(emulated["runs"]) == ["32"]  # emulated bf16 is not timed
    assert emulated["gflops"] == emulated["fp32_gflops"] and emulated["relative_feature_difference"] == 0.0
    monkeypatch.setattr(cpu, "cpu_flags", lambda *_: ["avx512_bf16", "avx2", "avx512f"])
    monkeypatch.setattr(cpu, "cpu_capability", lambda: "AVX512")
    native = vgg16.vgg16_extraction(batch=1, repeats=1, size=32)
    assert native["precision"] == "bf16" and list(native["runs"]) == ["32", "bf16"]
    assert 0 < native["relative_feature_difference"] < 0.1


def test_a_budgeted_measurement_repeats_less_of_the_same_work(monkeypatch):
    clock = iter(range(100))  # each call "takes" 1 s of this clock (two readings per call)
    calls = []
    fake = type("Clock", (), {"perf_counter": staticmethod(lambda: float(next(clock)))})
    monkeypatch.setattr(machine, "time", fake)
    timing = machine.budgeted_ms(lambda: calls.append(1), repeats=10, budget_s=3.5, warmup=1)
    assert (timing.runs, timing.warm, len(calls)) == (3, True, 4)  # warm-up + 3 runs: 4 s > 3.5 s
    calls.clear()
    timing = machine.budgeted_ms(lambda: calls.append(1), repeats=10, budget_s=1.0, warmup=2)
    assert (timing.runs, timing.warm, len(calls), timing.ms) == (1, False, 1, 1000.0)  # the warm-up is it
    calls.clear()
    timing = machine.budgeted_ms(lambda: calls.append(1), repeats=10, budget_s=1.5, warmup=1, min_repeats=3)
    assert (timing.runs, len(calls)) == (3, 4)  # at least min_repeats, whatever the budget
    assert machine.budgeted_ms(lambda: None, repeats=4, budget_s=None, warmup=0).runs == 4


def test_a_stream_within_budget_stops_handing_frames_only_after_the_minimum():
    frames = list(range(50))
    assert list(stream.within_budget(frames, None, 5)) == frames
    assert list(stream.within_budget(frames, 0.0, 5)) == frames[:5]
    assert list(stream.within_budget(frames, 60.0, 5)) == frames


def test_auto_configurations_that_are_twins_on_an_avx2_cpu_are_timed_once(monkeypatch):
    from forcevision.utils import cpu

    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    monkeypatch.setattr(cpu, "cpu_flags", lambda *_: ["avx2"])
    monkeypatch.setattr(cpu, "cpu_capability", lambda: "AVX2")
    kept, twins = stream.resolved_configs("rpctcn_vgg16")
    # "torch VGG16 {auto}" is the fp32 entry itself here: neither timed again nor a row of its own
    assert kept == {
        "torch VGG16 fp32": ({}, True, ()),
        "onnxruntime int8 VGG16, torch PointNet fp32": ({"rgb": "int8"}, False, ()),
        "torch int8 VGG16 + PointNet (inductor)": (
            {"rgb": "int8-inductor", "points": "int8-inductor"},
            False,
            (),
        ),
    }
    assert twins == {"torch VGG16 fp32, PointNet fp32": "torch VGG16 fp32"}
    kept, twins = stream.resolved_configs("lite_pointnet_causal")
    assert "onnxruntime lite0 + head, torch PointNet fp32" in kept and twins == {
        "torch, PointNet fp32": "torch fp32"
    }
    monkeypatch.setattr(cpu, "cpu_flags", lambda *_: ["amx_bf16", "avx512_bf16", "avx2", "avx512f"])
    monkeypatch.setattr(cpu, "cpu_capability", lambda: "AVX512")
    kept, twins = stream.resolved_configs("rpctcn_vgg16")
    assert (
        kept["torch VGG16 bf16, PointNet bf16"] == ({"rgb": "bf16", "points": "bf16"}, True, ()) and not twins
    )
    assert kept["torch VGG16 fp32"] == ({}, True, ())  # the fp32 stream is timed beside bf16 and int8
    assert kept["onnxruntime int8 VGG16, torch PointNet bf16"] == (
        {"rgb": "int8", "points": "bf16"},
        False,
        (),
    )
