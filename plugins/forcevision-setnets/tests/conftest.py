"""Run the plugin's tests from a clone (package not installed) as well as with the package installed.

Not installed, ``src/`` goes on ``sys.path`` before anything composes: then ``fv_setnets`` imports and
Hydra's plugin scan finds ``hydra_plugins/fv_setnets_searchpath`` there, as it would in site-packages.
What only an installed distribution has (its entry point) is tested on a real install, in a temporary
``--target`` folder (the ``installed`` fixture).
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
REPO = PACKAGE_ROOT.parents[1]
SRC = PACKAGE_ROOT / "src"

if importlib.util.find_spec("fv_setnets") is None:
    sys.path.insert(0, str(SRC))


@pytest.fixture
def setnets_search_path() -> None:
    """The plugin's SearchPathPlugin registered with Hydra (idempotent), as an install leaves it.

    Hydra scans ``hydra_plugins`` once per process; registering makes the in-process tests independent of
    whether that scan ran before ``src/`` reached ``sys.path``.
    """
    from hydra.core.plugins import Plugins
    from hydra_plugins.fv_setnets_searchpath import SetnetsSearchPathPlugin

    Plugins.instance().register(SetnetsSearchPathPlugin)


@pytest.fixture
def compose_train(tmp_path, setnets_search_path) -> Callable[[list[str]], object]:
    """``compose_train(overrides)`` → the train config as ``python -m forcevision`` composes it, with the
    run dir and the feature cache in ``tmp_path`` (the Hydra job config set, so the pipeline can run it)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from forcevision.config import prepare_composition
    from forcevision.paths import config_dir

    def _compose(overrides: list[str]):
        overrides = [*overrides, f"paths.cache_dir={tmp_path / 'cache'}"]
        GlobalHydra.instance().clear()
        prepare_composition(overrides, config_name="train")
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
            cfg = compose(config_name="train", overrides=overrides, return_hydra_config=True)
        with open_dict(cfg):
            cfg.hydra.runtime.output_dir = str(tmp_path / "run")
            cfg.hydra.runtime.cwd = str(tmp_path)
            cfg.hydra.job.num = 0
        HydraConfig.instance().set_config(cfg)
        return cfg

    return _compose


@pytest.fixture(scope="session")
def installed(tmp_path_factory) -> Path:
    """The package ``pip install``-ed into a temporary folder as a wheel lands in site-packages (offline, no
    dependencies, built by the environment's hatchling); put the folder on PYTHONPATH to use it."""
    pytest.importorskip("hatchling", reason="hatchling builds the package (pip install hatchling)")
    target = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index",
         "--disable-pip-version-check", "--quiet", "--target", str(target), str(PACKAGE_ROOT)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return target
