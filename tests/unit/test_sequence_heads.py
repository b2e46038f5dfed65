"""Sequence mode of the temporal heads: ``forward_sequence`` equals the head on every window (eval mode)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from torch import Tensor, nn

from forcevision.models.base import TemporalHead
from forcevision.models.estimator import ForceEstimator
from forcevision.registry import TEMPORAL_HEADS

REPO = Path(__file__).resolve().parents[2]
D = 12

HEAD_CONFIGS = {
    "tcn": {"name": "tcn"},
    "tcn_custom": {
        "name": "tcn",
        "window": 13,
        "proj_dim": 24,
        "channels": [8, 16, 4],
        "kernels": [5, 4, 2],
        "hidden": 40,
        "dropout": 0.3,
    },
    "tcn_causal": {"name": "tcn", "causal": True},
    "tcn_causal_even": {"name": "tcn", "causal": True, "window": 10, "channels": [6], "kernels": [4]},
    "lstm": {"name": "lstm", "hidden": 16, "proj_dim": 8},
    "lstm_causal_bidirectional": {"name": "lstm", "hidden": 8, "causal": True, "bidirectional": True},
    "single_frame": {"name": "single_frame", "hidden": [16, 8], "dropout": 0.2},
}


def _head(cfg: dict, in_dim: int = D) -> TemporalHead:
    """The head in eval mode, BatchNorm running statistics randomised (so BN is not the identity)."""
    head = TEMPORAL_HEADS.build(cfg, config_key="model.temporal", in_dim=in_dim)
    for m in head.modules():
        if isinstance(m, nn.BatchNorm1d):
            m.running_mean.normal_()
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.normal_()
    return head.eval()


def _per_window(head: TemporalHead, x: Tensor) -> Tensor:
    """The head's forward on each window of ``x`` in turn: ``[B, L − rf + 1]``."""
    w = head.receptive_field
    return torch.stack([head(x[:, j : j + w]) for j in range(x.shape[1] - w + 1)], dim=1)


@pytest.mark.parametrize("name", sorted(HEAD_CONFIGS))
def test_forward_sequence_equals_every_window(name: str) -> None:
    torch.manual_seed(0)
    head = _head(HEAD_CONFIGS[name])
    x = torch.randn(2, head.receptive_field + 25, D)
    with torch.no_grad():
        sequence = head.forward_sequence(x)
        expected = _per_window(head, x)
    assert sequence.shape == (2, 26)
    torch.testing.assert_close(sequence, expected, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match=f"at least {head.receptive_field} frames"):
        head.forward_sequence(x[:, : head.receptive_field - 1])


def test_tcn_sequence_mode_is_convolutional_in_eval_and_windows_in_training() -> None:
    """Eval: one pass (no window is ever formed); training: the windows, as BatchNorm sees them."""
    torch.manual_seed(0)
    head = _head({"name": "tcn", "window": 11, "channels": [8, 8], "kernels": [3, 3], "proj_dim": 16})
    x = torch.randn(1, 40, D)
    calls: list[tuple[int, ...]] = []
    hook = head.proj.register_forward_hook(lambda _m, inp, _o: calls.append(tuple(inp[0].shape)))
    with torch.no_grad():
        head.forward_sequence(x)
        assert calls == [(1, 40, D)]  # each frame projected once
        head.train()
        torch.testing.assert_close(head.forward_sequence(x), head.forward_clip(x), rtol=0, atol=0)
    hook.remove()


def test_causal_tcn_window_and_past_only() -> None:
    torch.manual_seed(0)
    head = _head({"name": "tcn", "causal": True})
    assert (head.receptive_field, head.lookbehind, head.lookahead) == (15, 14, 0)
    x = torch.randn(1, 30, D)
    with torch.no_grad():
        base = head.forward_sequence(x)  # column j is frame j + 14
        changed = x.clone()
        changed[:, 20:] += torch.randn(1, 10, D)
        out = head.forward_sequence(changed)
    torch.testing.assert_close(out[:, :6], base[:, :6], rtol=0, atol=0)  # frames 14..19 see no change
    assert torch.all(out[:, 6:] != base[:, 6:])
    with pytest.raises(ValueError, match="'causal' must be true or false"):
        TEMPORAL_HEADS.build({"name": "tcn", "causal": "yes"}, config_key="model.temporal", in_dim=D)


class _WindowOnly(TemporalHead):
    """A head with only the window contract (as a plugin might be): the mean of its window, projected."""

    receptive_field = 5
    lookahead = 2

    def __init__(self, in_dim: int) -> None:
        super().__init__()
        self.lin = nn.Linear(in_dim, 1)

    def forward(self, x: Tensor) -> Tensor:
        assert x.shape[1] == self.receptive_field
        return self.lin(x.mean(dim=1)).squeeze(-1)


@pytest.mark.parametrize("temporal", ["tcn", "tcn_causal", "lstm", "single_frame", "window_only"])
def test_estimator_forward_sequence_equals_head_on_each_window(temporal: str) -> None:
    torch.manual_seed(0)
    est = ForceEstimator(
        encoders={"state": {"name": "state"}},
        fusion={"name": "concat"},
        temporal=HEAD_CONFIGS.get(temporal, {"name": "single_frame"}),
    )
    if temporal == "window_only":
        est.temporal = _WindowOnly(int(est.fusion.out_dim))
    est.eval()
    d = est.out_dims["state"]
    est.standardisers["state"].set_statistics(torch.randn(d), torch.rand(d) + 0.5)
    features = {"state": torch.randn(2, 40, d)}
    w = int(est.temporal.receptive_field)
    with torch.no_grad():
        sequence = est.forward_sequence(features)
        expected = torch.stack(
            [est.head({"state": features["state"][:, j : j + w]}) for j in range(40 - w + 1)], dim=1
        )
    assert sequence.shape == (2, 40 - w + 1)
    torch.testing.assert_close(sequence, expected, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match=r"no features for encoder slot\(s\) \['state'\]"):
        est.forward_sequence({})
    with pytest.raises(ValueError, match=f"at least {w} frames"):
        est.forward_sequence({"state": torch.randn(1, w - 1, d)})


def test_bench_reports_speedup_and_equality_without_timing_asserts() -> None:
    spec = importlib.util.spec_from_file_location("sequence_head", REPO / "bench" / "sequence_head.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    threads = torch.get_num_threads()
    try:
        result = bench.sequence_head_speed(frames=60, in_dim=32, repeats=1)
    finally:
        torch.set_num_threads(threads)
    assert result["speedup"] > 0 and result["max_abs_diff"] < 1e-5
