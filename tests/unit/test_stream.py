"""Streaming prediction: frame by frame equals the offline sequence and the per-window module, one encode
per frame and slot, clear errors for what a frame or the predictor lacks, and the command line."""

from __future__ import annotations

import copy
import csv

import lightning as L
import numpy as np
import pytest
import torch
from torch import nn
from torch.utils.data import DataLoader

from forcevision.cli.stream import main
from forcevision.data.datasets import WindowDataset, collate_windows
from forcevision.data.deformation import estimate_rest_depth
from forcevision.data.store import write_store
from forcevision.data.windows import WindowSpec
from forcevision.inference.backends import InferenceBackend, TorchBackend, frame_to_inputs, recording_features
from forcevision.inference.stream import StreamingPredictor, recording_frame
from forcevision.lit.module import ForceLitModule
from forcevision.synth.generate import generate_recordings
from tests.conftest import window_module_forces

POINTS = {"n": 64, "sampling": "stride", "centring": "reference", "displacement": False}
ENCODERS = {
    "depth": {"name": "depth_cnn", "out_dim": 4, "width": 4},
    "points": {"name": "pointnet", "out_dim": 8, "transforms": False},
    "state": {"name": "state"},
}
TCN = {"name": "tcn", "window": 15, "proj_dim": 16, "channels": [8, 8], "kernels": [7, 3], "hidden": 12}
HEADS = {"centred": TCN, "causal": {**TCN, "causal": True}}


def _module(temporal: dict, encoders: dict | None = None) -> ForceLitModule:
    """A small untrained module with non-trivial standardisers and BatchNorm statistics."""
    torch.manual_seed(0)
    module = ForceLitModule(
        model={"encoders": encoders or ENCODERS, "fusion": {"name": "concat"}, "temporal": temporal},
        targets={"mean": 1.5, "std": 4.0, "max_abs_force": 60.0},
        provenance={"points": POINTS},
    )
    est = module.estimator
    for slot, d in est.out_dims.items():
        est.standardisers[slot].set_statistics(torch.randn(d) * 0.1, torch.rand(d) + 0.5)
    for m in est.temporal.modules():
        if isinstance(m, nn.BatchNorm1d):
            m.running_mean.normal_()
            m.running_var.uniform_(0.5, 2.0)
    return module.eval()


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One torch thread: batch-1 steps on a loaded 2-core machine slow down ~30× when threads contend."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def recording():
    return generate_recordings(n_recordings=1, frames=40, rgb_size=32, depth_size=24)[0]


def _stream(predictor: StreamingPredictor, recording) -> list:
    return [predictor.push(recording_frame(recording, i)) for i in range(len(recording))]


@pytest.mark.parametrize(("head", "lookahead"), [("centred", 7), ("causal", 0)])
def test_stream_equals_offline_sequence_and_per_window_module(head: str, lookahead: int, recording) -> None:
    module = _module(HEADS[head])
    backend = TorchBackend(module)
    assert isinstance(backend, InferenceBackend)
    assert (backend.lookbehind, backend.lookahead) == (14 - lookahead, lookahead)
    predictor = StreamingPredictor(
        backend, intrinsics=recording.intrinsics, depth_scale=recording.depth_scale, meta=recording.meta
    )
    assert predictor.waits_for == lookahead and predictor.receptive_field == 15
    calls = {slot: [] for slot in backend.slots}
    hooks = [
        enc.register_forward_hook(lambda _m, inp, _o, s=slot: calls[s].append(inp[0].shape[0]))
        for slot, enc in module.estimator.encoders.items()
    ]
    outputs = _stream(predictor, recording)
    for h in hooks:
        h.remove()
    assert {slot: (len(c), sum(c)) for slot, c in calls.items()} == {s: (40, 40) for s in backend.slots}
    assert outputs[:14] == [None] * 14  # the first output arrives with the 15th frame …
    first = outputs[14]
    assert first.frame == 14 - lookahead and first.latency_ms > 0  # … for frame 7 (centred) or 14 (causal)
    assert first.timing.total_ms >= first.timing.encode_ms + first.timing.head_ms
    frames = [p.frame for p in outputs[14:]]
    assert frames == list(range(14 - lookahead, 40 - lookahead))
    streamed = torch.tensor([p.force for p in outputs[14:]])

    sequence = backend.sequence(recording_features(backend, recording))
    assert sequence.shape == (26,)
    torch.testing.assert_close(streamed, sequence, rtol=0, atol=1e-5)

    spec = WindowSpec(backend.lookbehind, backend.lookahead)
    dataset = WindowDataset(
        [recording], [(0, spec.targets(len(recording)))], spec, module.estimator.input_keys, backend.points
    )
    windows, window_frames = [], []
    with torch.no_grad():
        for batch in DataLoader(dataset, batch_size=8, collate_fn=collate_windows):
            windows.append(module(batch))
            window_frames += batch["frame"].tolist()
    assert window_frames == frames
    torch.testing.assert_close(streamed, torch.cat(windows), rtol=0, atol=1e-5)


def test_deformation_histogram_streams_like_the_window_module(recording) -> None:
    """A rest-depth input (the histogram of depth − rest depth) streams the per-window module's forces."""
    rec = copy.copy(recording)
    rec.rest_depth = estimate_rest_depth(rec.depth)
    module = _module(TCN, {"deformation": {"name": "deformation_histogram"}, "state": {"name": "state"}})
    backend = TorchBackend(module)
    predictor = StreamingPredictor(
        backend, depth_scale=rec.depth_scale, meta=rec.meta, rest_depth=rec.rest_depth
    )
    streamed = torch.tensor([p.force for p in _stream(predictor, rec)[14:]])
    windows = window_module_forces(module, rec)
    assert len(streamed) == len(windows) == 26
    torch.testing.assert_close(streamed, windows, rtol=0, atol=1e-5)


def test_reset_starts_a_new_stream(recording) -> None:
    predictor = StreamingPredictor(TorchBackend(_module(HEADS["causal"])), intrinsics=recording.intrinsics)
    first = [p and (p.frame, p.force) for p in _stream(predictor, recording)]
    assert predictor.pushed == 40
    predictor.reset()
    assert predictor.pushed == 0 and predictor.last_timing is None
    assert [p and (p.frame, p.force) for p in _stream(predictor, recording)] == first


def test_bf16_channels_last_backend_streams_close_to_float32(recording) -> None:
    module = _module(HEADS["causal"])
    reference = TorchBackend(module).sequence(recording_features(TorchBackend(module), recording))
    backend = TorchBackend(module, precision="bf16", channels_last=True)
    outputs = _stream(StreamingPredictor(backend, intrinsics=recording.intrinsics), recording)
    streamed = torch.tensor([p.force for p in outputs[14:]])
    torch.testing.assert_close(streamed, reference, rtol=0.05, atol=0.05)
    with pytest.raises(ValueError, match=r"^precision: unknown precision 'fp8'; valid: auto, 32, bf16"):
        TorchBackend(module, precision="fp8")


def test_missing_inputs_are_named(recording) -> None:
    backend = TorchBackend(_module(HEADS["causal"]))
    predictor = StreamingPredictor(backend, intrinsics=recording.intrinsics)
    frame = recording_frame(recording, 0)
    with pytest.raises(ValueError, match=r"frame: no 'depth' entry.*read \['depth', 'points', 'state'\]"):
        predictor.push({k: v for k, v in frame.items() if k != "depth"})
    with pytest.raises(ValueError, match=r"frame: no 'state' entry"):
        predictor.push({"rgb": frame["rgb"], "depth": frame["depth"]})
    with pytest.raises(ValueError, match=r"frame\['depth'\]: expected \[H, W\]"):
        predictor.push({**frame, "depth": frame["depth"][None]})
    assert predictor.pushed == 0  # nothing was buffered by the failed pushes
    with pytest.raises(ValueError, match="intrinsics: the checkpoint's encoders read"):
        StreamingPredictor(backend)
    with pytest.raises(ValueError, match="lookahead: the checkpoint's head needs 0 future frame"):
        StreamingPredictor(backend, lookahead=7, intrinsics=recording.intrinsics)
    deformation = {"deformation": {"name": "depth_cnn", "input": "deformation", "out_dim": 4, "width": 4}}
    rest_model = TorchBackend(_module({"name": "single_frame", "hidden": [4]}, deformation))
    with pytest.raises(ValueError, match=r"rest_depth: the checkpoint's encoders read \['deformation'\]"):
        StreamingPredictor(rest_model)
    rest = recording.depth[:10].max(axis=0)
    out = StreamingPredictor(rest_model, rest_depth=rest).push(frame)
    assert out is not None and out.frame == 0


def test_frame_to_inputs_matches_the_training_preprocessing(recording) -> None:
    from forcevision.data.frames import PointCloudSpec, frame_inputs

    keys = ["rgb", "depth", "points", "state"]
    spec = PointCloudSpec(**POINTS)
    got = frame_to_inputs(
        recording_frame(recording, 5), spec, None, keys, intrinsics=recording.intrinsics, depth_scale=0.001
    )
    expected = frame_inputs(recording, np.array([5]), keys, spec)
    assert sorted(got) == sorted(keys)
    for key in keys:
        assert got[key].shape[0] == 1 and got[key].dtype == torch.from_numpy(expected[key]).dtype
        np.testing.assert_array_equal(got[key].numpy(), expected[key])
    with pytest.raises(ValueError, match=r"frame\['rgb'\]: expected uint8 \[H, W, 3\]"):
        frame_to_inputs({"rgb": recording.rgb[0].astype(np.float32)}, None, None, ["rgb"])


def test_cli_replays_a_store_and_writes_stream_csv(tmp_path, capsys) -> None:
    rec = generate_recordings(n_recordings=1, frames=24, rgb_size=32, depth_size=24)[0]
    store = write_store(rec, tmp_path / "stores" / rec.name)
    module = _module(HEADS["centred"])
    trainer = L.Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
    )
    trainer.strategy.connect(module)
    ckpt = tmp_path / "model.ckpt"
    trainer.save_checkpoint(ckpt)

    run_dir = tmp_path / "run"
    args = [
        f"ckpt_path={ckpt}",
        f"source={tmp_path / 'stores'}",
        "realtime=false",
        f"hydra.run.dir={run_dir}",
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "p50" in out and "p99" in out and "fps" in out and "waits for 7 future frame" in out
    with open(run_dir / "stream.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["frame", "force", "latency_ms"]
    assert [int(r["frame"]) for r in rows] == list(range(7, 17))
    backend = TorchBackend(module)
    from forcevision.data.loading import load_recordings

    stored = load_recordings({"root": str(store)})[0]
    offline = backend.sequence(recording_features(backend, stored))
    streamed = torch.tensor([float(r["force"]) for r in rows])
    torch.testing.assert_close(streamed, offline, rtol=1e-5, atol=1e-5)

    assert main([*args[:2], "max_frames=16", "lookahead=0", f"hydra.run.dir={run_dir}"]) == 1
    assert "lookahead: the checkpoint's head needs 7 future frame(s)" in capsys.readouterr().err
    assert main(["--help"]) == 0
    assert "ckpt_path: ???" in capsys.readouterr().out
