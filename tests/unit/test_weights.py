"""Pretrained-weight handling: offline fallback warning, strict errors, local files, hub-cache files."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch
import torchvision

from forcevision.models import weights
from forcevision.models.weights import (
    IncompatibleWeightsError,
    PretrainedWeightsUnavailable,
    hub_checkpoint_path,
    load_pretrained,
    parse_pretrained,
)
from forcevision.registry import ENCODERS

R18 = torchvision.models.ResNet18_Weights
R18_FILE = Path(R18.DEFAULT.url).name  # resnet18-f37072fd.pth


@pytest.fixture(autouse=True)
def offline_hub(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh empty torch hub dir, downloads forbidden, warning memory cleared."""
    hub = tmp_path / "hub"
    monkeypatch.setenv("FORCEVISION_OFFLINE", "1")
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    previous = torch.hub.get_dir()
    torch.hub.set_dir(str(hub))
    weights.reset_warnings()
    yield hub
    torch.hub.set_dir(previous)
    weights.reset_warnings()


def _seeded_resnet18_state(seed: int = 7) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)
    return torchvision.models.resnet18(weights=None).state_dict()


def _build(**kwargs: object):
    return ENCODERS.build({"name": "resnet18", **kwargs}, config_key="model.encoders.rgb")


def test_parse_pretrained() -> None:
    assert parse_pretrained("True") is True
    assert parse_pretrained("false") is False
    assert parse_pretrained(" AUTO ") == "auto"
    assert parse_pretrained(True) is True
    with pytest.raises(ValueError, match="pretrained must be"):
        parse_pretrained("maybe", encoder="vgg16")


def test_auto_offline_warns_once_and_falls_back(offline_hub: Path) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        enc = _build(pretrained="auto")
        enc2 = _build(pretrained="auto")
    ours = [w for w in caught if "pretrained weights unavailable" in str(w.message)]
    assert len(ours) == 1, [str(w.message) for w in caught]
    assert issubclass(ours[0].category, UserWarning)
    msg = str(ours[0].message)
    for part in ("resnet18", "random initialisation", "weights_path=<file>", R18_FILE, str(offline_hub)):
        assert part in msg
    assert enc.pretrained_loaded is False and enc2.pretrained_loaded is False


def test_true_offline_raises_with_how_to(offline_hub: Path) -> None:
    with pytest.raises(PretrainedWeightsUnavailable) as info:
        _build(pretrained=True)
    msg = str(info.value)
    for part in ("resnet18", "pretrained weights unavailable", "weights_path=<file>", R18_FILE):
        assert part in msg
    assert isinstance(info.value, RuntimeError)


def test_false_never_warns() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        enc = _build(pretrained=False)
    assert enc.pretrained_loaded is False


def test_weights_path_loads_state_dict(tmp_path: Path) -> None:
    state = _seeded_resnet18_state()
    path = tmp_path / "r18.pt"
    torch.save(state, path)
    enc = _build(weights_path=str(path), pretrained=False)
    assert enc.pretrained_loaded is True
    torch.testing.assert_close(enc.net.conv1.weight, state["conv1.weight"], rtol=0, atol=0)
    torch.testing.assert_close(enc.net.layer4[1].bn2.running_var, state["layer4.1.bn2.running_var"])


def test_hub_cache_file_counts_as_download(offline_hub: Path) -> None:
    target = hub_checkpoint_path(R18)
    assert target == offline_hub / "checkpoints" / R18_FILE
    target.parent.mkdir(parents=True)
    state = _seeded_resnet18_state(seed=11)
    torch.save(state, target)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        enc = _build(pretrained="auto")
    assert enc.pretrained_loaded is True
    torch.testing.assert_close(enc.net.conv1.weight, state["conv1.weight"], rtol=0, atol=0)


def test_missing_weights_path_names_it(tmp_path: Path) -> None:
    missing = tmp_path / "nope" / "weights.pth"
    with pytest.raises(FileNotFoundError, match=str(missing)):
        _build(weights_path=str(missing))


def test_mismatching_file_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "wrong.pt"
    torch.save({"conv1.weight": torch.zeros(3), "bogus.bias": torch.zeros(1)}, path)
    with pytest.raises(IncompatibleWeightsError, match=r"missing keys.*unexpected keys: bogus\.bias"):
        _build(weights_path=str(path))


def test_adapt_rewrites_state_dict(tmp_path: Path) -> None:
    state = {f"backbone.{k}": v for k, v in _seeded_resnet18_state().items()}
    path = tmp_path / "prefixed.pt"
    torch.save({"state_dict": state}, path)  # Lightning-style wrapper
    model = torchvision.models.resnet18(weights=None)
    loaded = load_pretrained(
        model,
        encoder="resnet18",
        weights_enum=R18,
        pretrained=False,
        weights_path=path,
        adapt=lambda sd: {k.removeprefix("backbone."): v for k, v in sd.items()},
    )
    assert loaded
    torch.testing.assert_close(model.fc.bias, state["backbone.fc.bias"], rtol=0, atol=0)
