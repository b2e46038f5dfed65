"""The registry's contract: explicit names, duplicate owners, suggestions, kwarg validation."""

from __future__ import annotations

import pytest
from torch import nn

from forcevision.registry import (
    ENCODERS,
    TEMPORAL_HEADS,
    ComponentConfigError,
    DuplicateComponentError,
    Registry,
    UnknownComponentError,
)


class _Enc(nn.Module):
    input_key = "rgb"

    def __init__(self, out_dim: int = 8, pretrained: bool = False) -> None:
        super().__init__()
        self.out_dim = out_dim


def test_duplicate_name_names_both_owners():
    reg = Registry("encoder", group="model/encoder")
    reg.register("thing", _Enc)

    class Other(_Enc):
        pass

    with pytest.raises(DuplicateComponentError) as err:
        reg.register("thing", Other)
    msg = str(err.value)
    assert "registered twice" in msg and msg.count(__name__) == 2
    assert "replace=True" in msg
    reg.register("thing", Other, replace=True)
    assert reg._entries["thing"].obj is Other


def test_unknown_name_lists_valid_names_and_close_matches():
    with pytest.raises(UnknownComponentError) as err:
        ENCODERS.get("vgg61", config_key="model.encoders.rgb.name")
    msg = str(err.value)
    assert msg.startswith("model.encoders.rgb.name: unknown encoder 'vgg61'.")
    assert "Did you mean 'vgg16'" in msg
    for name in ("vgg16", "pointnet", "resnet18", "depth_cnn"):
        assert name in msg


def test_misspelt_kwarg_gets_a_suggestion():
    with pytest.raises(ComponentConfigError) as err:
        ENCODERS.validate({"name": "vgg16", "pretraind": True}, config_key="model.encoders.rgb")
    assert str(err.value).startswith(
        "model.encoders.rgb: unknown key 'pretraind' for vgg16 — did you mean 'pretrained'?"
    )


def test_injected_dimension_in_yaml_is_rejected():
    with pytest.raises(ComponentConfigError, match="model.temporal: key 'in_dim' of tcn is derived"):
        TEMPORAL_HEADS.validate({"name": "tcn", "in_dim": 4608}, config_key="model.temporal")


def test_missing_name_and_missing_required_key():
    reg = Registry("encoder", group="model/encoder")

    class Needs(_Enc):
        def __init__(self, width: int) -> None:
            super().__init__()

    reg.register("needs", Needs)
    with pytest.raises(ComponentConfigError, match="needs a 'name' key"):
        reg.validate({"width": 3}, config_key="model.encoders.x")
    with pytest.raises(ComponentConfigError, match="model.encoders.x: needs needs key 'width'"):
        reg.validate({"name": "needs"}, config_key="model.encoders.x")


def test_build_passes_injected_args_and_defaults_are_listed():
    head = TEMPORAL_HEADS.build({"name": "tcn"}, config_key="model.temporal", in_dim=12)
    assert head.receptive_field == 15 and head.lookahead == 7
    entry = TEMPORAL_HEADS.get("tcn")
    assert "in_dim" not in entry.defaults(TEMPORAL_HEADS.injected)
    assert entry.defaults(TEMPORAL_HEADS.injected)["window"] == 15


def test_a_built_in_component_is_labelled_built_in_and_a_plugin_folder_one_is_not():
    from forcevision.registry import ENCODERS, Entry

    # editable from a clone: no distribution maps the module, so "built-in"; from a wheel: forcevision's
    assert ENCODERS.get("pointnet").owner.endswith(("(built-in)", "(forcevision)"))
    folder = Entry("mine", object, "forcevision.user_plugins.mine", None)
    assert folder.owner == "forcevision.user_plugins.mine (not an installed distribution)"
    own = Entry("x", object, "forcevision.models.encoders.x", None)
    assert own.owner == "forcevision.models.encoders.x (built-in)"
