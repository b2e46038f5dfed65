"""Built-in encoders: shapes / out_dim through the registry, plus one falsifiable property each."""

from __future__ import annotations

import pytest
import torch
import torchvision

from forcevision.models.encoders.depth_cnn import depth_to_input
from forcevision.registry import ENCODERS, ComponentConfigError


@pytest.fixture(autouse=True)
def _offline(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FORCEVISION_OFFLINE", "1")  # never wait on a download in tests


def build(name: str, **kwargs: object):
    return ENCODERS.build({"name": name, **kwargs}, config_key="model.encoders.x")


def rgb(n: int = 2, size: int = 64, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8, generator=g)


# -- VGG16 ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def vgg_fc6():
    torch.manual_seed(0)
    return build("vgg16", pretrained=False)  # defaults: fc6, frozen, imagenet input


def test_vgg16_fc6_shape_nonnegative_and_frozen(vgg_fc6) -> None:
    assert vgg_fc6.input_key == "rgb" and vgg_fc6.out_dim == 4096
    assert vgg_fc6.pretrained_loaded is False
    assert not any(p.requires_grad for p in vgg_fc6.parameters())
    x = rgb()
    vgg_fc6.train()  # what Lightning does; frozen dropout must stay off
    with torch.no_grad():
        a, b = vgg_fc6(x), vgg_fc6(x)
    assert a.shape == (2, 4096)
    assert (a >= 0).all() and (a > 0).any()  # ReLU(fc6), not all dead
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not any(m.training for m in vgg_fc6.modules() if isinstance(m, torch.nn.Dropout))


def test_vgg16_reference_format_matches_plain_torchvision(vgg_fc6) -> None:
    ref = build("vgg16", pretrained=False, input_format="reference", channels_last=False)
    ref.load_state_dict(vgg_fc6.state_dict())
    plain = torchvision.models.vgg16(weights=None).eval()
    missing, unexpected = plain.load_state_dict(ref.state_dict(), strict=False)
    assert not unexpected and all(k.startswith(("classifier.3", "classifier.6")) for k in missing)
    x = rgb(size=64, seed=1)
    bgr = x.flip(1).float()  # what the reference code feeds: raw 0–255 BGR floats
    with torch.no_grad():
        want = plain.classifier[:2](torch.flatten(plain.avgpool(plain.features(bgr)), 1))
        got = ref(x)
        imagenet = vgg_fc6(x)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-4)
    assert not torch.allclose(imagenet, got)  # the default format really differs


@pytest.mark.parametrize(("feature", "dim"), [("fc7", 4096), ("pool", 512)])
def test_vgg16_other_features(feature: str, dim: int) -> None:
    enc = build("vgg16", pretrained=False, feature=feature, freeze=False)
    assert enc.out_dim == dim
    assert any(p.requires_grad for p in enc.parameters())
    with torch.no_grad():
        assert enc.eval()(rgb(size=32)).shape == (2, dim)


def test_vgg16_rejects_unknown_feature() -> None:
    with pytest.raises(ValueError, match="feature must be one of"):
        build("vgg16", pretrained=False, feature="fc8")


# -- ResNet --------------------------------------------------------------------------------------
@pytest.mark.parametrize(("name", "dim"), [("resnet18", 512), ("resnet34", 512), ("resnet50", 2048)])
def test_resnet_pooled_dims(name: str, dim: int) -> None:
    enc = build(name, pretrained=False)
    assert enc.input_key == "rgb" and enc.out_dim == dim and enc.pretrained_loaded is False
    enc.train()
    with torch.no_grad():
        out = enc(rgb())
    assert out.shape == (2, dim)
    assert not any(m.training for m in enc.modules() if isinstance(m, torch.nn.BatchNorm2d))


def test_resnet_signature_is_introspectable() -> None:
    for name in ("resnet18", "resnet34", "resnet50"):
        params = ENCODERS.get(name).parameters()
        assert set(params) == {"pretrained", "weights_path", "freeze", "input_format", "channels_last"}
    with pytest.raises(ComponentConfigError, match="unknown key 'depth'"):
        build("resnet18", depth=50)


def test_resnet_unfrozen_trains_bn() -> None:
    enc = build("resnet18", pretrained=False, freeze=False).train()
    before = enc.net.bn1.running_mean.clone()
    enc(rgb())
    assert not torch.equal(before, enc.net.bn1.running_mean)
    assert all(p.requires_grad for p in enc.parameters())


# -- PointNet ------------------------------------------------------------------------------------
@pytest.mark.parametrize("transforms", [True, False])
def test_pointnet_shape_and_permutation_invariance(transforms: bool) -> None:
    torch.manual_seed(0)
    enc = build("pointnet", transforms=transforms)
    assert enc.input_key == "points" and enc.out_dim == 512
    enc.train()
    enc(torch.randn(4, 128, 3))  # move BN running stats away from the init
    enc.eval()
    # random transforms so the T-Nets are not just the identity
    with torch.no_grad():
        for p in enc.parameters():
            p.add_(0.05 * torch.randn_like(p))
    pts = torch.randn(2, 256, 3)
    perm = torch.randperm(256)
    with torch.no_grad():
        a, b = enc(pts), enc(pts[:, perm])
    assert a.shape == (2, 512)
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
    reg = enc.regularisation_loss()
    assert reg.ndim == 0
    assert (reg > 0) if transforms else (reg == 0)


@pytest.mark.parametrize(("transforms", "displacement"), [(True, False), (False, False), (True, True)])
def test_pointnet_eval_folded_matmuls_equal_conv_and_batchnorm(transforms: bool, displacement: bool) -> None:
    """Eval mode folds BatchNorm into the 1×1 convs (one matmul per layer): the same function, and the
    training path (batch statistics) is untouched."""
    torch.manual_seed(0)
    enc = build("pointnet", out_dim=32, transforms=transforms, displacement=displacement)
    for m in enc.modules():
        if isinstance(m, torch.nn.BatchNorm1d):  # statistics and affine far from the identity
            m.running_mean.normal_()
            m.running_var.uniform_(0.3, 3.0)
            m.weight.data.normal_()
            m.bias.data.normal_()
    pts = torch.randn(3, 200, 4 if displacement else 3)
    enc.eval()
    assert enc._inference_ready()
    with torch.no_grad():
        folded = enc(pts)
    enc._inference_ready = lambda: False  # the Conv1d + BatchNorm path on the same module
    with torch.no_grad():
        conv = enc(pts)
    del enc._inference_ready
    torch.testing.assert_close(folded, conv, rtol=1e-5, atol=1e-5)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        low = enc(pts).float()
    assert float((low - conv).norm() / conv.norm()) < 0.02  # bf16 autocast reaches the matmuls
    enc.train()
    assert not enc._inference_ready()  # batch statistics: the conv path
    grads = enc(pts).sum()
    grads.backward()
    assert enc.mlp2[0].weight.grad is not None


def test_pointnet_tnets_start_as_identity() -> None:
    enc = build("pointnet", out_dim=64).eval()
    pts = torch.randn(2, 100, 3)
    with torch.no_grad():
        enc(pts)
    eye = torch.eye(64).expand(2, 64, 64)
    torch.testing.assert_close(enc.last_feature_transform, eye)
    assert float(enc.regularisation_loss()) == pytest.approx(0.0, abs=1e-8)
    assert enc.out_dim == 64 and enc.fc[0].out_features == 64
    assert not any(isinstance(m, torch.nn.BatchNorm1d) for m in enc.fc.modules())


def test_pointnet_weights_path_and_freeze(tmp_path) -> None:
    src = build("pointnet")
    path = tmp_path / "pn.pt"
    torch.save(src.state_dict(), path)
    enc = build("pointnet", weights_path=str(path), freeze=True)
    assert enc.pretrained_loaded is True
    torch.testing.assert_close(enc.fc[0].weight, src.fc[0].weight, rtol=0, atol=0)
    assert not any(p.requires_grad for p in enc.parameters())
    assert not enc.train().mlp1.training


# -- depth CNN -----------------------------------------------------------------------------------
def _depth(n: int = 2, size: int = 64, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    d = 0.5 + 0.3 * torch.rand(n, 1, size, size, generator=g)
    d[:, :, : size // 4] = 0.0  # a band of invalid pixels
    d[0, 0, 40:50, 40:50] = 0.0
    return d


def test_depth_cnn_shape_and_offset_invariance() -> None:
    torch.manual_seed(0)
    enc = build("depth_cnn", out_dim=32, width=8)
    assert enc.input_key == "depth" and enc.out_dim == 32
    enc.train()
    enc(_depth(seed=3))
    enc.eval()
    d = _depth()
    shifted = torch.where(d > 0, d + 0.25, d)  # move the scene 25 cm away; invalid stays 0
    with torch.no_grad():
        a, b = enc(d), enc(shifted)
    assert a.shape == (2, 32)
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_depth_cnn_invalid_is_not_near() -> None:
    d = _depth()
    x = depth_to_input(d)
    assert x.shape == (2, 2, 64, 64)
    torch.testing.assert_close(x[:, 1], (d[:, 0] > 0).float())
    assert (x[:, 0][d[:, 0] == 0] == 0).all()  # invalid pixels sit at the median, flagged by the mask
    med = d[0][d[0] > 0].median()
    torch.testing.assert_close(x[0, 0][d[0, 0] > 0], d[0, 0][d[0, 0] > 0] - med)
    # the mask channel makes the output depend on which pixels are valid
    enc = build("depth_cnn", out_dim=16, width=8).eval()
    holes = d.clone()
    holes[:, :, 32:, 32:] = 0.0
    with torch.no_grad():
        assert not torch.allclose(enc(d), enc(holes))
        assert torch.isfinite(enc(torch.zeros(2, 1, 32, 32))).all()  # an all-invalid frame


def test_state_encoder_passes_fields_through_or_maps_them() -> None:
    from forcevision.models.encoders.state import StateEncoder

    x = torch.arange(12, dtype=torch.float32).view(2, 6)
    plain = StateEncoder(fields=[2, 0])
    assert plain.out_dim == 2 and torch.equal(plain(x), x[:, [2, 0]])
    mlp = StateEncoder(fields=[0, 1, 2], hidden=[8, 4])
    out = mlp(x)
    assert mlp.out_dim == 4 and out.shape == (2, 4) and (out >= 0).all()


def test_state_encoder_errors_name_the_problem() -> None:
    from forcevision.models.encoders.state import StateEncoder

    with pytest.raises(ValueError, match="state: 'fields'"):
        StateEncoder(fields=[])
    with pytest.raises(ValueError, match=r"S > 7"):
        StateEncoder(fields=[7])(torch.zeros(3, 6))
