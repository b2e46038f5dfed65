"""ONNX export of a checkpoint: one graph per encoder slot and one head graph agree with torch, the manifest
says what they read, and OnnxBackend's encode → head equals the module's forward on the same windows."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import lightning as L
import pytest
import torch
from omegaconf import OmegaConf

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from forcevision.cli.export import main  # noqa: E402 - after the skips
from forcevision.config.app import logging_restored  # noqa: E402
from forcevision.inference.export import ExportCheckError, ExportError, export_checkpoint  # noqa: E402
from forcevision.inference.onnx_backend import MANIFEST, OnnxBackend, ort_session  # noqa: E402
from forcevision.inference.onnx_ops import onnx_symbolics  # noqa: E402
from forcevision.lit.module import ForceLitModule  # noqa: E402

TOL = 1e-4
POINTS_DEPTH = {
    "encoders": {"points": {"name": "pointnet"}, "depth": {"name": "depth_cnn", "out_dim": 32}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 15},
}
#: timm encoder whose 48×48 frames are resized (antialiased) to 32×32 inside the graph; LSTM head
RGB = {
    "encoders": {"rgb": {"name": "efficientnet_lite0", "pretrained": False, "input_size": 32}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "lstm", "window": 5, "hidden": 32, "layers": 1, "proj_dim": 32},
}


def save_checkpoint(path: Path, model: dict, provenance: dict | None = None) -> ForceLitModule:
    """An untrained module with non-trivial statistics, saved as a Lightning checkpoint (as training does)."""
    torch.manual_seed(0)
    module = ForceLitModule(
        model=model, targets={"mean": 1.5, "std": 4.0, "max_abs_force": 60.0}, provenance=provenance
    )
    for slot, dim in module.estimator.out_dims.items():
        module.estimator.standardisers[slot].set_statistics(torch.rand(dim), 0.5 + torch.rand(dim))
    trainer = L.Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
    )
    trainer.strategy.connect(module)
    trainer.save_checkpoint(path)
    return module.eval()


def run_cli(args: list[str]) -> int:
    with logging_restored():
        return main(args)


@pytest.fixture(scope="module")
def points_depth(tmp_path_factory):
    """The points + depth model, exported through the command line."""
    root = tmp_path_factory.mktemp("export")
    ckpt = root / "model.ckpt"
    module = save_checkpoint(ckpt, POINTS_DEPTH, provenance={"points": {"n": 256, "sampling": "stride"}})
    out = root / "onnx"
    code = run_cli([f"ckpt_path={ckpt}", f"out={out}", "shapes.depth=[1,24,24]", "runs=2", "threads=1"])
    assert code == 0
    return module, ckpt, out


def windows(generator: torch.Generator, b: int = 2, t: int = 15) -> dict[str, torch.Tensor]:
    depth = torch.rand(b, t, 1, 24, 24, generator=generator) * 0.2 + 0.05
    depth[torch.rand(depth.shape, generator=generator) < 0.1] = 0.0
    return {"points": torch.rand(b, t, 256, 3, generator=generator) * 2 - 1, "depth": depth}


def test_manifest_lists_slots_window_checkpoint_and_checks(points_depth):
    _, ckpt, out = points_depth
    manifest = json.loads((out / MANIFEST).read_text())
    assert {s: i["modality"] for s, i in manifest["slots"].items()} == {"points": "points", "depth": "depth"}
    assert (manifest["lookbehind"], manifest["lookahead"], manifest["receptive_field"]) == (7, 7, 15)
    assert manifest["slots"]["points"]["input"] == {
        "name": "points",
        "shape": ["N", 256, 3],
        "traced_shape": [256, 3],
        "dtype": "float32",
    }
    assert manifest["slots"]["depth"]["input"]["shape"] == ["N", 1, 24, 24]
    assert manifest["head"]["inputs"]["points"]["shape"] == ["B", 15, 512]
    assert manifest["points"] == {"n": 256, "sampling": "stride"}
    assert (
        manifest["checkpoint"]["path"] == str(ckpt.resolve()) and len(manifest["checkpoint"]["sha256"]) == 64
    )
    assert manifest["versions"]["torch"] == torch.__version__ and manifest["versions"]["onnxruntime"]
    assert manifest["target"] == {"mean": 1.5, "std": 4.0, "unit": "N"}
    for graph in [*manifest["slots"].values(), manifest["head"]]:
        assert (out / graph["file"]).is_file()
        assert graph["onnx_max_abs_diff"] <= TOL
        assert graph["ort_vs_torch_latency_ratio"] > 0
    assert not list(out.glob(".*.tmp"))  # written via temporary names, all renamed
    umask = os.umask(0)
    os.umask(umask)
    for path in out.iterdir():  # the mode a plain open() gives (a lab's group can read them)
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path


def test_encoder_and_head_graphs_match_torch_on_random_inputs(points_depth):
    module, _, out = points_depth
    backend = OnnxBackend(out, threads=1)
    gen = torch.Generator().manual_seed(3)
    batch = windows(gen, b=4, t=1)
    with torch.no_grad():
        for slot in ("points", "depth"):
            frames = batch[slot][:, 0]
            expected = module.estimator.encode_frames(slot, frames)
            assert (backend.encode(slot, frames) - expected).abs().max() <= TOL
        feats = {s: torch.randn(3, 15, d, generator=gen) for s, d in module.estimator.out_dims.items()}
        expected = module.estimator.head(feats) * module.target_std + module.target_mean
    assert (backend.head(feats) - expected).abs().max() <= TOL


def test_backend_encode_then_head_equals_the_module_forward(points_depth):
    module, _, out = points_depth
    backend = OnnxBackend(out)
    assert backend.slots == {"points": "points", "depth": "depth"}
    assert (backend.lookbehind, backend.lookahead) == (7, 7)
    batch = windows(torch.Generator().manual_seed(5))
    b, t = batch["depth"].shape[:2]
    feats = {
        slot: backend.encode(slot, batch[m].reshape(b * t, *batch[m].shape[2:])).reshape(b, t, -1)
        for slot, m in backend.slots.items()
    }
    force = backend.head(feats)
    with torch.no_grad():
        expected = module(batch)
    assert force.shape == (b,) and (force - expected).abs().max() <= TOL


def test_backend_rejects_frames_of_another_shape_or_dtype(points_depth):
    _, _, out = points_depth
    backend = OnnxBackend(out)
    with pytest.raises(ValueError, match=r"shapes\.depth"):
        backend.encode("depth", torch.rand(2, 1, 32, 32))
    with pytest.raises(ValueError, match="float32"):
        backend.encode("points", torch.zeros(2, 256, 3, dtype=torch.int64))
    with pytest.raises(KeyError, match="unknown encoder slot 'rgb'"):
        backend.encode("rgb", torch.zeros(1, 3, 8, 8, dtype=torch.uint8))
    with pytest.raises(KeyError, match="missing slot"):
        backend.head({"points": torch.zeros(1, 15, 512)})
    with pytest.raises(FileNotFoundError, match=MANIFEST):
        OnnxBackend(out.parent)


def test_a_failed_check_raises_and_leaves_no_manifest(points_depth, tmp_path):
    _, ckpt, _ = points_depth
    out, shapes = tmp_path / "onnx", {"depth": [1, 24, 24]}
    manifest = export_checkpoint(ckpt, out, shapes=shapes, check=False)
    assert manifest["check"] is None and (out / MANIFEST).is_file()
    with pytest.raises(ExportCheckError, match=r"encoder slot 'points'.*max \|diff\| = .* > tolerance 0"):
        export_checkpoint(ckpt, out, shapes=shapes, tolerance=0.0, runs=1, threads=1)
    assert not (out / MANIFEST).exists()  # the earlier manifest no longer describes the graphs there


def test_rgb_timm_encoder_with_antialiased_resize_and_lstm_head(tmp_path):
    ckpt = tmp_path / "rgb.ckpt"
    module = save_checkpoint(ckpt, RGB)
    manifest = export_checkpoint(ckpt, tmp_path / "onnx", shapes={"rgb": [3, 48, 48]}, runs=1, threads=1)
    rgb = manifest["slots"]["rgb"]
    assert rgb["input"] == {
        "name": "rgb",
        "shape": ["N", 3, 48, 48],
        "traced_shape": [3, 48, 48],
        "dtype": "uint8",
    }
    assert rgb["onnx_max_abs_diff"] <= TOL and manifest["head"]["onnx_max_abs_diff"] <= TOL
    backend = OnnxBackend(tmp_path / "onnx", threads=1)
    frames = torch.randint(
        0, 256, (2, 5, 3, 48, 48), dtype=torch.uint8, generator=torch.Generator().manual_seed(1)
    )
    force = backend.head({"rgb": backend.encode("rgb", frames.reshape(10, 3, 48, 48)).reshape(2, 5, -1)})
    with torch.no_grad():
        assert (force - module({"rgb": frames})).abs().max() <= TOL
    assert (manifest["lookbehind"], manifest["lookahead"]) == (2, 2)
    with pytest.raises(ExportError, match="encoder slot 'rgb'.*antialiased resizing needs opset=18"):
        export_checkpoint(ckpt, tmp_path / "opset17", opset=17, shapes={"rgb": [3, 48, 48]}, check=False)


def test_deformation_histogram_exports_and_matches_torch(tmp_path):
    """The histogram's linear binning (element-wise ops and a sum) is a plain ONNX graph."""
    model = {
        "encoders": {"deformation": {"name": "deformation_histogram"}},
        "fusion": {"name": "concat"},
        "temporal": {"name": "tcn", "window": 15},
    }
    ckpt = tmp_path / "dh.ckpt"
    module = save_checkpoint(ckpt, model)
    manifest = export_checkpoint(
        ckpt, tmp_path / "onnx", shapes={"deformation": [2, 24, 24]}, runs=1, threads=1
    )
    assert manifest["slots"]["deformation"]["onnx_max_abs_diff"] <= TOL
    backend = OnnxBackend(tmp_path / "onnx", threads=1)
    g = torch.Generator().manual_seed(2)
    disp = torch.randn(30, 1, 24, 24, generator=g) * 0.01  # metres: ±1 cm, across the bins
    frames = torch.cat([disp, (torch.rand(30, 1, 24, 24, generator=g) > 0.2).float()], dim=1)
    features = backend.encode("deformation", frames)
    with torch.no_grad():
        assert (features - module.estimator.encoders["deformation"](frames)).abs().max() <= 1e-6
        force = backend.head({"deformation": features.reshape(2, 15, -1)})
        assert (force - module({"deformation": frames.reshape(2, 15, 2, 24, 24)})).abs().max() <= TOL


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # the TorchScript exporter's notice
def test_nanmedian_graph_matches_torch_on_even_counts_and_empty_rows(tmp_path):
    class Median(torch.nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.nanmedian(x, dim=1).values

    x = torch.tensor(
        [
            [3.0, 1.0, float("nan"), 2.0, 4.0],  # even count: the lower median, 2
            [float("nan")] * 5,  # none valid: NaN
            [float("nan"), 5.0, float("nan"), float("nan"), float("nan")],
            [1.0, 1.0, 9.0, 0.5, -2.0],
        ]
    )
    path = tmp_path / "median.onnx"
    with onnx_symbolics(17):
        torch.onnx.export(
            Median(),
            (x,),
            str(path),
            input_names=["x"],
            dynamic_axes={"x": {0: "N"}},
            opset_version=17,
            dynamo=False,
        )
    (got,) = ort_session(path, threads=1).run(None, {"x": x.numpy()})
    assert torch.allclose(torch.from_numpy(got), Median()(x), equal_nan=True)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize(
    ("size", "out"), [((3, 3), (7, 7)), ((15, 20), (7, 7)), ((5, 9), (2, 3)), ((4, 6), (1, 1))]
)
def test_adaptive_average_pooling_to_any_size_exports(tmp_path, size, out):
    """VGG16's 7 × 7 pool after frames that are not multiples of 224 (the exporter's own rule refuses)."""
    pool = torch.nn.AdaptiveAvgPool2d(out)
    path = tmp_path / "pool.onnx"
    with onnx_symbolics(18):
        torch.onnx.export(
            pool, (torch.randn(2, 4, *size),), str(path), input_names=["x"], dynamic_axes={"x": {0: "N"}},
            opset_version=18, dynamo=False,
        )  # fmt: skip
    x = torch.randn(3, 4, *size)
    (got,) = ort_session(path, threads=1).run(None, {"x": x.numpy()})
    assert (torch.from_numpy(got) - pool(x)).abs().max() <= 1e-6


def test_bad_format_missing_checkpoint_and_bad_opset_are_named(points_depth, tmp_path, capsys):
    _, ckpt, _ = points_depth
    assert run_cli([f"ckpt_path={ckpt}", f"out={tmp_path / 'x'}", "format=tflite"]) == 1
    assert "format: unknown export format 'tflite'; valid: onnx" in capsys.readouterr().err
    assert run_cli([f"ckpt_path={tmp_path / 'absent.ckpt'}", f"out={tmp_path / 'x'}"]) == 1
    assert f"ckpt_path: '{tmp_path / 'absent.ckpt'}' is not a file" in capsys.readouterr().err
    with pytest.raises(ValueError, match="opset: expected an ONNX opset ≥ 17"):
        export_checkpoint(ckpt, tmp_path / "x", opset=16)
    assert not (tmp_path / "x").exists()


def test_help_lists_the_export_options(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run_cli(["--help"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("usage: python -m forcevision export ")
    for option in ("ckpt_path: ???", "format: onnx", "out: ???", "opset:", "check:", "runs:", "shapes:"):
        assert option in text
    assert list(tmp_path.iterdir()) == []


def test_slot_backends_mix_onnx_and_torch_and_equal_the_module(points_depth):
    from forcevision.inference.backends import SlotBackends, TorchBackend
    from forcevision.inference.replay import stream_backend

    module, _, out = points_depth
    torch_backend = TorchBackend(module)
    mixed = SlotBackends({"points": OnnxBackend(out, spinning=False)}, head=torch_backend)
    assert mixed.slots == torch_backend.slots and (mixed.lookbehind, mixed.lookahead) == (7, 7)
    batch = windows(torch.Generator().manual_seed(6))
    b, t = batch["depth"].shape[:2]
    feats = {
        slot: mixed.encode(slot, batch[m].reshape(b * t, *batch[m].shape[2:])).reshape(b, t, -1)
        for slot, m in mixed.slots.items()
    }
    with torch.no_grad():
        expected = module(batch)
    assert (mixed.head(feats) - expected).abs().max() <= TOL
    with pytest.raises(ValueError, match=r"unknown encoder slot\(s\) \['rgb'\]"):
        SlotBackends({"rgb": torch_backend}, head=torch_backend)
    other = TorchBackend(save_checkpoint(out.parent / "other.ckpt", RGB))
    with pytest.raises(ValueError, match="disagree on slots or window"):
        SlotBackends({}, head=torch_backend, default=other)
    # the stream's choice of backend from its config
    cfg = OmegaConf.create({"precision": None, "channels_last": False, "threads": 1, "onnx": str(out)})
    assert isinstance(stream_backend(module, OmegaConf.merge(cfg, {"onnx_slots": None})), OnnxBackend)
    chosen = stream_backend(module, OmegaConf.merge(cfg, {"onnx_slots": ["points"]}))
    assert isinstance(chosen, SlotBackends) and isinstance(chosen._encoders["points"], OnnxBackend)
    assert isinstance(chosen._encoders["depth"], TorchBackend) and isinstance(chosen._head, TorchBackend)
    with pytest.raises(ValueError, match=r"onnx_slots: unknown slot\(s\) \['rgb'\]"):
        stream_backend(module, OmegaConf.merge(cfg, {"onnx_slots": ["rgb"]}))


def test_the_image_change_slot_exports_uint8_frame_and_rest_image_pairs(tmp_path):
    """rgb_change: the frame and its rest image as one uint8 [N, 6, H, W] input; the difference is in the graph."""
    model = {**RGB, "encoders": {"rgb": {**RGB["encoders"]["rgb"], "input": "rgb_change"}}}
    ckpt = tmp_path / "change.ckpt"
    module = save_checkpoint(ckpt, model)
    manifest = export_checkpoint(
        ckpt, tmp_path / "onnx", shapes={"rgb_change": [6, 48, 48]}, runs=1, threads=1
    )
    slot = manifest["slots"]["rgb"]
    assert slot["input"]["shape"] == ["N", 6, 48, 48] and slot["input"]["dtype"] == "uint8"
    assert slot["onnx_max_abs_diff"] <= TOL
    backend = OnnxBackend(tmp_path / "onnx", threads=1)
    frames = torch.randint(
        0, 256, (2, 5, 6, 48, 48), dtype=torch.uint8, generator=torch.Generator().manual_seed(3)
    )
    force = backend.head({"rgb": backend.encode("rgb", frames.reshape(10, 6, 48, 48)).reshape(2, 5, -1)})
    with torch.no_grad():
        assert (force - module({"rgb_change": frames})).abs().max() <= TOL


def test_an_ensemble_exports_as_one_head_graph_of_the_members_mean(tmp_path):
    """model.members=3: the head graph holds every member and gives their mean, as the torch module does."""
    model = {
        "encoders": {"deformation": {"name": "deformation_histogram"}},
        "fusion": {"name": "attention", "d_model": 16, "n_heads": 2},
        "temporal": {"name": "tcn", "window": 15},
        "members": 3,
    }
    ckpt = tmp_path / "ensemble.ckpt"
    module = save_checkpoint(ckpt, model)
    manifest = export_checkpoint(
        ckpt, tmp_path / "onnx", shapes={"deformation": [2, 24, 24]}, runs=1, threads=1
    )
    assert manifest["head"]["onnx_max_abs_diff"] <= TOL
    backend = OnnxBackend(tmp_path / "onnx", threads=1)
    features = {"deformation": torch.rand(4, 15, module.estimator.out_dims["deformation"])}
    with torch.no_grad():
        members = module.estimator.member_outputs({"features": features})
        expected = members.mean(-1) * module.target_std + module.target_mean
        assert not torch.allclose(members[:, 0], members[:, 1])
        assert (backend.head(features) - expected).abs().max() <= TOL
