"""``precision: int8``: a statically quantised image encoder keeps the fp32 features within a loose bound, its
graph is cached and keyed by weights and calibration frames, a missing onnxruntime names the extra, and
evaluation and the stream run a trained checkpoint with int8 image encoders. Bounds are loose on purpose
(int8 kernels differ between CPUs): a relative feature difference ≤ 0.1, an MAE within 50% of fp32's."""

from __future__ import annotations

import builtins
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import Tensor, nn

pytest.importorskip("onnxruntime.quantization")

from forcevision.data.features import FeatureCache, extract_features  # noqa: E402
from forcevision.data.frames import PointCloudSpec  # noqa: E402
from forcevision.inference import int8  # noqa: E402
from forcevision.inference.int8 import Int8Options, quantize_image_encoder, relative_difference  # noqa: E402
from forcevision.inference.int8_slots import calibration_sample, split_precision  # noqa: E402

#: what no CPU's int8 kernels should exceed for a small conv net (measured here: about 0.01)
FEATURE_BOUND = 0.1
#: a small timm image encoder (470 k parameters) that the registry builds: its 32×32 frames are not resized
TINY_TIMM = {"name": "timm", "arch": "test_resnet", "pretrained": False, "input_size": 32}


class TinyImageEncoder(nn.Module):
    """A small seeded conv net with an image encoder's contract: uint8 ``[N, 3, H, W]`` → ``[N, 16]``."""

    input_key = "rgb"
    out_dim = 16
    component_name = "tiny"

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        torch.manual_seed(seed)
        self.net = nn.Sequential(
            nn.Conv2d(3, 8, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(8, 16, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x.float() / 255.0)


def _frames(n: int, seed: int = 0) -> Tensor:
    """Smooth images (gradients plus a blob) with noise: closer to camera frames than pure noise."""
    gen = torch.Generator().manual_seed(seed)
    yy, xx = torch.meshgrid(torch.linspace(0, 1, 32), torch.linspace(0, 1, 32), indexing="ij")
    base = torch.stack([xx, yy, (xx + yy) / 2])[None] * 180
    blob = torch.rand(n, 3, 1, 1, generator=gen) * 60
    noise = torch.rand(n, 3, 32, 32, generator=gen) * 15
    return (base + blob + noise).clamp(0, 255).to(torch.uint8)


def test_int8_features_stay_close_to_fp32_and_keep_the_call_contract(tmp_path):
    enc = TinyImageEncoder().eval()
    runner = quantize_image_encoder(enc, _frames(16), tmp_path)
    held_out = _frames(12, seed=1)
    with torch.no_grad():
        reference = enc(held_out).numpy()
    got = runner(held_out)
    assert got.dtype == torch.float32 and tuple(got.shape) == (12, 16)
    assert relative_difference(got.numpy(), reference) <= FEATURE_BOUND
    assert runner.info["within_tolerance"] and runner.info["float_convs"] == 0
    assert runner(held_out[:0]).shape == (0, 16)
    with pytest.raises(ValueError, match="calibration frames' shape"):
        runner(torch.zeros(1, 3, 16, 16, dtype=torch.uint8))


def test_the_quantised_graph_is_cached_and_keyed_by_weights_and_calibration(tmp_path, monkeypatch):
    enc, frames = TinyImageEncoder().eval(), _frames(8)
    first = quantize_image_encoder(enc, frames, tmp_path)
    assert first.path.is_file() and first.path.with_suffix(".json").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no work folder left behind

    def no_build(*_args, **_kwargs):
        raise AssertionError("a cached graph was quantised again")

    with monkeypatch.context() as patch:
        patch.setattr(int8, "_build", no_build)
        again = quantize_image_encoder(enc, frames.clone(), tmp_path)
    assert again.path == first.path and again.cache_token == first.cache_token
    other_frames = quantize_image_encoder(enc, _frames(8, seed=2), tmp_path)
    other_weights = quantize_image_encoder(TinyImageEncoder(seed=1).eval(), frames, tmp_path)
    other_options = quantize_image_encoder(enc, frames, tmp_path, options=Int8Options(reduce_range=True))
    tokens = {r.cache_token for r in (first, other_frames, other_weights, other_options)}
    assert len(tokens) == 4 and len(list(tmp_path.glob("*.onnx"))) == 4


def test_a_missing_onnxruntime_names_the_extra(monkeypatch):
    real_import = builtins.__import__

    def without_onnxruntime(name, *args, **kwargs):
        if name.startswith("onnxruntime"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without_onnxruntime)
    with pytest.raises(ImportError, match=r"pip install 'forcevision\[onnx\]'"):
        quantize_image_encoder(TinyImageEncoder().eval(), _frames(4))


def test_int8_is_for_image_encoders_and_the_other_slots_run_fp32():
    slots = {"rgb": "rgb", "points": "points"}
    assert split_precision("int8", slots) == ("32", ["rgb"])
    assert split_precision("bf16", slots) == ("bf16", [])
    assert split_precision({"rgb": "int8", "points": "bf16"}, slots) == (
        {"rgb": "32", "points": "bf16"},
        ["rgb"],
    )
    with pytest.raises(ValueError, match=r"precision\.points: int8 quantises image encoders"):
        split_precision({"points": "int8"}, slots)
    with pytest.raises(ValueError, match="only image encoders"):
        quantize_image_encoder(nn.Linear(3, 4), _frames(2))
    frames = {0: np.arange(100), 1: np.arange(50)}
    spread, again = calibration_sample(frames, 30), calibration_sample(frames, 30)
    assert [len(spread[0]), len(spread[1])] == [20, 10]
    assert all(np.array_equal(spread[r], again[r]) for r in frames)  # deterministic


def test_the_feature_cache_keys_int8_features_by_their_graph(tmp_path):
    """extract_features runs a replacement runner for its slot, and the cache key names int8 and the graph."""
    from forcevision.models.estimator import ForceEstimator
    from forcevision.synth.generate import generate_recordings

    rec = generate_recordings(n_recordings=1, frames=20, rgb_size=32, depth_size=24)[0]
    est = ForceEstimator(
        encoders={"rgb": TINY_TIMM},
        fusion={"name": "concat"},
        temporal={"name": "tcn", "window": 3, "channels": [4], "kernels": [3]},
    )
    enc = est.encoder_slots()["rgb"]
    frames = {0: np.arange(20)}
    calibration = torch.from_numpy(np.ascontiguousarray(rec.rgb[::2].transpose(0, 3, 1, 2)))
    runner = quantize_image_encoder(enc, calibration, tmp_path / "int8")
    cache = FeatureCache(tmp_path / "features")
    args = (est, [rec], frames, PointCloudSpec())
    fp32 = extract_features(*args, progress=False, cache=cache)[0]["rgb"]
    got = extract_features(*args, progress=False, cache=cache, replacements={"rgb": runner})[0]["rgb"]
    assert np.allclose(got[:4], runner(calibration[:2].new_tensor(rec.rgb[:4].transpose(0, 3, 1, 2))).numpy())
    assert relative_difference(got, fp32) <= FEATURE_BOUND
    config = est.encoder_configs["rgb"]
    keys = {
        cache.encoder_key(config, enc, PointCloudSpec(), "32"),
        cache.encoder_key(config, enc, PointCloudSpec(), "32", runner.cache_token),
        cache.encoder_key(config, enc, PointCloudSpec(), "32", "another graph"),
    }
    assert len(keys) == 3 and len(list((tmp_path / "features").iterdir())) == 2


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A tiny RGB-TCN (timm test_resnet on 64×64 frames, one epoch): its checkpoint, trained on fp32 features."""
    from forcevision.cli.train import run as train_run
    from tests.conftest import compose_train

    root = tmp_path_factory.mktemp("int8-train")
    overrides = [
        "model=rgb_tcn",
        "model/encoder@model.encoders.rgb=timm",
        "model.encoders.rgb.arch=test_resnet",
        "model.encoders.rgb.pretrained=false",
        "model.encoders.rgb.input_size=64",
        "debug=fast",
        "trainer.fast_dev_run=false",
        "trainer.max_epochs=1",
        "logger=none",
        f"paths.cache_dir={root / 'cache'}",
    ]
    train_run(compose_train(overrides, root / "train"))
    return root


DATA = ["data.synthetic.n_recordings=1", "data.synthetic.frames=64", "data.synthetic.rgb_size=64"]
DATA += ["data.synthetic.depth_size=48", "quiet=true"]


@pytest.mark.slow  # trains a tiny RGB-TCN, then two evaluations: ~8 s on an idle 2-core machine, ~30 s loaded
def test_eval_with_int8_scores_a_checkpoint_trained_on_fp32_features(trained):
    """python -m forcevision eval extract.precision=int8 on a checkpoint trained on fp32 features: metrics
    finite and near fp32's; the int8 graph is calibrated on the training frames and kept in the cache."""
    from forcevision.cli import eval as fv_eval
    from tests.conftest import compose_train

    ckpt, cache = trained / "train" / "checkpoints" / "best.ckpt", trained / "cache"
    common = [f"ckpt_path={ckpt}", *DATA, f"paths.cache_dir={cache}"]
    fp32 = fv_eval.run(compose_train(common, trained / "eval32", "eval"))
    got = fv_eval.run(compose_train([*common, "extract.precision=int8"], trained / "eval8", "eval"))
    assert fp32["extract_precision"] == "32" and got["extract_precision"] == "int8"
    assert list((cache / "int8").glob("timm-*.onnx"))  # calibrated on training frames, kept
    for split in ("val", "test"):
        mae, reference = got[split]["mae"], fp32[split]["mae"]
        assert math.isfinite(mae) and abs(mae - reference) <= 0.5 * reference + 0.5


def test_the_stream_runs_the_image_slot_int8(tmp_path):
    """stream_backend: precision=int8 runs the rgb slot as an int8 graph calibrated on the replayed recording
    (the head and the other slots in torch), with forces close to fp32's."""
    from forcevision.inference.backends import SlotBackends
    from forcevision.inference.replay import stream_backend
    from forcevision.inference.stream import StreamingPredictor, recording_frame
    from forcevision.lit.module import ForceLitModule
    from forcevision.synth.generate import generate_recordings
    from tests.conftest import compose_train

    torch.manual_seed(0)
    module = ForceLitModule(
        model={
            "encoders": {"rgb": TINY_TIMM},
            "fusion": {"name": "concat"},
            "temporal": {"name": "tcn", "window": 3, "channels": [8], "kernels": [3]},
        },
        targets={"mean": 1.5, "std": 4.0, "max_abs_force": 60.0},
        provenance={"points": {"n": 64}, "extract_precision": "32"},
    ).eval()
    rec = generate_recordings(n_recordings=1, frames=12, rgb_size=32, depth_size=24)[0]
    base = ["ckpt_path=x", "source=x", "int8_calibration_frames=8", f"int8_cache_dir={tmp_path}"]
    forces, features = {}, {}
    frames = torch.from_numpy(np.ascontiguousarray(rec.rgb.transpose(0, 3, 1, 2)))
    for precision in ("32", "int8"):
        cfg = compose_train([*base, f"precision={precision}"], tmp_path / "stream", "stream")
        backend = stream_backend(module, cfg, rec)
        assert isinstance(backend, SlotBackends) == (precision == "int8")
        predictor = StreamingPredictor(backend)
        out = [predictor.push(recording_frame(rec, i)) for i in range(len(rec))]
        forces[precision] = np.array([p.force for p in out if p is not None])
        features[precision] = backend.encode("rgb", frames).numpy()
    assert list(tmp_path.glob("timm-*.onnx"))
    assert len(forces["int8"]) == len(forces["32"]) > 0 and np.isfinite(forces["int8"]).all()
    assert relative_difference(features["int8"], features["32"]) <= FEATURE_BOUND
    assert np.abs(forces["int8"] - forces["32"]).max() <= 0.05 * 4.0  # 5% of the target std (4 N)
