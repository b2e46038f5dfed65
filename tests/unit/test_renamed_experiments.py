"""Removed experiments fail before Hydra with the command that replaces them (forcevision.config.renamed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from forcevision.config.components import prepare_composition
from forcevision.config.errors import ConfigKeyError
from forcevision.config.renamed import REMOVED_EXPERIMENTS, RemovedExperimentError, check_renamed

EXPERIMENT_DIR = Path(__file__).resolve().parents[2] / "conf" / "experiment"


def test_removed_names_have_no_file_and_their_replacements_name_real_options():
    files = {p.relative_to(EXPERIMENT_DIR).with_suffix("").as_posix() for p in EXPERIMENT_DIR.rglob("*.yaml")}
    assert not set(REMOVED_EXPERIMENTS) & files
    for name, replacement in REMOVED_EXPERIMENTS.items():
        for override in replacement.split():
            key, _, value = override.partition("=")
            if key == "experiment":
                assert value in files, (name, replacement)
            elif key in ("model", "data"):
                assert (EXPERIMENT_DIR.parent / key / f"{value}.yaml").is_file(), (name, replacement)


def test_every_phantom_twin_is_a_data_override():
    for name, replacement in REMOVED_EXPERIMENTS.items():
        assert ("data=synthetic_phantom" in replacement.split()) == name.endswith("_phantom"), name


@pytest.mark.parametrize("name", sorted(REMOVED_EXPERIMENTS))
def test_the_replacement_composes_on_the_removed_names_specimen(name, compose):
    overrides = REMOVED_EXPERIMENTS[name].split()
    cfg = compose([*overrides, "debug=fast"])
    assert cfg.data.synthetic.preset == ("phantom" if name.endswith("_phantom") else "liver")
    choices = cfg.hydra.runtime.choices
    for override in overrides:
        key, _, value = override.partition("=")
        assert str(choices[key] if key in choices else cfg[key]) == value, (name, override)
    # the model a removed experiment ran is in its name: pc_tcn_liver → pc_tcn
    if overrides[0].startswith("model="):
        assert str(choices.model).startswith(name.rsplit("_", 1)[0]), (name, choices.model)


def test_a_removed_experiment_names_the_command_that_replaces_it():
    with pytest.raises(RemovedExperimentError) as err:
        prepare_composition(["experiment=pc_tcn_liver"], config_name="train")
    assert str(err.value) == "experiment=pc_tcn_liver was removed; run: python -m forcevision model=pc_tcn"
    assert isinstance(err.value, ConfigKeyError) and isinstance(err.value, ValueError)


def test_the_rest_of_the_command_line_is_kept_in_place():
    with pytest.raises(RemovedExperimentError, match=r"run: python -m forcevision -m experiment=calibration_liver "
                       r"data=synthetic_phantom seed=0,1,2$"):  # fmt: skip
        check_renamed(["-m", "experiment=calibration_phantom", "seed=0,1,2"])
    # a key the user gives wins over the replacement's, as it did over the removed experiment's
    with pytest.raises(RemovedExperimentError, match=r"run: python -m forcevision experiment=rpctcn_lite_liver "
                       r"data=gao2018 data.root=x$"):  # fmt: skip
        check_renamed(["experiment=rpctcn_lite_phantom", "data=gao2018", "data.root=x"])


def test_a_sweep_over_experiments_names_each_removed_one():
    with pytest.raises(RemovedExperimentError) as err:
        check_renamed(["experiment=rpctcn_liver,pc_tcn_liver,state_tcn_phantom"])
    msg = str(err.value)
    assert msg.startswith(
        "experiment=rpctcn_liver,pc_tcn_liver,state_tcn_phantom: pc_tcn_liver, state_tcn_phantom"
    )
    assert (
        "pc_tcn_liver → model=pc_tcn" in msg
        and "state_tcn_phantom → model=state_tcn data=synthetic_phantom" in msg
    )


def test_the_ablation_app_gets_its_own_command():
    with pytest.raises(RemovedExperimentError) as err:
        check_renamed(["sweep=ablation_phantom", "dry_run=true"], config_name="ablation")
    assert str(err.value) == (
        "sweep=ablation_phantom was removed; run: python -m forcevision ablation sweep=ablation_liver dry_run=true "
        "-- data=synthetic_phantom"
    )
    with pytest.raises(
        RemovedExperimentError, match="ablation sweep=explore/ablation_lite_deformation_liver$"
    ):
        check_renamed(["sweep=ablation_lite_deformation_liver"], config_name="ablation")


def test_kept_names_and_other_entries_pass():
    check_renamed(["experiment=rpctcn_liver", "data=synthetic_phantom"])
    check_renamed(["experiment=rpctcn_phantom"])
    check_renamed(["experiment=explore/deformation_tcn_liver"])
    check_renamed(["experiment=pc_tcn_liver"], config_name="eval")  # eval has no experiment group
    check_renamed(["~experiment", "experiment=null"])


def test_a_removed_name_on_the_users_own_search_path_is_theirs(tmp_path):
    """A user's (or a plugin's) own experiment of a removed name is selected, not refused."""
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "pc_tcn_liver.yaml").write_text("# @package _global_\nseed: 3\n")
    from forcevision.config.options import check_group_options

    check_group_options([f"hydra.searchpath=[file://{tmp_path}]", "experiment=pc_tcn_liver"], "train")
    with pytest.raises(RemovedExperimentError):
        check_group_options(["experiment=pc_tcn_liver"], "train")


def test_the_train_command_fails_with_the_replacement(capsys):
    from forcevision.cli import train

    assert train.main(["experiment=rpctcn_lite_phantom", "debug=fast"]) == 1
    assert capsys.readouterr().err.strip() == (
        "train failed: experiment=rpctcn_lite_phantom was removed; run: python -m forcevision "
        "experiment=rpctcn_lite_liver data=synthetic_phantom debug=fast"
    )
