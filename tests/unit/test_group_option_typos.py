"""A mistyped config-group option fails before Hydra with the closest options (forcevision.config.options)."""

from __future__ import annotations

import pytest

from forcevision.config.components import prepare_composition, register_component_configs
from forcevision.config.errors import ConfigKeyError
from forcevision.config.options import UnknownOptionError, check_group_options, group_options, repository


@pytest.fixture(scope="module", autouse=True)
def _components():
    prepare_composition([])  # discovery, and every registered component stored in the ConfigStore
    register_component_configs()


@pytest.mark.parametrize(
    ("override", "config_name", "message"),
    [
        ("experiment=rpctcn_livr", "train", "experiment=rpctcn_livr: unknown option of experiment; did you mean "
         "experiment=rpctcn_liver"),
        ("model=rpctcnn", "train", "model=rpctcnn: unknown option of model; did you mean model=rpctcn"),
        ("data=synthtic_liver", "train", "data=synthtic_liver: unknown option of data; did you mean data=synthetic_liver"),
        ("data=synthtic_liver", "eval", "did you mean data=synthetic_liver"),
        ("model/temporal=tcn_casual", "train", "did you mean model/temporal=tcn_causal?"),
        ("model/encoder@model.encoders.points=pointnt", "train",
         "model/encoder@model.encoders.points=pointnt: unknown option of model/encoder; did you mean "
         "model/encoder@model.encoders.points=pointnet"),
        ("experiment=deformation_tcn_livr", "train", "did you mean experiment=explore/deformation_tcn_liver"),
        ("experiment=explore/deformation_tcn_livr", "train", "did you mean experiment=explore/deformation_tcn_liver"),
        ("+model/encoder@model.encoders.extra=vgg61", "train", "did you mean model/encoder@model.encoders.extra=vgg16"),
        ("model=rpctcn,pc_tcnn", "train", "model=pc_tcnn: unknown option of model; did you mean model=pc_tcn"),
        ("model=[rpctcnn]", "train", "did you mean model=rpctcn"),
        ("trainer=dpp", None, "trainer=dpp: unknown option of trainer; did you mean trainer=ddp?"),
    ],
)  # fmt: skip
def test_a_mistyped_option_gets_the_nearest(override, config_name, message):
    with pytest.raises(UnknownOptionError) as err:
        check_group_options([override], config_name)
    assert message in str(err.value)
    assert isinstance(err.value, ConfigKeyError) and isinstance(err.value, ValueError)
    assert "(options of " in str(err.value)


def test_the_error_lists_the_groups_options():
    with pytest.raises(UnknownOptionError) as err:
        check_group_options(["data=nope"])
    assert str(err.value).endswith(
        "(options of data: gao2018, synthetic, synthetic_liver, synthetic_phantom)"
    )


def test_a_typo_of_a_removed_name_is_told_so():
    with pytest.raises(UnknownOptionError, match=r"\(experiment=pc_tcn_liver was removed: model=pc_tcn\)"):
        check_group_options(["experiment=pc_tcn_livr"])


def test_the_options_are_the_files_the_sub_folders_and_the_config_store():
    repo = repository()
    experiments = group_options("experiment", repo)
    assert {"rpctcn_liver", "explore/deformation_tcn_liver"} <= set(experiments)
    models = group_options("model", repo)
    assert "rpctcn" in models and not [m for m in models if "/" in m]  # model/encoder is a group of its own
    encoders = group_options("model/encoder", repo)
    assert {"vgg16", "pointnet"} <= set(encoders)
    from forcevision.registry import REGISTRIES

    stored = {e.name for r in REGISTRIES.values() if r.group == "model/encoder" for e in r.entries()}
    assert stored <= set(encoders)  # registered components without a YAML are options too


@pytest.mark.parametrize(
    "overrides",
    [
        ["experiment=rpctcn_liver", "model=pc_tcn", "data=synthetic_phantom"],
        ["experiment=explore/deformation_tcn_liver"],
        ["model/encoder@model.encoders.rgb=vgg16", "model/temporal=lstm", "model/fusion=attention"],
        ["model=rpctcn,pc_tcn", "-m"],
        ["model=null"],
        ["~model"],
        ["model=${oc.env:NOPE}"],  # left to Hydra
        ["model=0"],  # a non-string: Hydra's own error
        ["experiment=glob(*)"],
        ["hydra/launcher=nope"],  # Hydra's own groups: Hydra reports them
        ["data.synthetic.preset=phantom", "trainer.max_epochs=3"],  # keys, not groups
        ["--help"],
    ],
)
def test_real_options_and_what_hydra_reports_pass(overrides):
    check_group_options(overrides, "train")


def test_an_option_on_a_search_path_of_the_command_line_is_found(tmp_path):
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "mine.yaml").write_text("# @package _global_\nseed: 3\n")
    check_group_options([f"hydra.searchpath=[file://{tmp_path}]", "experiment=mine"], "train")
    check_group_options(["--config-dir", str(tmp_path), "experiment=mine"], "train")
    with pytest.raises(UnknownOptionError, match="experiment=mine: unknown option"):
        check_group_options(["experiment=mine"], "train")


def test_the_ablation_apps_sweep_names_an_experiment():
    with pytest.raises(UnknownOptionError, match=r"sweep=ablation_livr: unknown option of experiment; did you mean "
                       r"sweep=ablation_liver"):  # fmt: skip
        check_group_options(["sweep=ablation_livr"], "ablation")
    check_group_options(["sweep=explore/ablation_lite_deformation_liver", "dry_run=true"], "ablation")
    check_group_options(["sweep_dir=x"], "ablation")


def test_the_train_command_fails_before_hydra(capsys):
    from forcevision.cli import train

    assert train.main(["model=rpctcnn", "debug=fast"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("train failed: model=rpctcnn: unknown option of model; did you mean model=rpctcn")
