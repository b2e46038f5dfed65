"""The three components: registration, contracts (shapes, dims, lookahead) and one property each."""

from __future__ import annotations

import fv_setnets
import pytest
import torch
from fv_setnets.causal_transformer import CausalTransformer
from fv_setnets.dgcnn import DGCNNEncoder
from fv_setnets.gated_sum import GatedSum

from forcevision.models.estimator import ForceEstimator
from forcevision.registry import ENCODERS, FUSIONS, TEMPORAL_HEADS, ComponentConfigError

fv_setnets.register()  # what forcevision's discovery calls through the entry point of an installed package


@pytest.mark.parametrize(
    ("registry", "name", "cls"),
    [
        (ENCODERS, "dgcnn", DGCNNEncoder),
        (FUSIONS, "gated_sum", GatedSum),
        (TEMPORAL_HEADS, "causal_transformer", CausalTransformer),
    ],
)
def test_components_are_registered_by_the_package(registry, name, cls):
    entry = registry.get(name)
    assert entry.obj is cls
    assert entry.module.startswith("fv_setnets.")
    assert "in_dim" not in entry.defaults(registry.injected)  # injected dims never reach YAML
    assert "in_dims" not in entry.defaults(registry.injected)


def test_a_mistyped_key_is_named_with_a_suggestion():
    with pytest.raises(
        ComponentConfigError, match=r"model.encoders.points: unknown key 'kk'.*did you mean 'k'"
    ):
        ENCODERS.build({"name": "dgcnn", "kk": 4}, config_key="model.encoders.points")


# -- dgcnn ------------------------------------------------------------------------------------------
def _cloud(n: int, p: int, c: int = 3, seed: int = 0) -> torch.Tensor:
    return torch.randn(n, p, c, generator=torch.Generator().manual_seed(seed))


def test_dgcnn_maps_points_to_out_dim_like_pointnet():
    enc = ENCODERS.build({"name": "dgcnn", "k": 4, "out_dim": 32}, config_key="model.encoders.points")
    assert enc.input_key == "points" and enc.out_dim == 32
    assert enc(_cloud(3, 64)).shape == (3, 32)
    with pytest.raises(ValueError, match=r"dgcnn: expected points \[N, P, 3\]"):
        enc(_cloud(3, 64, c=4))
    with pytest.raises(ValueError, match="fewer than k=4"):
        enc(_cloud(1, 3))


def test_dgcnn_displacement_reads_a_fourth_channel():
    enc = DGCNNEncoder(k=4, out_dim=16, displacement=True)
    assert enc.displacement and enc.in_channels == 4  # what the data module reads to add the channel
    assert enc(_cloud(2, 32, c=4)).shape == (2, 16)


def test_dgcnn_is_invariant_to_the_order_of_the_points():
    """A set encoder: the same cloud in another order gives the same feature (eval mode)."""
    enc = DGCNNEncoder(k=5, out_dim=24).eval()
    cloud = _cloud(2, 80)
    shuffled = cloud[:, torch.randperm(80, generator=torch.Generator().manual_seed(1))]
    with torch.no_grad():
        assert torch.allclose(enc(cloud), enc(shuffled), atol=1e-5)
        assert not torch.allclose(enc(cloud), enc(_cloud(2, 80, seed=2)), atol=1e-3)


def test_dgcnn_strides_large_clouds_down_to_max_points():
    enc = DGCNNEncoder(k=4, out_dim=8, max_points=100).eval()
    cloud = _cloud(1, 250)
    with torch.no_grad():  # stride ceil(250 / 100) = 3 keeps 84 points
        assert torch.equal(enc(cloud), enc(cloud[:, ::3]))


@pytest.mark.parametrize(("key", "value"), [("k", 0), ("channels", []), ("out_dim", True)])
def test_dgcnn_rejects_bad_settings_by_name(key, value):
    with pytest.raises(ValueError, match=f"dgcnn: '{key}'"):
        DGCNNEncoder(**{key: value})


# -- causal_transformer -----------------------------------------------------------------------------
def _head(window: int = 6, in_dim: int = 5) -> CausalTransformer:
    torch.manual_seed(0)
    return CausalTransformer(in_dim=in_dim, window=window, d_model=16, n_heads=2).eval()


def test_causal_transformer_follows_the_head_contract():
    head = _head(window=6)
    assert (head.receptive_field, head.lookahead, head.lookbehind) == (6, 0, 5)
    assert head(torch.randn(3, 6, 5)).shape == (3,)
    assert head.forward_clip(torch.randn(2, 20, 5)).shape == (2, 15)
    assert head.forward_sequence(torch.randn(2, 20, 5)).shape == (2, 15)
    with pytest.raises(ValueError, match="expected a window of T=6"):
        head(torch.randn(3, 7, 5))
    with pytest.raises(ValueError, match="d_model=10 must be divisible by n_heads=4"):
        CausalTransformer(in_dim=5, d_model=10, n_heads=4)


@pytest.mark.parametrize("t", [5, 9, 14])
def test_causal_transformer_output_at_t_ignores_frames_after_t(t):
    """Changing frames t+1… leaves every prediction up to frame t as it was; changing frame t does not."""
    head = _head(window=6)
    clip = torch.randn(1, 20, 5, generator=torch.Generator().manual_seed(t))
    future = clip.clone()
    future[:, t + 1 :] = torch.randn(1, 20 - t - 1, 5) * 10
    present = clip.clone()
    present[:, t] += 5.0
    with torch.no_grad():
        base, changed, nudged = (head.forward_clip(x) for x in (clip, future, present))
    upto = t - head.lookbehind + 1  # columns j are frames j + lookbehind: frames ≤ t are columns < upto
    assert torch.equal(base[:, :upto], changed[:, :upto])
    assert not torch.allclose(base[:, upto:], changed[:, upto:])  # the later frames were changed
    assert not torch.allclose(base[:, upto - 1], nudged[:, upto - 1])


def test_causal_mask_keeps_every_position_causal_inside_the_window():
    """Within one window, the encoder state at position p depends on positions ≤ p only."""
    head = _head(window=8)
    x = torch.randn(2, 8, 5)
    y = x.clone()
    y[:, 5:] = torch.randn(2, 3, 5)
    with torch.no_grad():
        states = [head.encoder(head.proj(v) + head.position, mask=head.mask, is_causal=True) for v in (x, y)]
    assert torch.allclose(states[0][:, :5], states[1][:, :5], atol=1e-6)
    assert not torch.allclose(states[0][:, 5:], states[1][:, 5:], atol=1e-3)


# -- gated_sum --------------------------------------------------------------------------------------
def test_gated_sum_declares_out_dim_and_gates_sum_to_one():
    fusion = GatedSum(in_dims={"points": 6, "state": 3}, d_model=4)
    assert fusion.out_dim == 4
    feats = {"points": torch.randn(2, 7, 6), "state": torch.randn(2, 7, 3)}
    assert fusion(feats).shape == (2, 7, 4)
    gates = fusion.gates(feats)
    assert gates.shape == (2, 7, 2, 4) and torch.allclose(gates.sum(dim=2), torch.ones(2, 7, 4))
    reordered = {"state": feats["state"], "points": feats["points"]}
    assert torch.equal(fusion(feats), fusion(reordered))  # the dict's order does not matter
    with pytest.raises(KeyError, match=r"gated_sum: missing slot\(s\) \['state'\]"):
        fusion({"points": feats["points"]})


def test_gated_sum_of_one_slot_is_its_projection():
    fusion = GatedSum(in_dims={"points": 6}, d_model=3)
    x = torch.randn(2, 4, 6)
    assert torch.allclose(fusion({"points": x}), fusion.proj["points"](x), atol=1e-6)


# -- together ---------------------------------------------------------------------------------------
def test_the_three_compose_in_a_force_estimator():
    """Dimensions are derived end to end: dgcnn.out_dim and state → gated_sum.in_dims → head.in_dim."""
    est = ForceEstimator(
        encoders={"points": {"name": "dgcnn", "k": 4, "out_dim": 16}, "state": {"name": "state"}},
        fusion={"name": "gated_sum", "d_model": 8},
        temporal={"name": "causal_transformer", "window": 5, "d_model": 8, "n_heads": 2},
        seed=0,
    ).eval()
    assert est.fusion.in_dims == {"points": 16, "state": 3} and est.temporal.in_dim == 8
    assert (est.lookbehind, est.lookahead) == (4, 0)
    batch = {"points": torch.randn(2, 5, 40, 3), "state": torch.randn(2, 5, 3)}
    with torch.no_grad():
        assert est.head(est.encode(batch)).shape == (2,)
