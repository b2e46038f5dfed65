"""Unit tests of the built-in fusion ops (concat, attention), built through the FUSIONS registry."""

from __future__ import annotations

import pytest
import torch

from forcevision.registry import FUSIONS, ComponentConfigError


def _build(cfg: dict, in_dims: dict[str, int]):
    return FUSIONS.build(cfg, config_key="model.fusion", in_dims=in_dims)


def _features(in_dims: dict[str, int], b: int = 2, t: int = 3) -> dict[str, torch.Tensor]:
    torch.manual_seed(0)
    return {slot: torch.randn(b, t, d) for slot, d in in_dims.items()}


def test_concat_paper_dims_and_order() -> None:
    fusion = _build({"name": "concat"}, {"rgb": 4096, "points": 512})
    assert fusion.out_dim == 4608
    assert fusion.component_name == "concat"
    feats = _features({"rgb": 4096, "points": 512})
    out = fusion(feats)
    assert out.shape == (2, 3, 4608)
    # rgb first, then points — as given in in_dims, regardless of the features dict order
    torch.testing.assert_close(out[..., :4096], feats["rgb"], rtol=0, atol=0)
    torch.testing.assert_close(out[..., 4096:], feats["points"], rtol=0, atol=0)
    reordered = {"points": feats["points"], "rgb": feats["rgb"]}
    torch.testing.assert_close(fusion(reordered), out, rtol=0, atol=0)


def test_concat_follows_in_dims_order() -> None:
    fusion = _build({"name": "concat"}, {"points": 2, "rgb": 3})
    feats = _features({"rgb": 3, "points": 2})
    out = fusion(feats)
    torch.testing.assert_close(out[..., :2], feats["points"], rtol=0, atol=0)
    torch.testing.assert_close(out[..., 2:], feats["rgb"], rtol=0, atol=0)


def test_concat_names_missing_and_extra_slots() -> None:
    fusion = _build({"name": "concat"}, {"rgb": 4, "points": 2})
    with pytest.raises(KeyError, match=r"missing slot\(s\) \['points'\].*unexpected slot\(s\) \['depth'\]"):
        fusion({"rgb": torch.zeros(1, 1, 4), "depth": torch.zeros(1, 1, 2)})
    with pytest.raises(ValueError, match="slot 'points' must be \\[B, T, 2\\]"):
        fusion({"rgb": torch.zeros(1, 1, 4), "points": torch.zeros(1, 1, 3)})
    with pytest.raises(ValueError, match="slot 'points' has \\[B, T\\]"):
        fusion({"rgb": torch.zeros(1, 2, 4), "points": torch.zeros(1, 3, 2)})


def test_concat_slot_dropout_zeroes_whole_windows_of_a_slot_while_training_only() -> None:
    fusion = _build({"name": "concat", "slot_dropout": 0.5}, {"rgb": 4, "points": 2})
    feats = {slot: torch.ones(4000, 3, d) for slot, d in {"rgb": 4, "points": 2}.items()}
    torch.manual_seed(1)
    out = fusion.train()(feats)
    rgb_kept, points_kept = out[..., 0, 0] > 0, out[..., 0, 4] > 0
    for kept, x in ((rgb_kept, out[..., :4]), (points_kept, out[..., 4:])):
        # a dropped slot is zero over its whole window and every feature, a kept one untouched (no rescale)
        assert torch.equal(x[kept], torch.ones_like(x[kept])) and torch.count_nonzero(x[~kept]) == 0
    assert bool((rgb_kept | points_kept).all())  # never every slot of a sample at once
    # each slot dropped alone a quarter of the time, the last quarter rescued to one slot at random
    assert (~rgb_kept).float().mean().item() == pytest.approx(0.375, abs=0.03)
    assert (~points_kept).float().mean().item() == pytest.approx(0.375, abs=0.03)
    assert torch.equal(fusion.eval()(feats), torch.ones(4000, 3, 6))


def test_concat_slot_dropout_must_be_a_probability_below_one() -> None:
    with pytest.raises(ValueError, match="slot_dropout"):
        _build({"name": "concat", "slot_dropout": 1.0}, {"rgb": 1, "points": 1})


def test_in_dims_is_injected_not_configurable() -> None:
    with pytest.raises(ComponentConfigError, match="derived by forcevision"):
        _build({"name": "concat", "in_dims": {"rgb": 1}}, {"rgb": 1})


@pytest.mark.parametrize(("pool", "expected"), [("mean", 32), ("concat", 96)])
def test_attention_shapes(pool: str, expected: int) -> None:
    in_dims = {"rgb": 20, "points": 12, "depth": 8}
    fusion = _build({"name": "attention", "d_model": 32, "n_heads": 4, "pool": pool}, in_dims)
    assert fusion.out_dim == expected
    out = fusion(_features(in_dims, b=2, t=5))
    assert out.shape == (2, 5, expected)


@pytest.mark.parametrize("pool", ["mean", "concat"])
def test_attention_invariant_to_feature_dict_order(pool: str) -> None:
    in_dims = {"rgb": 20, "points": 12, "depth": 8}
    fusion = _build({"name": "attention", "d_model": 16, "n_heads": 2, "n_layers": 2, "pool": pool}, in_dims)
    fusion.eval()
    feats = _features(in_dims)
    shuffled = {k: feats[k] for k in ("depth", "rgb", "points")}
    torch.testing.assert_close(fusion(shuffled), fusion(feats), rtol=0, atol=0)


def test_attention_mixes_modalities_per_frame() -> None:
    in_dims = {"rgb": 6, "points": 4}
    fusion = _build({"name": "attention", "d_model": 8, "n_heads": 2}, in_dims).eval()
    feats = _features(in_dims, b=1, t=4)
    base = fusion(feats)
    changed = dict(feats)
    changed["points"] = feats["points"].clone()
    changed["points"][:, 2] += 1.0
    diff = (fusion(changed) - base).abs().sum(dim=-1)[0]
    assert diff[2] > 0  # the changed frame's output moves
    assert torch.all(diff[[0, 1, 3]] == 0)  # attention is per frame: other frames are untouched


def test_attention_bad_config_errors() -> None:
    with pytest.raises(ValueError, match="divisible by n_heads"):
        _build({"name": "attention", "d_model": 10, "n_heads": 4}, {"rgb": 3})
    with pytest.raises(ValueError, match="pool must be 'mean' or 'concat'"):
        _build({"name": "attention", "pool": "max"}, {"rgb": 3})
