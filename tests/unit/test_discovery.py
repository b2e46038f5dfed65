"""Plugin discovery: folders, entry points, idempotence, the opt-out switch, failures, spawned workers."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from forcevision.registry import ENCODERS, UnknownComponentError, discovery

REPO = Path(__file__).resolve().parents[2]

PLUGIN_SRC = '''
"""A third-party encoder: mean colour of a few image patches."""
import torch
from torch import nn
from forcevision.models.base import Encoder
from forcevision.registry import ENCODERS


@ENCODERS.register("{name}")
class PatchColour(Encoder):
    input_key = "rgb"

    def __init__(self, grid: int = 2, scale: float = 1.0) -> None:
        super().__init__()
        self.grid = grid
        self.out_dim = 3 * grid * grid
        self.proj = nn.Identity()
        self.scale = nn.Parameter(torch.tensor(float(scale)))

    def forward(self, x):
        x = x.float() / 255.0
        pooled = nn.functional.adaptive_avg_pool2d(x, self.grid)
        return self.proj(pooled.flatten(1)) * self.scale
'''


def write_plugin_folder(root: Path, name: str = "patch_colour", module: str = "my_encoders") -> Path:
    folder = root / "plugins"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{module}.py").write_text(PLUGIN_SRC.format(name=name))
    return folder


def write_installed_distribution(site: Path, name: str = "ep_patch_colour", broken: bool = False) -> Path:
    """A distribution as pip leaves it: a package plus ``*.dist-info`` with entry_points.txt."""
    pkg = site / "fv_thirdparty"
    pkg.mkdir(parents=True, exist_ok=True)
    body = (
        "raise ImportError('needs libfoo 9 which is not installed')\n"
        if broken
        else PLUGIN_SRC.format(name=name)
    )
    (pkg / "__init__.py").write_text(body)
    info = site / "fv_thirdparty-1.2.3.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fv-thirdparty\nVersion: 1.2.3\n")
    (info / "entry_points.txt").write_text("[forcevision.plugins]\nthirdparty = fv_thirdparty\n")
    (info / "top_level.txt").write_text("fv_thirdparty\n")
    return site


@pytest.fixture
def fresh_discovery(monkeypatch):
    """Run discovery afresh and remove what the test registered."""
    discovery.load_builtins()
    before = set(ENCODERS._entries)
    discovery.reset_for_tests()
    monkeypatch.setenv(discovery.PATH_ENV, "")  # restored after the test, whatever discovery sets
    import forcevision.user_plugins as ns

    monkeypatch.setattr(ns, "__path__", [])
    yield
    for name in set(ENCODERS._entries) - before:
        ENCODERS.unregister(name)
    for mod in [m for m in sys.modules if m.startswith(("fv_thirdparty", "forcevision.user_plugins."))]:
        del sys.modules[mod]
    discovery.reset_for_tests()


def test_plugin_folder_is_discovered_idempotently(tmp_path, fresh_discovery):
    folder = write_plugin_folder(tmp_path)
    discovery.discover(plugin_dirs=[folder])
    discovery.discover(plugin_dirs=[folder])  # a second run must not raise "registered twice"
    entry = ENCODERS.get("patch_colour")
    assert entry.module == "forcevision.user_plugins.my_encoders"
    assert str(folder) in os.environ[discovery.PATH_ENV]


def test_entry_point_plugin_is_discovered(tmp_path, monkeypatch, fresh_discovery):
    site = write_installed_distribution(tmp_path / "site")
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    discovery.discover()
    assert "ep_patch_colour" in ENCODERS
    assert discovery.loaded_plugins()["thirdparty"] == "entry point of fv-thirdparty 1.2.3"


def test_autoload_switch_turns_entry_points_off(tmp_path, monkeypatch, fresh_discovery):
    site = write_installed_distribution(tmp_path / "site")
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    monkeypatch.setenv(discovery.DISABLE_ENV, "1")
    discovery.discover()
    assert "ep_patch_colour" not in ENCODERS
    assert "vgg16" in ENCODERS  # built-ins always load


def test_failed_plugin_warns_then_explains_when_asked_for(tmp_path, monkeypatch, fresh_discovery):
    site = write_installed_distribution(tmp_path / "site", broken=True)
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        discovery.discover()
    texts = [str(w.message) for w in caught]
    assert any("plugin 'thirdparty' failed to load" in t and "libfoo 9" in t for t in texts), texts
    with pytest.raises(UnknownComponentError) as err:
        ENCODERS.get("ep_patch_colour", config_key="model.encoders.rgb.name")
    msg = str(err.value)
    assert "unknown encoder 'ep_patch_colour'" in msg
    assert "plugin 'thirdparty' failed to load: ImportError: needs libfoo 9" in msg


def test_discovery_runs_in_spawned_workers(tmp_path, monkeypatch, fresh_discovery):
    import torch

    folder = write_plugin_folder(tmp_path)
    discovery.discover(plugin_dirs=[folder])  # sets FORCEVISION_PLUGIN_PATH, inherited by workers
    loader = torch.utils.data.DataLoader(
        _NamesDataset(), num_workers=1, multiprocessing_context="spawn", batch_size=None
    )
    (names,) = list(loader)
    assert "patch_colour" in names.split(",") and "vgg16" in names.split(",")


class _NamesDataset:
    """Module-level so a spawned worker can unpickle it."""

    def __len__(self) -> int:
        return 1

    def __getitem__(self, i: int) -> str:
        return ",".join(ENCODERS.names())


def test_plugins_cli_lists_components_with_origin_and_signature(tmp_path):
    folder = write_plugin_folder(tmp_path)
    out = subprocess.run(
        [sys.executable, "-m", "forcevision.cli.plugins", "--json", "--plugin-dir", str(folder)],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    data = json.loads(out.stdout)
    encoders = {row["name"]: row for row in data["components"]["encoders"]}
    assert encoders["patch_colour"]["signature"] == "(grid=2, scale=1.0)"
    assert "forcevision.user_plugins.my_encoders" in encoders["patch_colour"]["origin"]
    assert "forcevision.models.encoders.vgg" in encoders["vgg16"]["origin"]
    heads = {row["name"] for row in data["components"]["temporal_heads"]}
    assert {"tcn", "lstm", "single_frame"} <= heads
    tcn = next(r for r in data["components"]["temporal_heads"] if r["name"] == "tcn")
    assert "in_dim" not in tcn["signature"]  # derived, not configurable


def _run_cli(args: list[str], cwd: Path, pythonpath: list[Path] = ()) -> subprocess.CompletedProcess:
    path = os.pathsep.join(str(p) for p in [REPO, *pythonpath])
    env = {**os.environ, "PYTHONPATH": path, "FORCEVISION_OFFLINE": "1"}
    env.pop(discovery.PATH_ENV, None)
    return subprocess.run(
        [sys.executable, "-m", "forcevision", *args], capture_output=True, text=True, cwd=cwd, env=env
    )


TINY_RUN = [
    "model=rgb_tcn",
    "debug=fast",
    "logger=none",
    "model/temporal=single_frame",
]


def test_third_party_encoders_are_used_in_runs_without_yaml(tmp_path):
    """One encoder from a plugins/ folder, one from an installed distribution's entry point."""
    write_plugin_folder(tmp_path, name="folder_patch_colour")
    site = write_installed_distribution(tmp_path / "site", name="ep_patch_colour")
    for name, extra_path in (("folder_patch_colour", []), ("ep_patch_colour", [site])):
        run_dir = tmp_path / f"run_{name}"
        proc = _run_cli(
            [
                *TINY_RUN,
                f"model/encoder@model.encoders.rgb={name}",
                "model.encoders.rgb.grid=3",
                f"hydra.run.dir={run_dir}",
            ],
            cwd=tmp_path,
            pythonpath=extra_path,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        resolved = (run_dir / "config.yaml").read_text()
        assert f"name: {name}" in resolved and "grid: 3" in resolved
        metrics = json.loads((run_dir / "metrics.json").read_text())
        assert metrics["test"]["n"] > 0
        assert set(metrics["pretrained"]) == {"rgb"}
