"""``precision: auto`` (forcevision.utils.precision): bf16 exactly where the device computes it natively, else
fp32, pinned for each kind of CPU by faking what the CPU reports; the keys that accept it, and the errors
that name the key. On an AVX2-only CPU torch emulates bf16 (~150× slower than fp32), so auto must say 32."""

from __future__ import annotations

import pytest
import torch

from forcevision.utils import cpu, precision

AMX_XEON = ["amx_bf16", "amx_int8", "avx512_bf16", "avx512_vnni", "avx_vnni", "avx2", "avx512f"]
EPYC_AVX512_BF16 = ["avx512_bf16", "avx512_vnni", "avx_vnni", "avx2", "avx512f"]
SKYLAKE_AVX512 = ["avx512_vnni", "avx2", "avx512f"]  # AVX-512 without a bf16 dot product
AVX2_ONLY = ["avx2"]


@pytest.fixture
def fake_cpu(monkeypatch):
    """``fake_cpu(flags, capability)``: the CPU reports these flags and torch dispatches to ``capability``."""
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)

    def fake(flags: list[str], capability: str | None) -> None:
        monkeypatch.setattr(cpu, "cpu_flags", lambda *_: list(flags))
        monkeypatch.setattr(cpu, "cpu_capability", lambda: capability)

    return fake


@pytest.mark.parametrize(
    ("flags", "capability", "expected"),
    [
        (AMX_XEON, "AVX512", "bf16"),  # Sapphire Rapids and later: AMX tiles
        (EPYC_AVX512_BF16, "AVX512", "bf16"),  # Zen 4/5: VDPBF16PS (measured here: 3.4× fp32 at 1024²)
        (AVX2_ONLY, "AVX2", "32"),  # Zen 2/3, older Xeons: bf16 emulated
        (SKYLAKE_AVX512, "AVX512", "32"),  # AVX-512 but no bf16 instruction
        (EPYC_AVX512_BF16, "AVX2", "32"),  # ATEN_CPU_CAPABILITY=avx2: torch's kernels run AVX2
        (AMX_XEON, None, "32"),  # a torch that cannot say what it dispatches to
        ([], "DEFAULT", "32"),  # ARM, or no /proc/cpuinfo
    ],
)
def test_auto_is_bf16_only_where_the_cpu_runs_it_natively(fake_cpu, flags, capability, expected):
    fake_cpu(flags, capability)
    assert cpu.native_bf16() is (expected == "bf16")
    assert precision.auto_precision("cpu") == expected
    assert precision.resolve_precision("auto", "cpu") == expected
    assert precision.resolve_precision("AUTO", torch.device("cpu")) == expected


@pytest.mark.parametrize(
    ("limit", "expected"),
    [
        ("AVX2", "32"),
        ("avx512_core", "32"),
        ("AVX512_CORE_BF16", "bf16"),
        ("AVX512_CORE_AMX", "bf16"),
        ("ALL", "bf16"),
    ],
)
def test_a_onednn_isa_limit_below_bf16_makes_auto_fp32(fake_cpu, monkeypatch, limit, expected):
    fake_cpu(AMX_XEON, "AVX512")
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", limit)
    assert cpu.onednn_isa_limit() == limit.upper()
    assert precision.auto_precision("cpu") == expected


@pytest.mark.parametrize(("available", "bf16", "expected"), [(True, True, "bf16"), (True, False, "32")])
def test_auto_on_cuda_asks_the_gpu(monkeypatch, fake_cpu, available, bf16, expected):
    fake_cpu(AVX2_ONLY, "AVX2")  # the CPU does not decide for the GPU
    monkeypatch.setattr(torch.cuda, "is_available", lambda: available)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: bf16)
    assert precision.resolve_precision("auto", "cuda") == expected
    assert precision.resolve_precision("auto", "cuda:1") == expected
    assert precision.resolve_precision("auto", "auto") == expected  # device auto → the GPU here


def test_auto_on_cuda_without_a_gpu_and_on_other_devices_is_fp32(monkeypatch, fake_cpu):
    fake_cpu(AMX_XEON, "AVX512")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert precision.resolve_precision("auto", "cuda") == "32"
    assert precision.resolve_precision("auto", "auto") == "bf16"  # device auto → this CPU
    assert precision.resolve_precision("auto", "mps") == "32"


def test_names_resolve_to_canonical_ones_int8_passes_through_and_a_bad_one_names_the_key():
    for alias, canonical in [("32", "32"), ("fp32", "32"), ("32-true", "32"), ("bf16-mixed", "bf16")]:
        assert precision.resolve_precision(alias) == canonical
    assert precision.resolve_precision(32) == "32"
    assert precision.resolve_precision("INT8") == "int8"  # the caller runs it (quantisation) or refuses it
    with pytest.raises(
        ValueError, match=r"^extract\.precision: unknown precision 'fp16'; valid: auto, 32, bf16"
    ):
        precision.resolve_precision("fp16", key="extract.precision")
    with pytest.raises(ValueError, match=r"^precision\.rgb: 'int8' is not run by torch autocast"):
        precision.torch_precision("int8", key="precision.rgb")
    with pytest.raises(ValueError, match=r"^extract\.precision: unknown precision 'auto'; valid: 32, bf16"):
        precision.canonical_precision("auto")  # what a cache key or checkpoint holds is always resolved


def test_cpu_flags_are_read_from_cpuinfo(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text(
        "processor\t: 0\nflags\t\t: fpu avx2 avx512f avx512_bf16 sse4_2\n\nprocessor\t: 1\nflags\t: fpu\n"
    )
    assert cpu.cpu_flags(info) == ["avx512_bf16", "avx2", "avx512f"]  # in REPORTED_FLAGS order, first CPU
    assert cpu.cpu_flags(tmp_path / "absent") == []


def test_the_machine_record_says_what_auto_is_here(fake_cpu):
    fake_cpu(EPYC_AVX512_BF16, "AVX512")
    record = cpu.machine_record()
    assert (record["cpu_flags"], record["native_bf16"], record["precision_auto"]) == (
        EPYC_AVX512_BF16,
        True,
        "bf16",
    )
    assert "bf16 native (auto → bf16)" in cpu.machine_line(record)
    fake_cpu(AVX2_ONLY, "AVX2")
    record = cpu.machine_record()
    assert (record["native_bf16"], record["precision_auto"]) == (False, "32")
    assert f"{record['cpu']} (AVX2), bf16 emulated (auto → 32)" in cpu.machine_line(record)


def test_the_feature_cache_keys_the_resolved_precision(fake_cpu, monkeypatch, tmp_path):
    import numpy as np

    from forcevision.data import features
    from forcevision.data.frames import PointCloudSpec
    from forcevision.models.estimator import ForceEstimator
    from forcevision.synth.generate import generate_recordings

    recs = generate_recordings("liver", n_recordings=1, frames=8, rgb_size=32, depth_size=24)
    model = {"encoders": {"state": {"name": "state"}}, "fusion": {"name": "concat"},
             "temporal": {"name": "single_frame"}}  # fmt: skip
    estimator, points = ForceEstimator(**model), PointCloudSpec()
    keys: list[str] = []
    real_key = features.FeatureCache.encoder_key

    def spy(config, encoder, points, precision, *rest, **kwargs):  # the precision the key is made of
        keys.append(precision)
        return real_key(config, encoder, points, precision, *rest, **kwargs)

    monkeypatch.setattr(features.FeatureCache, "encoder_key", staticmethod(spy))
    cache = features.FeatureCache(tmp_path / "cache")
    for flags, capability, resolved in [(AVX2_ONLY, "AVX2", "32"), (EPYC_AVX512_BF16, "AVX512", "bf16")]:
        fake_cpu(flags, capability)
        features.extract_features(
            estimator,
            recs,
            {0: np.arange(8)},
            points,
            device="cpu",
            precision="auto",
            progress=False,
            cache=cache,
        )
        assert keys[-1] == resolved  # never "auto": the same key on another CPU would mean other features
    enc = estimator.encoder_slots()["state"]
    assert real_key({"name": "state"}, enc, points, "32") != real_key({"name": "state"}, enc, points, "bf16")


def test_the_config_keys_accept_auto_and_a_bad_value_names_the_key(compose, fake_cpu):
    from forcevision.data.features import extract_precision
    from forcevision.runner.assemble import assemble

    fake_cpu(AVX2_ONLY, "AVX2")
    cfg = compose(["extract.precision=auto", "extract.device=cpu"])
    assert extract_precision(cfg.extract) == "32"
    fake_cpu(AMX_XEON, "AVX512")
    assert extract_precision(cfg.extract) == "bf16"
    assert (
        extract_precision({"precision": None, "device": "cpu"}, fallback="bf16") == "bf16"
    )  # the checkpoint's
    assert compose([]).extract.precision == "32"  # training's default: the same numbers on every CPU
    with pytest.raises(
        ValueError, match=r"extract\.precision: unknown precision 'fp16'; valid: auto, 32, bf16"
    ):
        assemble(compose(["extract.precision=fp16"]))  # before any data is generated


def test_the_stream_backend_resolves_auto_per_slot_and_names_a_bad_slot_value(fake_cpu):
    from forcevision.inference.backends import TorchBackend
    from forcevision.lit.module import ForceLitModule

    model = {"encoders": {"state": {"name": "state"}}, "fusion": {"name": "concat"},
             "temporal": {"name": "single_frame"}}  # fmt: skip
    module = ForceLitModule(model=model)
    fake_cpu(AVX2_ONLY, "AVX2")
    assert TorchBackend(module, precision="auto").precisions == {"state": "32"}
    fake_cpu(EPYC_AVX512_BF16, "AVX512")
    assert TorchBackend(module, precision={"state": "auto"}).precisions == {"state": "bf16"}
    with pytest.raises(ValueError, match=r"^precision\.state: unknown precision 'fp16'; valid: auto"):
        TorchBackend(module, precision={"state": "fp16"})
    with pytest.raises(ValueError, match=r"^precision: unknown precision 'fp16'; valid: auto"):
        TorchBackend(module, precision="fp16")


def test_a_record_made_under_kernel_limits_says_so(monkeypatch):
    from forcevision.utils.cpu import kernel_limits, machine_line, machine_record

    for var in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA", "MKL_ENABLE_INSTRUCTIONS"):
        monkeypatch.delenv(var, raising=False)
    assert kernel_limits() == {} and "limited" not in machine_line(machine_record())
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")
    monkeypatch.setenv("MKL_ENABLE_INSTRUCTIONS", "AVX2")
    record = machine_record()
    assert record["kernel_limits"] == {"ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}
    line = machine_line(record)
    assert "kernels limited by ONEDNN_MAX_CPU_ISA=AVX2 MKL_ENABLE_INSTRUCTIONS=AVX2" in line
    assert "(onnxruntime not: it reads the CPU's flags)" in line  # MLAS ignores these limits
