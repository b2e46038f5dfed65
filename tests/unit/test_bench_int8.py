"""The bench's int8 side (issue 29): the int8 GEMM rate, a stream whose image slot runs int8 against the fp32
stream, and ``goals_avx2`` with every goal number finite on a tiny quick run (tiny models in place of
Lite0 and VGG16; no timing asserted)."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest

pytest.importorskip("onnxruntime.quantization")

from forcevision.benchmarks import goals, int8, stream, suite, tables, vgg16  # noqa: E402
from forcevision.benchmarks.inputs import sample_frames  # noqa: E402

#: a small timm image encoder (470 k parameters): stands in for Lite0 and VGG16
TINY_RGB = {
    "encoders": {"rgb": {"name": "timm", "arch": "test_resnet", "pretrained": False, "input_size": 16}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 3, "channels": [8], "kernels": [3], "causal": True},
}


def test_the_int8_gemm_rate_is_a_positive_rate_on_a_small_size():
    rate = int8.int8_matmul_rate(64, repeats=2)
    assert rate["int8_gops"] > 0 and rate["n"] == 64 and rate["runs"]["runs"] == 2
    assert int8.int8_matmul_gops(32, repeats=1) > 0


def test_the_calibration_sample_is_every_other_of_the_first_frames_and_the_rest_are_held_out():
    import torch

    frames = torch.arange(10)
    cal, held = int8.calibration_split(frames, 3)
    assert cal.tolist() == [0, 2, 4] and held.tolist() == [1, 3, 5, 6, 7, 8, 9]


def test_an_int8_image_slot_streams_forces_close_to_the_fp32_stream(tmp_path):
    """stream_rate with precision {rgb: int8}: the image slot is an int8 graph calibrated on the bench's
    frames (kept in the cache), its preparation recorded apart, the forces near the fp32 stream's."""
    frames, rec = sample_frames(None, 12)
    common = {"warmup": 2, "int8_calibration": 4, "int8_cache_dir": tmp_path}
    fp32 = stream.stream_rate(TINY_RGB, frames, rec, "32", **common)
    got = stream.stream_rate(TINY_RGB, frames, rec, {"rgb": "int8"}, **common)
    assert got["precision"] == {"rgb": "int8"} and fp32["precision"] == {"rgb": "32"} and fp32["int8"] is None
    made = got["int8"]["slots"]["rgb"]
    assert made["built"] and made["calibration_frames"] == 4 and got["int8"]["int8_prepare_s"] >= 0
    assert list(tmp_path.glob("timm-*.onnx"))  # cached: the next stream loads it
    again = stream.stream_rate(TINY_RGB, frames, rec, "int8", **common)
    assert not again["int8"]["slots"]["rgb"]["built"] and again["forces"] == got["forces"]
    assert len(got["forces"]) == len(fp32["forces"]) > 0 and np.isfinite(got["forces"]).all()
    diff = stream.difference_to(fp32, got)["max_abs_diff"]
    # untrained model, target std 1 N: int8 features within ~1e-2 keep forces within a few 1e-2 N
    assert diff <= 0.1, diff


#: TINY_RGB with a small PointNet beside the image slot (as the lite stream's composition)
TINY_RGB_POINTS = {
    **TINY_RGB,
    "encoders": {**TINY_RGB["encoders"], "points": {"name": "pointnet", "out_dim": 16, "transforms": False}},
}


def test_an_int8_image_slot_streams_beside_pointnet_and_the_head_in_onnxruntime(tmp_path):
    """The lite stream's fastest int8 configuration: the image slot int8, PointNet and the head as fp32
    onnxruntime graphs of the same weights; its forces near the all-torch fp32 stream's."""
    frames, rec = sample_frames(None, 12)
    common = {"warmup": 2, "int8_calibration": 4, "int8_cache_dir": tmp_path}
    fp32 = stream.stream_rate(TINY_RGB_POINTS, frames, rec, "32", **common)
    got = stream.stream_rate(
        TINY_RGB_POINTS, frames, rec, {"rgb": "int8"}, onnx_slots=("points", "head"), **common
    )
    assert got["precision"] == {"rgb": "int8", "points": "32"} and got["onnx_slots"] == ["points", "head"]
    assert len(got["forces"]) == len(fp32["forces"]) > 0 and np.isfinite(got["forces"]).all()
    assert stream.difference_to(fp32, got)["max_abs_diff"] <= 0.1
    kept, _ = stream.resolved_configs("lite_pointnet_causal")
    assert kept["onnxruntime int8 lite0 + fp32 PointNet + head"] == (
        {"rgb": "int8"},
        False,
        ("points", "head"),
    )


def test_a_configurations_precision_class_and_the_best_of_each():
    assert goals.precision_class({"rgb": "int8", "points": "bf16"}) == "int8"
    assert goals.precision_class({"rgb": "32", "points": "bf16"}) == "bf16"
    assert goals.precision_class({"rgb": "32"}) == goals.precision_class("32") == "fp32"
    run = {"fps_p99": 1.0, "latency_ms_p50": 1.0, "difference_to_first": {"relative_to_spread": 0.0}}
    configs = {
        "a": {**run, "fps_p50": 10.0, "precision": {"rgb": "32"}},
        "b": {**run, "fps_p50": 20.0, "precision": {"rgb": "32"}},
        "c": {**run, "fps_p50": 15.0, "precision": {"rgb": "int8"}},
    }
    best = goals.best_by_precision({"configs": configs})
    assert (best["fp32"]["label"], best["int8"]["label"]) == ("b", "c") and "bf16" not in best


def _quick_cfg(tmp_path):
    from omegaconf import OmegaConf

    from forcevision.utils.paths import config_dir

    cfg = OmegaConf.load(config_dir() / "bench.yaml")
    cfg.merge_with({"quick": True, "source": None, "budget_s": 0.05, "pipelined": False})
    cfg.merge_with({"int8_cache_dir": str(tmp_path / "int8"), "out": str(tmp_path / "bench.json")})
    return cfg


def test_the_goals_record_has_every_goal_with_a_finite_number_on_a_tiny_quick_run(tmp_path, monkeypatch):
    """measure() end to end at tiny sizes: tiny compositions in place of Lite0 + PointNet and VGG16 (two
    configurations each: fp32 and int8 image slot), small matmuls; every goal finite, with its goal."""
    small_configs = [("torch fp32", {}, False, ()), ("int8 image slot", {"rgb": "int8"}, False, ())]
    for name in ("lite_pointnet_causal", "rpctcn_vgg16"):
        monkeypatch.setitem(stream.STREAM_CONFIGS, name, small_configs)
    monkeypatch.setitem(stream.STREAM_CONFIGS, "dh_tcn_causal", [("torch fp32", {}, False, ())])
    for name in ("LITE_POINTNET_CAUSAL", "RPCTCN_VGG16", "DH_TCN_CAUSAL"):
        monkeypatch.setattr(suite, name, TINY_RGB)
    # two timed outputs per stream (the suite's streams time at least 20 past the warm-up)
    monkeypatch.setattr(stream, "stream_rate", functools.partial(stream.stream_rate, min_frames=2))
    monkeypatch.setattr(suite, "native_bf16", lambda: False)  # no bf16 column to time
    monkeypatch.setattr(vgg16, "RPCTCN_VGG16", TINY_RGB)
    monkeypatch.setattr(suite, "INT8_ENCODERS", {"efficientnet_lite0": TINY_RGB, "vgg16": TINY_RGB})
    real_matmul, real_gemm, real_vgg = suite.matmul_rates, suite.int8_matmul_rate, suite.vgg16_extraction
    monkeypatch.setattr(suite, "matmul_rates", lambda n, **kw: real_matmul(64, **kw))
    monkeypatch.setattr(suite, "int8_matmul_rate", lambda n, **kw: real_gemm(64, **kw))
    real_torch_gemm = suite.torch_int8_matmul_rate
    monkeypatch.setattr(suite, "torch_int8_matmul_rate", lambda n, **kw: real_torch_gemm(64, **kw))
    # torch's int8 encoders compile a graph per batch (tests/unit/test_torch_slots.py covers them)
    monkeypatch.setattr(suite, "PRECISIONS", tuple(p for p in suite.PRECISIONS if p != "torch_int8"))
    monkeypatch.setattr(suite, "vgg16_extraction", lambda **kw: real_vgg(batch=1, repeats=1, size=32))
    monkeypatch.setattr(suite, "sequence_head_speed", lambda **kw: {"speedup": 1.0, "max_abs_diff": 0.0})
    monkeypatch.setattr(suite, "extract_speedup", lambda *a, **kw: {"speedup": 1.0, "frames": 1})
    monkeypatch.setattr(suite, "onnx_agreement", lambda *a, **kw: {"onnx_max_abs_diff": 0.0, "graphs": {}})
    result = suite.measure(_quick_cfg(tmp_path))
    record = result["goals_avx2"]
    for key, (_what, _kind, goal) in goals.GOALS_AVX2.items():
        entry = record[key]
        assert math.isfinite(entry["value"]) and entry["value"] > 0, (key, entry)
        assert entry["goal"] == goal and isinstance(entry["met"], bool) and entry["from"]
    for name in ("efficientnet_lite0", "vgg16"):
        difference = record[f"{name}_int8_relative_feature_difference"]["value"]
        assert math.isfinite(difference) and 0 <= difference < 0.2
    assert "int8_test_mae_cost_n" not in record  # no bench/int8.py --mae file given
    assert result["matmul"]["int8_gops"] > 0 and set(result["extraction_fractions"]) >= {"fp32", "int8"}
    assert result["section_wall_s"]["int8"] >= 0 and list((tmp_path / "int8").glob("timm-*.onnx"))
    lite = result["streams"]["lite_pointnet_causal"]["configs"]
    assert lite["int8 image slot"]["precision"] == {"rgb": "int8"} and lite["int8 image slot"]["int8"]
    json.dumps(result, default=str)  # what the app writes
    text = tables.tables(result)
    assert "`vgg16_stream_int8_fps`" in text and "int8 fps p50 (best configuration)" in text
    assert "| int8 |" in text and "int8 GEMM, onnxruntime MatMulInteger" in text


def test_the_int8_mae_cost_is_read_from_a_bench_int8_file_only(tmp_path, capsys):
    given = tmp_path / "int8.json"
    given.write_text(
        json.dumps({"mae": [{"test_mae_int8_minus_fp32": 0.02}, {"test_mae_int8_minus_fp32": 0.04}]})
    )
    mae = suite._mae_file(str(given))
    assert mae == {"file": str(given), "runs": json.loads(given.read_text())["mae"]}
    assert suite._mae_file(None) is None and suite._mae_file(str(tmp_path / "absent.json")) is None
    assert "int8_mae=" in capsys.readouterr().err
    record = {"int8": {"mae": mae}}
    cost = goals.goals_record({**_FAKE, **record})["int8_test_mae_cost_n"]
    assert cost["value"] == pytest.approx(0.03) and cost["goal"] is None


def _stream(fps_fp32: float, fps_int8: float) -> dict:
    run = {"fps_p99": 1.0, "latency_ms_p50": 1.0, "difference_to_first": {"relative_to_spread": 0.0}}
    return {
        "configs": {
            "fp32": {**run, "fps_p50": fps_fp32, "precision": {"rgb": "32"}},
            "int8": {**run, "fps_p50": fps_int8, "precision": {"rgb": "int8"}},
        }
    }


_FAKE = {
    "machine": {"cpu": "AMD EPYC 7R32", "cpu_capability": "AVX2", "threads": 2},
    "streams": {"lite_pointnet_causal": _stream(31.0, 40.0), "rpctcn_vgg16": _stream(3.0, 12.0)},
    "vgg16": {
        "fp32_gflops": 50.0,
        "fp32_ms_per_frame": 300.0,
        "batch": 8,
        "precision": "32",
        "gflop_per_frame": 15.5,
    },  # fmt: skip
    "matmul": {"fp32_gflops": 100.0, "int8_gops": 400.0},
}


def test_goals_say_met_or_not_beside_each_value():
    record = goals.goals_record(
        {**_FAKE, "int8": {"vgg16": {"ms_per_frame": {"onnx_int8": {"1": 100.0, "8": 77.5}}}}}
    )
    assert record["machine_is_avx2_only"]
    assert record["lite_stream_fp32_fps"] == {
        "value": 31.0, "goal": 30.0, "met": True, "from": "streams.lite_pointnet_causal.configs['fp32'].fps_p50",
        "kernels": "this CPU's own", "torch_only": {"value": 31.0, "label": "fp32"},
    }  # fmt: skip
    assert not record["lite_stream_int8_fps"]["met"] and not record["vgg16_stream_fp32_fps"]["met"]
    assert record["vgg16_stream_int8_fps"]["met"]
    assert record["vgg16_extract_fraction_fp32_peak"]["value"] == pytest.approx(0.5)
    # 15.5 GOP per frame in 77.5 ms (batch 8, the fastest per frame) = 200 GOP/s, over 400 GOP/s
    assert record["vgg16_extract_int8_fraction_int8_peak"]["value"] == pytest.approx(0.5)
    # the batch an extraction would choose: the fewest ms per frame (a noisy batch 8 does not decide)
    faster_alone = {"int8": {"vgg16": {"ms_per_frame": {"onnx_int8": {"1": 62.0, "8": 77.5}}}}}
    fractions = goals.extraction_fractions({**_FAKE, **faster_alone})
    assert fractions["int8"]["batch"] == 1 and fractions["int8"]["fraction"] == pytest.approx(0.625)
    missing = goals.goals_record(_FAKE)["vgg16_extract_int8_fraction_int8_peak"]
    assert missing["value"] is None and missing["met"] is False


def test_under_kernel_limits_a_goal_is_read_off_torch_alone_and_onnxruntime_stands_beside_it():
    """ATEN/oneDNN/MKL limits do not bind onnxruntime (MLAS reads the CPU's flags itself): under them a goal
    is the best torch-only configuration's (kernels limited; a torch int8 slot counts), the faster
    onnxruntime one beside it; a class that only onnxruntime runs is read off it and flagged."""
    limited = {**_FAKE, "machine": {**_FAKE["machine"], "kernel_limits": {"ONEDNN_MAX_CPU_ISA": "AVX2"}}}
    lite = _stream(31.0, 40.0)
    lite["configs"]["onnxruntime fp32"] = {**lite["configs"]["fp32"], "fps_p50": 50.0, "onnx_slots": ["rgb"]}
    vgg = _stream(3.0, 12.0)
    vgg["configs"]["torch int8"] = {
        **vgg["configs"]["int8"],
        "fps_p50": 9.0,
        "precision": {"rgb": "int8-inductor"},
    }
    limited["streams"] = {**limited["streams"], "lite_pointnet_causal": lite, "rpctcn_vgg16": vgg}
    limited["matmul"] = {**_FAKE["matmul"], "int8_torch_gops": 250.0}
    times = {"onnx_int8": {"1": 100.0, "8": 77.5}, "torch_int8": {"1": 124.0, "8": 150.0}}
    record = goals.goals_record({**limited, "int8": {"vgg16": {"ms_per_frame": times}}})
    assert record["onnxruntime_limited"] is False and "not onnxruntime" in record["note"]
    fp32 = record["lite_stream_fp32_fps"]
    assert fp32["value"] == 31.0 and fp32["kernels"] == "limited" and fp32["met"]
    assert fp32["onnxruntime_unlimited"] == {"value": 50.0, "label": "onnxruntime fp32"}
    assert record["lite_stream_int8_fps"]["kernels"] == "onnxruntime unlimited"  # int8 runs in onnxruntime
    assert record["lite_stream_int8_fps"]["torch_only"] is None
    int8_vgg = record["vgg16_stream_int8_fps"]
    assert (int8_vgg["value"], int8_vgg["kernels"], int8_vgg["met"]) == (9.0, "limited", False)
    assert int8_vgg["onnxruntime_unlimited"]["value"] == 12.0
    # torch's int8 VGG16: 15.5 GOP in 124 ms (batch 1, its fastest) = 125 GOP/s over torch's 250 GOP/s
    fraction = record["vgg16_extract_int8_fraction_int8_peak"]
    assert fraction["value"] == pytest.approx(0.5) and fraction["kernels"] == "limited"
    assert fraction["onnxruntime_unlimited"]["value"] == pytest.approx(0.5)  # 200 over 400 GOP/s
    text = tables.goals_table(record)
    assert "onnxruntime, unlimited" in text and "| 50.0 fps (onnxruntime fp32) |" in text


def test_vgg16_extraction_runs_int8_and_reads_it_against_the_int8_gemm_rate(tmp_path, monkeypatch):
    monkeypatch.setattr(vgg16, "RPCTCN_VGG16", TINY_RGB)
    out = vgg16.vgg16_extraction(batch=2, repeats=1, size=32, precision="int8", int8_cache_dir=tmp_path)
    assert out["precision"] == "int8" and list(out["runs"]) == ["32", "int8"]
    assert 0 <= out["relative_feature_difference"] < 0.2 and list(tmp_path.glob("timm-*.onnx"))
    rates = {"fp32_gflops": 1.0, "int8_gops": out["gflops"] * 4}
    assert suite.fraction_of_peak(out, rates) == pytest.approx(0.25)
