"""Unit tests of the temporal heads (tcn, lstm, single_frame), built through TEMPORAL_HEADS."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from forcevision.registry import TEMPORAL_HEADS


def _build(cfg: dict, in_dim: int = 4608):
    return TEMPORAL_HEADS.build(cfg, config_key="model.temporal", in_dim=in_dim)


def _reference_tcn_param_count(in_dim: int = 4608) -> int:
    """Parameters of src/network/TCNNet.py, counted by hand (weights + biases; BN has γ and β)."""
    proj = in_dim * 256 + 256
    conv1 = 256 * 64 * 7 + 64 + 2 * 64
    conv2 = 64 * 128 * 3 + 128 + 2 * 128
    conv3 = 128 * 256 * 3 + 256 + 2 * 256
    fc1 = 1280 * 1280 + 1280
    fc2 = 1280 * 1 + 1
    return proj + conv1 + conv2 + conv3 + fc1 + fc2


def test_default_tcn_matches_reference_structure() -> None:
    tcn = _build({"name": "tcn"})
    assert tcn.receptive_field == 15 and tcn.lookahead == 7 and tcn.lookbehind == 7
    assert tcn.conv_lengths == [15, 9, 7, 5]
    n_params = sum(p.numel() for p in tcn.parameters())
    assert n_params == _reference_tcn_param_count() == 3_059_777
    convs = [m for m in tcn.modules() if isinstance(m, nn.Conv1d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size[0]) for c in convs] == [
        (256, 64, 7),
        (64, 128, 3),
        (128, 256, 3),
    ]
    linears = [m for m in tcn.modules() if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(4608, 256), (1280, 1280), (1280, 1)]


def test_tcn_intermediate_lengths_observed() -> None:
    tcn = _build({"name": "tcn"}, in_dim=8).eval()
    lengths: list[int] = []
    hooks = [
        m.register_forward_hook(lambda _m, _i, out: lengths.append(out.shape[-1]))
        for m in tcn.modules()
        if isinstance(m, nn.Conv1d)
    ]
    out = tcn(torch.randn(3, 15, 8))
    for h in hooks:
        h.remove()
    assert out.shape == (3,)
    assert lengths == [9, 7, 5]


def test_tcn_gradient_reaches_every_frame_of_window() -> None:
    torch.manual_seed(0)
    tcn = _build({"name": "tcn"}, in_dim=16).eval()
    x = torch.randn(1, 15, 16, requires_grad=True)
    tcn(x).sum().backward()
    per_frame = x.grad.abs().sum(dim=-1)[0]
    assert per_frame.shape == (15,)
    assert torch.all(per_frame > 0)


def test_tcn_wrong_window_length_errors() -> None:
    tcn = _build({"name": "tcn"}, in_dim=8)
    with pytest.raises(ValueError, match="expected a window of T=15 frames, got T=14"):
        tcn(torch.randn(2, 14, 8))
    with pytest.raises(ValueError, match="expected feature size D=8"):
        tcn(torch.randn(2, 15, 9))


def test_tcn_bad_window_errors() -> None:
    with pytest.raises(ValueError, match="window=14 is even"):
        _build({"name": "tcn", "window": 14})
    with pytest.raises(ValueError, match=r"window=9 is too short for kernels=\[7, 3, 3\].*at least 11"):
        _build({"name": "tcn", "window": 9})
    with pytest.raises(ValueError, match="equal length"):
        _build({"name": "tcn", "channels": [64, 128], "kernels": [3, 3, 3]})


def test_tcn_custom_config() -> None:
    tcn = _build(
        {"name": "tcn", "window": 11, "proj_dim": 32, "channels": [8, 16], "kernels": [5, 3], "hidden": 64},
        in_dim=12,
    )
    assert tcn.conv_lengths == [11, 7, 5]
    assert tcn.lookahead == 5
    assert tcn(torch.randn(4, 11, 12)).shape == (4,)


def test_tcn_defaults_are_plain_yaml_values() -> None:
    entry = TEMPORAL_HEADS.get("tcn")
    defaults = entry.defaults(TEMPORAL_HEADS.injected)
    assert defaults == {
        "window": 15,
        "proj_dim": 256,
        "channels": [64, 128, 256],
        "kernels": [7, 3, 3],
        "hidden": None,
        "dropout": 0.0,
        "causal": False,
    }


HEAD_CONFIGS = [
    {"name": "tcn"},
    {"name": "tcn", "window": 11, "channels": [8, 8], "kernels": [3, 3], "proj_dim": 16},
    {"name": "lstm", "hidden": 16, "proj_dim": 8},
    {"name": "lstm", "hidden": 16, "proj_dim": None, "bidirectional": True, "window": 7},
    {"name": "lstm", "hidden": 16, "causal": True, "window": 6},
    {"name": "single_frame", "hidden": [16, 8]},
]


@pytest.mark.parametrize("cfg", HEAD_CONFIGS, ids=lambda c: "-".join(f"{v}" for v in c.values()))
def test_forward_clip_equals_per_window_forward(cfg: dict) -> None:
    torch.manual_seed(0)
    d = 10
    head = _build(cfg, in_dim=d).eval()
    w = head.receptive_field
    clip = torch.randn(2, w + 6, d)
    with torch.no_grad():
        out = head.forward_clip(clip)
        assert out.shape == (2, 7)
        per_window = torch.stack([head(clip[:, j : j + w]) for j in range(7)], dim=1)
    torch.testing.assert_close(out, per_window, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match=f"at least {w} frames"):
        head.forward_clip(clip[:, : w - 1])


def test_lstm_windows() -> None:
    centred = _build({"name": "lstm", "hidden": 8}, in_dim=4)
    assert (centred.receptive_field, centred.lookahead, centred.readout_index) == (15, 7, 14)
    bi = _build({"name": "lstm", "hidden": 8, "bidirectional": True}, in_dim=4)
    assert bi.readout_index == 7
    causal = _build({"name": "lstm", "hidden": 8, "causal": True, "window": 10}, in_dim=4)
    assert (causal.receptive_field, causal.lookahead, causal.lookbehind) == (10, 0, 9)
    with pytest.raises(ValueError, match="window=10 is even"):
        _build({"name": "lstm", "window": 10}, in_dim=4)


@pytest.mark.parametrize("bidirectional", [False, True])
def test_causal_lstm_ignores_future_frames(bidirectional: bool) -> None:
    torch.manual_seed(0)
    head = _build(
        {
            "name": "lstm",
            "hidden": 8,
            "proj_dim": 6,
            "causal": True,
            "window": 5,
            "bidirectional": bidirectional,
        },
        in_dim=4,
    ).eval()
    clip = torch.randn(1, 12, 4)
    with torch.no_grad():
        base = head.forward_clip(clip)  # column j predicts frame j + 4
        changed = clip.clone()
        changed[:, 8:] += torch.randn(1, 4, 4)  # alter frames 8..11
        out = head.forward_clip(changed)
    # targets 4..7 (columns 0..3) only see frames up to themselves
    torch.testing.assert_close(out[:, :4], base[:, :4], rtol=0, atol=0)
    assert torch.all(out[:, 4:] != base[:, 4:])


def test_centred_lstm_sees_whole_window() -> None:
    torch.manual_seed(0)
    head = _build({"name": "lstm", "hidden": 8, "proj_dim": 6, "window": 5}, in_dim=4).eval()
    x = torch.randn(1, 5, 4, requires_grad=True)
    head(x).sum().backward()
    assert torch.all(x.grad.abs().sum(dim=-1) > 0)


def test_single_frame_head() -> None:
    head = _build({"name": "single_frame"}, in_dim=12)
    assert (head.receptive_field, head.lookahead, head.lookbehind) == (1, 0, 0)
    assert head(torch.randn(3, 1, 12)).shape == (3,)
    assert head.forward_clip(torch.randn(2, 9, 12)).shape == (2, 9)
    with pytest.raises(ValueError, match="expected a window of T=1 frames, got T=15"):
        head(torch.randn(3, 15, 12))


@pytest.mark.parametrize(
    "cfg",
    [{"name": "tcn"}, {"name": "single_frame"}, {"name": "lstm"}, {"name": "lstm", "causal": True}],
    ids=["tcn", "single_frame", "lstm", "lstm_causal"],
)
def test_heads_do_not_saturate_so_they_can_reach_beyond_the_training_range(cfg: dict) -> None:
    """Scaling the input up scales the output without bound (no tanh/sigmoid on the way out)."""
    from forcevision.registry import TEMPORAL_HEADS

    torch.manual_seed(0)
    head = TEMPORAL_HEADS.build(cfg, config_key="model.temporal", in_dim=8).eval()
    if getattr(head, "skip", None) is not None:
        torch.nn.init.normal_(head.skip.weight)  # as after training: the linear path carries signal
    x = torch.randn(4, head.receptive_field, 8)
    with torch.no_grad():
        small = head(x).abs().max()
        large = head(1000 * x).abs().max()
    assert large > 50 * small, (float(small), float(large))
