"""Staged step (a): encoders fine-tuned on per-frame regression of the training frames, then frozen."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forcevision.cli.train import run
from forcevision.data.frames import PointCloudSpec
from forcevision.models.encoders.state import StateEncoder
from forcevision.runner.assemble import assemble
from forcevision.runner.finetune import finetune_encoders, per_frame_targets
from forcevision.synth.generate import generate_recordings


@pytest.fixture(scope="module")
def recordings():
    kw = dict(
        n_recordings=2, frames=160, rgb_size=32, depth_size=24, noise=False, rest_fraction=0.1, elastic=True
    )
    return generate_recordings("liver", **kw)


def test_per_frame_targets_merges_pairs_per_recording():
    merged = per_frame_targets([(0, np.array([5, 3])), (1, np.array([2])), (0, np.array([3, 9]))])
    assert {k: v.tolist() for k, v in merged.items()} == {0: [3, 5, 9], 1: [2]}


def test_finetuning_learns_from_training_frames_only_and_freezes(recordings, monkeypatch):
    frames = np.arange(10, 150)
    train = {r: frames[frames % 5 != 0] for r in (0, 1)}  # interleaved: the test is the mechanism, not
    val = {r: frames[(frames % 5 == 0) & (frames < 100)] for r in (0, 1)}  # generalisation; test: 100-150
    seen: list[tuple[int, int]] = []
    import forcevision.runner.finetune as ft

    real = ft._FramesWithForce.__getitem__

    def spy(self, i):
        item = real(self, i)
        seen.append((int(item["recording"]), int(item["frame"])))
        return item

    monkeypatch.setattr(ft._FramesWithForce, "__getitem__", spy)
    torch.manual_seed(0)
    enc = StateEncoder(fields=[0, 1, 2], hidden=[32])
    before = [p.detach().clone() for p in enc.parameters()]
    summary = finetune_encoders(
        {"state": enc},
        recordings,
        train,
        val,
        PointCloudSpec(),
        ["state"],
        epochs=60,
        lr=1e-2,
        patience=60,
        batch_size=32,
        accelerator="cpu",
        progress=False,
    )
    allowed = {(r, int(f)) for part in (train, val) for r, idx in part.items() for f in idx}
    assert not any((r, f) in allowed for r in (0, 1) for f in range(100, 150, 5))
    assert seen and set(seen) <= allowed  # test frames are never read
    assert any(not torch.equal(a, b) for a, b in zip(before, enc.parameters(), strict=True))
    assert not any(p.requires_grad for p in enc.parameters()) and enc.frozen and not enc.training
    val_forces = np.concatenate([recordings[r].target[idx] for r, idx in val.items()])
    train_forces = np.concatenate([recordings[r].target[idx] for r, idx in train.items()])
    median_mae = float(np.abs(val_forces - np.median(train_forces)).mean())
    assert summary["state"]["best_val_mae"] < 0.8 * median_mae  # elastic: the tip position predicts the force


def test_unknown_slot_is_an_error_naming_the_key(recordings):
    with pytest.raises(ValueError, match="finetune.slots: no encoder slot 'rgb'"):
        finetune_encoders(
            {"state": StateEncoder()}, recordings, {0: np.arange(5)}, {}, PointCloudSpec(), ["rgb"]
        )


def test_run_with_finetuning_records_it_and_checkpoints_the_tuned_encoder(compose):
    over = [
        "model=state_tcn",
        "debug=fast",
        "logger=csv",
        "model.encoders.state.hidden=[8]",
        "finetune.slots=[state]",
        "finetune.epochs=1",
    ]
    fresh = assemble(compose(over[:-2])).module
    metrics = run(compose(over))
    assert set(metrics["finetune"]) == {"state"} and metrics["finetune"]["state"]["epochs"] >= 0
    tuned = assemble(compose(over)).module
    a = fresh.estimator.encoders["state"].state_dict()
    b = tuned.estimator.encoders["state"].state_dict()
    assert any(not torch.equal(a[k], b[k]) for k in a)  # fine-tuned weights, not the seed's initialisation


def test_finetuning_is_a_staged_step(compose):
    cfg = compose(
        ["model=state_tcn", "debug=fast", "train_mode=end_to_end", "finetune.slots=[state]"]
    )
    with pytest.raises(ValueError, match="finetune.slots"):
        assemble(cfg)
