"""model.members: a deep ensemble of (fusion, head) pairs over shared encoders, trained member by member."""

from __future__ import annotations

import pytest
import torch

from forcevision import pipeline
from forcevision.eval import load_checkpoint
from forcevision.models.estimator import ForceEstimator

ENC, FUS, HEAD = {"s": {"name": "state"}}, {"name": "attention", "d_model": 16, "n_heads": 2}, {"name": "tcn"}


def _members(est: ForceEstimator, features: dict) -> torch.Tensor:
    return torch.stack([head(fusion(est._standardised(features))) for fusion, head in est.member_pairs()], -1)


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
            compose(["experiment=state_tcn_liver", "debug=fast", "model.members=2", "train_mode=end_to_end"])
        )


def test_training_gives_each_member_its_own_loss(compose):
    """The gradient a member gets is its own error's, whatever the others predict (not the mean's error)."""
    cfg = compose(["experiment=state_tcn_liver", "debug=fast", "model.members=2"])
    module = pipeline.assemble(cfg).module
    module.train()
    batch = {
        "features": {slot: torch.randn(6, 15, d) for slot, d in module.estimator.out_dims.items()},
        "force": torch.randn(6) * 10,
        "frame": torch.arange(6),
        "t": torch.arange(6),
        "recording": torch.zeros(6, dtype=torch.long),
    }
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
    from forcevision.inference import TorchBackend
    from forcevision.stream import StreamingPredictor, recording_frame
    from tests.conftest import window_module_forces

    cfg = compose(
        [
            "experiment=state_tcn_liver",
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
    result = bench.ensemble_head_cost(members=(1, 2), repeats=1)
    assert set(result) == {"1", "2"} and result["1"]["stream_ratio"] == 1.0
    assert all(v["stream_head_ms"] > 0 and v["train_step_ms"] > 0 for v in result.values())
