"""The package's configs reach forcevision's Hydra tree through its search-path plugin, pass forcevision's
config validation as written, and a ``debug=fast`` fit runs on them (in process)."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import fv_setnets
import pytest
from hydra._internal.config_search_path_impl import ConfigSearchPathImpl
from hydra_plugins.fv_setnets_searchpath import CONFIG_PATH, PROVIDER, SetnetsSearchPathPlugin
from omegaconf import OmegaConf

from forcevision import discovery
from forcevision.paths import config_dir
from forcevision.registry import REGISTRIES
from forcevision.validation import ConfigKeyError, check_composition

fv_setnets.register()  # what forcevision's discovery calls through the entry point of an installed package
CONF = Path(__file__).resolve().parents[1] / "src" / "fv_setnets" / "conf"


def _entries(search_path: ConfigSearchPathImpl) -> list[tuple[str, str]]:
    return [(e.provider, e.path) for e in search_path.get_path()]


@pytest.mark.parametrize("main", [str(config_dir()), f"file://{config_dir()}"])
def test_the_search_path_plugin_adds_the_configs_after_forcevisions_own(main):
    search_path = ConfigSearchPathImpl()
    search_path.append("main", main)
    SetnetsSearchPathPlugin().manipulate_search_path(search_path)
    assert _entries(search_path) == [("main", main), (PROVIDER, CONFIG_PATH)]  # built-in options win


def test_the_search_path_plugin_leaves_other_hydra_apps_alone(tmp_path):
    search_path = ConfigSearchPathImpl()
    search_path.append("main", f"file://{tmp_path}")
    SetnetsSearchPathPlugin().manipulate_search_path(search_path)
    assert _entries(search_path) == [("main", f"file://{tmp_path}")]


def test_the_autoload_switch_hides_the_configs_with_the_components(monkeypatch):
    """FORCEVISION_DISABLE_PLUGIN_AUTOLOAD=1 skips the entry point, so the configs go too."""
    monkeypatch.setenv(discovery.DISABLE_ENV, "1")
    search_path = ConfigSearchPathImpl()
    search_path.append("main", str(config_dir()))
    SetnetsSearchPathPlugin().manipulate_search_path(search_path)
    assert _entries(search_path) == [("main", str(config_dir()))]


def test_reading_the_configs_runs_no_component_code():
    """Hydra imports ``fv_setnets.conf`` (and every ``hydra_plugins`` module, in every Hydra app): no torch."""
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); "
        "import fv_setnets.conf, hydra_plugins.fv_setnets_searchpath; "
        "assert 'torch' not in sys.modules and 'fv_setnets.dgcnn' not in sys.modules, sorted(sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(CONF.parents[1])], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]


@pytest.mark.parametrize("path", sorted((CONF / "model").glob("*/*.yaml")), ids=lambda p: p.stem)
def test_each_component_yaml_is_a_valid_component_config(path):
    """A component YAML is named after its component, and its keys are the constructor's."""
    registry = next(r for r in REGISTRIES.values() if r.group == f"model/{path.parent.name}")
    node = OmegaConf.to_container(OmegaConf.load(path))
    assert node["name"] == path.stem
    entry, kwargs = registry.validate(node, config_key=str(path))
    assert set(kwargs) <= set(entry.defaults(registry.injected))


def test_the_encoder_is_an_option_of_a_builtin_experiment_as_its_yaml_says(compose_train):
    """`model=pc_tcn model/encoder@model.encoders.points=dgcnn`: the plugin's YAML, as written
    (not merged with the auto-generated node of the same name, which Hydra would do with a warning)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = compose_train(
            ["model=pc_tcn", "model/encoder@model.encoders.points=dgcnn", "debug=fast"]
        )
    assert not [w for w in caught if "ConfigStore schema" in str(w.message)]
    written = OmegaConf.to_container(OmegaConf.load(CONF / "model" / "encoder" / "dgcnn.yaml"))
    assert OmegaConf.to_container(cfg.model.encoders.points) == written
    check_composition(cfg)  # forcevision's strict key and composition checks


@pytest.mark.parametrize("experiment", sorted(p.stem for p in (CONF / "experiment").glob("*.yaml")))
def test_the_packages_experiments_compose_and_validate(compose_train, experiment):
    cfg = compose_train([f"experiment={experiment}", "debug=fast"])
    assert cfg.task_name == experiment
    assert cfg.model.encoders.points.name == "dgcnn"
    check_composition(cfg)


def test_a_typo_in_a_config_over_the_packages_options_fails_naming_the_key(compose_train, tmp_path):
    """forcevision's strict checks cover the package's options: a key dgcnn does not take is named."""
    folder = tmp_path / "extra" / "experiment"
    folder.mkdir(parents=True)
    (folder / "typo.yaml").write_text(
        "# @package _global_\ndefaults:\n  - override /model: dgcnn_tcn\nmodel:\n  encoders:\n"
        "    points: {kk: 4}\n"
    )
    cfg = compose_train([f"hydra.searchpath=[file://{tmp_path / 'extra'}]", "experiment=typo", "debug=fast"])
    with pytest.raises(
        ConfigKeyError, match=r"model\.encoders\.points\.kk: unknown key.*did you mean.*\bk\b"
    ):
        check_composition(cfg)


def test_a_fast_fit_on_all_three_components(compose_train):
    """`experiment=dgcnn_transformer_liver debug=fast`: dgcnn + state → gated_sum → causal_transformer."""
    from forcevision.train import run

    cfg = compose_train(["experiment=dgcnn_transformer_liver", "debug=fast", "logger=none"])
    metrics = run(cfg)
    assert metrics["test"]["n"] > 0 and metrics["test"]["mae"] is not None
    out = Path(cfg.paths.output_dir)
    written = json.loads((out / "metrics.json").read_text())
    assert written["test"]["n"] == metrics["test"]["n"]
    resolved = OmegaConf.load(out / "config.yaml").model
    assert (resolved.fusion.name, resolved.temporal.name) == ("gated_sum", "causal_transformer")
