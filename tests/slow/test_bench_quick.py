"""The whole inference benchmark runs end to end (quick sizes) and writes every acceptance key."""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.slow

KEYS = (
    "extract_speedup",
    "sequence_head_speedup",
    "sequence_head_max_abs_diff",
    "stream_fps_lite_pointnet_causal",
    "stream_fps_rpctcn_vgg16",
    "stream_fps_dh_tcn_causal",
    # the best stream's latency (arrival → force) beside its throughput, and the best without a pipeline
    *(
        f"stream_{what}_{name}"
        for name in ("lite_pointnet_causal", "rpctcn_vgg16", "dh_tcn_causal")
        for what in ("fps_p99", "latency_ms", "latency_ms_p99", "latency_fps", "fps_sequential")
    ),
    "vgg16_fraction_of_matmul_peak",
    "onnx_max_abs_diff",
)


def test_quick_bench_writes_every_key(tmp_path):
    from forcevision.cli.bench import main

    out = tmp_path / "bench.json"
    assert main(["quick=true", f"out={out}", f"hydra.run.dir={tmp_path / 'run'}"]) == 0
    result = json.loads(out.read_text())
    for key in KEYS:
        assert isinstance(result[key], float) and result[key] > 0, key
    machine = result["machine"]  # the CPU a number came from is recorded beside it
    assert machine["cpu"] and machine["cpu_capability"] and machine["threads"] >= 1 and machine["torch"]
    assert machine["precision_auto"] in ("32", "bf16") and isinstance(machine["cpu_flags"], list)
    # the bench's own wall time, and where it went
    assert result["wall_time_s"] > 0 and set(result["section_wall_s"]) >= {
        "matmul",
        "vgg16",
        "streams",
        "onnx",
    }
    # VGG16 against the matmul rate of the precision it ran at (auto), both matmul rates measured
    assert result["vgg16"]["precision"] == machine["precision_auto"]
    assert result["matmul_fp32_gflops"] > 0 and result["matmul_bf16_gflops"] > 0
    assert result["sequence_head_max_abs_diff"] <= 1e-5 and result["onnx_max_abs_diff"] <= 1e-4
    lite = result["streams"]["lite_pointnet_causal"]["configs"]
    piped = [run for run in lite.values() if run.get("pipeline")]
    # the same backends as the sequential stream they pipeline; only the stages' thread counts may move
    # the kernels' sums (0.0 in the runs so far)
    assert piped and all(run["difference_to_sequential"]["relative_to_spread"] <= 1e-3 for run in piped)
    # the deformation histogram streams from the recording's rest depth; onnxruntime gives torch's forces
    dh = result["streams"]["dh_tcn_causal"]["configs"]
    assert dh["onnxruntime fp32"]["difference_to_first"]["relative_to_spread"] <= 1e-3
