"""model.members: a deep ensemble of (fusion, head) pairs over shared encoders, trained member by member."""

from __future__ import annotations

import csv

import pytest
import torch

from forcevision.inference.checkpoint import load_checkpoint
from forcevision.models.estimator import ForceEstimator
from forcevision.runner import pipeline

ENC, FUS, HEAD = {"s": {"name": "state"}}, {"name": "attention", "d_model": 16, "n_heads": 2}, {"name": "tcn"}


def _members(est: ForceEstimator, features: dict) -> torch.Tensor:
    return torch.stack([head(fusion(est._standardised(features))) for fusion, head in est.member_pairs()], -1)


def _training_module_and_batch(compose, overrides: list[str], n: int):
    """A state_tcn ensemble module in training mode and a batch of ``n`` random cached-feature windows."""
    module = pipeline.assemble(compose(["model=state_tcn", "debug=fast", *overrides])).module
    module.train()
    batch = {
        "features": {slot: torch.randn(n, 15, d) for slot, d in module.estimator.out_dims.items()},
        "force": torch.randn(n) * 10,
        "frame": torch.arange(n),
        "t": torch.arange(n),
        "recording": torch.zeros(n, dtype=torch.long),
    }
    return module, batch


def test_one_member_is_the_plain_model_and_more_start_from_their_own_weights():
    torch.manual_seed(3)
    plain = ForceEstimator(ENC, FUS, HEAD, seed=0)
    torch.manual_seed(3)
    one = ForceEstimator(ENC, FUS, HEAD, seed=0, members=1)
    torch.manual_seed(3)
    three = ForceEstimator(ENC, FUS, HEAD, seed=0, members=3)
    assert one.state_dict().keys() == plain.state_dict().keys()
    assert all(torch.equal(v, plain.state_dict()[k]) for k, v in one.state_dict().items())
    # the first member is the plain model's pair (same RNG draws), the others differ from it
    for k, v in plain.temporal.state_dict().items():
        assert torch.equal(three.temporal.state_dict()[k], v)
    firsts = [next(iter(head.parameters())) for _, head in three.member_pairs()]
    assert (
        len(firsts) == 3 and not torch.equal(firsts[0], firsts[1]) and not torch.equal(firsts[1], firsts[2])
    )


def test_every_path_gives_the_members_mean():
    torch.manual_seed(0)
    est = ForceEstimator(ENC, FUS, HEAD, seed=0, members=3).eval()
    d = est.out_dims["s"]
    windows = {"s": torch.randn(4, 15, d)}
    with torch.no_grad():
        members = _members(est, windows)
        torch.testing.assert_close(est.head(windows), members.mean(-1))
        torch.testing.assert_close(est.member_outputs({"features": windows}), members)
        torch.testing.assert_close(est.head_outputs(windows)["force"], members.mean(-1))
        sequence = {"s": torch.randn(2, 40, d)}
        per_window = torch.stack(
            [est.head({"s": sequence["s"][:, j : j + 15]}) for j in range(40 - 15 + 1)], dim=1
        )
        torch.testing.assert_close(est.forward_sequence(sequence), per_window, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(members[:, 0], members[:, 1])  # the members really differ


def test_bad_members_are_clear_errors(compose):
    with pytest.raises(ValueError, match="model.members: expected a positive integer, got 0"):
        ForceEstimator(ENC, FUS, HEAD, members=0)
    with pytest.raises(ValueError, match="model.members=2: an ensemble needs model.uncertainty=none"):
        ForceEstimator(ENC, FUS, HEAD, members=2, uncertainty="gaussian")
    with pytest.raises(ValueError, match="model.members=2 needs train_mode=staged"):
        pipeline.run(
            compose(["model=state_tcn", "debug=fast", "model.members=2", "train_mode=end_to_end"])
        )


def test_training_gives_each_member_its_own_loss(compose):
    """The gradient a member gets is its own error's, whatever the others predict (not the mean's error)."""
    module, batch = _training_module_and_batch(compose, ["model.members=2"], 6)
    loss, pred, _ = module._normalised_loss(batch)
    loss.backward()
    grads = [p.grad.clone() for p in module.estimator.temporal.parameters()]
    module.zero_grad()
    members = module.estimator.member_outputs(batch)
    target = (batch["force"] - module.target_mean) / module.target_std
    (module.loss_fn(members[:, 0], target) / 2).backward()  # member 0's own loss, half the mean of two
    for got, own in zip(grads, (p.grad for p in module.estimator.temporal.parameters()), strict=True):
        torch.testing.assert_close(got, own)
    torch.testing.assert_close(pred, members.mean(-1).detach() * module.target_std + module.target_mean)


def test_an_ensemble_trains_checkpoints_and_streams_as_one_model(compose):
    from forcevision.inference.backends import TorchBackend
    from forcevision.inference.stream import StreamingPredictor, recording_frame
    from tests.conftest import window_module_forces

    cfg = compose(
        [
            "model=state_tcn",
            "debug=fast",
            "trainer.fast_dev_run=false",
            "trainer.max_epochs=2",
            "data.synthetic.frames=200",
            "model.members=3",
        ]
    )
    metrics = pipeline.run(cfg)
    module = load_checkpoint(pipeline.run_output_dir(cfg) / "checkpoints" / "best.ckpt")
    assert module.estimator.members == 3 and len(module.estimator.more_members) == 2
    assert metrics["test"]["mae"] > 0
    with open(pipeline.run_output_dir(cfg) / "predictions.csv") as f:
        rows = list(csv.DictReader(f))
    spread = [float(r["member_std"]) for r in rows]  # the members' disagreement per frame, in newtons
    assert len(spread) == len(rows) > 0 and all(s >= 0 for s in spread) and max(spread) > 0
    rec = pipeline.assemble(cfg).datamodule.recordings[0]
    stream = StreamingPredictor(TorchBackend(module))
    streamed = [p.force for i in range(60) if (p := stream.push(recording_frame(rec, i))) is not None]
    assert len(streamed) == 60 - 14  # one force per frame once the 15-frame window is full
    reference = window_module_forces(module, rec)[: len(streamed)]
    torch.testing.assert_close(torch.tensor(streamed), reference.float(), rtol=1e-4, atol=1e-3)


def test_the_ensemble_bench_reports_each_member_count_beside_one():
    import importlib.util

    from tests.conftest import REPO

    spec = importlib.util.spec_from_file_location("ensemble_head", REPO / "bench" / "ensemble_head.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    for head in bench.HEADS:
        result = bench.ensemble_head_cost(members=(1, 2), repeats=1, head=head)
        assert set(result) == {"1", "2"} and result["1"]["stream_ratio"] == 1.0
        assert all(v["stream_head_ms"] > 0 and v["train_step_ms"] > 0 for v in result.values())


def test_block_bootstrap_counts_are_poisson_per_block_and_member():
    """Counts depend on (seed, member, recording, block) only, and over many blocks they are Poisson(1)."""
    from forcevision.lit.bootstrap import block_bootstrap_counts

    frames = torch.arange(200_000)
    recording = torch.zeros_like(frames)
    counts = block_bootstrap_counts(7, 3, recording, frames, block=1)
    assert counts.shape == (200_000, 3) and counts.dtype == torch.float32
    for k in range(3):  # Poisson(1): mean 1, variance 1, P(0) = e^-1
        c = counts[:, k]
        assert abs(c.mean().item() - 1) < 0.01 and abs(c.var().item() - 1) < 0.02
        assert abs((c == 0).float().mean().item() - 0.3679) < 0.005
    assert (counts[:, 0] != counts[:, 1]).float().mean() > 0.5  # members resample independently
    # one count per block of 15 frames, the same for every window whose centre lies in it, in every call
    blocks = block_bootstrap_counts(7, 2, torch.zeros(60, dtype=torch.long), torch.arange(60), block=15)
    assert torch.equal(
        blocks, block_bootstrap_counts(7, 2, torch.zeros(60, dtype=torch.long), torch.arange(60), 15)
    )
    assert all(torch.equal(blocks[i], blocks[15 * (i // 15)]) for i in range(60))
    other_seed = block_bootstrap_counts(8, 2, recording[:3000], frames[:3000], block=1)
    other_rec = block_bootstrap_counts(7, 2, recording[:3000] + 1, frames[:3000], block=1)
    assert not torch.equal(other_seed, counts[:3000, :2]) and not torch.equal(other_rec, counts[:3000, :2])


def test_member_bootstrap_weights_each_members_loss_by_its_own_counts(compose):
    """A member's training gradient is its own count-weighted error: windows it did not draw give it none."""
    module, batch = _training_module_and_batch(compose, ["model.members=2", "member_bootstrap=1"], 40)
    counts = module._bootstrap_counts(batch, 2)
    assert (counts == 0).any() and (counts[:, 0] != counts[:, 1]).any()
    loss, _, _ = module._normalised_loss(batch, weighted=True)
    members = module.estimator.member_outputs(batch)
    target = ((batch["force"] - module.target_mean) / module.target_std)[:, None]
    torch.testing.assert_close(
        loss, ((members - target) ** 2 * counts).mean() + 1e-3 * module.estimator.extra_loss()
    )
    # validation (weighted=False) and evaluation see the plain loss of the mean
    plain, _, _ = module._normalised_loss(batch)
    torch.testing.assert_close(plain, ((members - target) ** 2).mean() + 1e-3 * module.estimator.extra_loss())


def test_member_bootstrap_needs_an_ensemble_and_a_block_length(compose):
    with pytest.raises(ValueError, match="member_bootstrap=15 resamples .* model.members=1"):
        pipeline.run(compose(["model=state_tcn", "debug=fast", "member_bootstrap=15"]))
    with pytest.raises(ValueError, match="member_bootstrap: expected null or a positive number of frames"):
        pipeline.run(
            compose(["model=state_tcn", "debug=fast", "model.members=2", "member_bootstrap=0"])
        )
    metrics = pipeline.run(
        compose(["model=state_tcn", "debug=fast", "model.members=2", "member_bootstrap=15"])
    )
    assert metrics["test"]["mae"] > 0
