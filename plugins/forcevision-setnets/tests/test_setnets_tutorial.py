"""docs/plugins.md "Ship a plugin package" is followed as written: its file tree is the package, its quoted
files are the package's, and its commands run on a real install (in a temporary ``--target`` folder)."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from forcevision.paths import config_dir

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
REPO = PACKAGE_ROOT.parents[1]
DOC = REPO / "docs" / "plugins.md"
SECTION = "## Ship a plugin package"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```$", re.M | re.S)


def tutorial() -> str:
    """The tutorial section of docs/plugins.md (to the next level-2 heading)."""
    text = DOC.read_text(encoding="utf-8")
    assert SECTION in text, f"{DOC}: the section '{SECTION}' is missing"
    body = text.split(SECTION, 1)[1]
    return body.split("\n## ", 1)[0]


def blocks(language: str) -> list[str]:
    """The tutorial's fenced code blocks of one language."""
    return [code for lang, code in FENCE.findall(tutorial()) if lang == language]


def commands() -> list[str]:
    """Every command line of the tutorial's ``bash`` blocks, in order."""
    return [line.strip() for code in blocks("bash") for line in code.splitlines() if line.strip()]


def layout_paths(tree: str) -> set[str]:
    """File paths (relative to the repository) of an indented tree: two spaces a level, folders end in /."""
    stack: list[str] = []
    files = set()
    for line in tree.splitlines():
        if not line.strip():
            continue
        depth = (len(line) - len(line.lstrip())) // 2
        name = line.strip()
        stack = [*stack[:depth], name]
        if not name.endswith("/"):
            files.add("".join(stack))
    return files


def package_files() -> set[str]:
    """The package's files as the repository tracks them (no caches, no build output)."""
    skip = {"__pycache__", ".pytest_cache", "build", "dist"}
    return {
        p.relative_to(REPO).as_posix()
        for p in PACKAGE_ROOT.rglob("*")
        if p.is_file() and not skip & set(p.relative_to(PACKAGE_ROOT).parts) and p.suffix != ".pyc"
    }


# -- the doc is the package -------------------------------------------------------------------------
def test_the_tutorials_file_tree_is_the_package():
    (tree,) = blocks("text")
    assert layout_paths(tree) == package_files()


@pytest.mark.parametrize("language", ["python", "toml", "yaml"])
def test_the_files_the_tutorial_quotes_are_the_packages(language):
    """A quoted block starts with ``# <path>``; its parts (between ``# ...`` lines) are in that file, in order."""
    quoted = blocks(language)
    assert quoted, f"no {language} block in the tutorial"
    for code in quoted:
        first, _, rest = code.partition("\n")
        path = REPO / first.removeprefix("# ").strip()
        assert path.is_file(), f"the tutorial quotes {path}, which does not exist"
        text, at = path.read_text(encoding="utf-8"), 0
        for part in re.split(r"^\s*# \.\.\.\n", rest, flags=re.M):
            found = text.find(part, at)
            assert found >= 0, f"{path} does not contain, as quoted in {DOC.name}:\n{part}"
            at = found + len(part)


def test_the_tutorials_commands_name_this_package():
    cmds = commands()
    assert "pip install -e plugins/forcevision-setnets" in cmds
    assert (
        "python -m forcevision model=pc_tcn model/encoder@model.encoders.points=dgcnn debug=fast"
        in cmds
    )
    for cmd in cmds:
        tokens = shlex.split(cmd)
        assert tokens[:3] in (["pip", "install", "-e"], ["python", "-m", "pytest"]) or tokens[:2] == [
            "python",
            "-m",
        ]
        if tokens[0] == "pip" or tokens[2] == "pytest":
            assert (REPO / tokens[-1]).resolve() == PACKAGE_ROOT, cmd


# -- the install and the commands ------------------------------------------------------------------
#: what a fresh process sees of the install: the entry point (importlib.metadata) and the search path that
#: Hydra builds for forcevision's tree after scanning ``hydra_plugins`` (no torch import: about a second)
PROBE = """
import json
from importlib.metadata import entry_points
from hydra._internal.config_repository import ConfigRepository
from hydra._internal.utils import create_config_search_path
from forcevision.paths import config_dir

(ep,) = [e for e in entry_points(group="forcevision.plugins") if e.name == "setnets"]
search_path = create_config_search_path(str(config_dir()))
repo = ConfigRepository(search_path)
print(json.dumps({
    "entry_point": [ep.value, ep.dist.name],
    "search_path": [[e.provider, e.path] for e in search_path.get_path()],
    "experiment": repo.config_exists("experiment/dgcnn_transformer_liver.yaml"),
}))
"""


def _env(site: Path) -> dict[str, str]:
    """The environment of a user's shell with the package installed in ``site`` and the forcevision under
    test importable (this checkout, wherever another copy may be installed)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FORCEVISION_")}
    env.update(PYTHONPATH=os.pathsep.join([str(site), str(REPO)]), FORCEVISION_OFFLINE="1", COLUMNS="200")
    return env


def test_an_install_is_found_by_importlib_metadata_and_hydra(installed, tmp_path):
    """``pip install`` of the package: a fresh process finds its entry point and its configs."""
    proc = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, cwd=tmp_path, env=_env(installed)
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    seen = json.loads(proc.stdout)
    assert seen["entry_point"] == ["fv_setnets:register", "forcevision-setnets"]
    path = seen["search_path"]
    ours, main = ["forcevision-setnets", "pkg://fv_setnets.conf"], ["main", str(config_dir())]
    assert ours in path and path.index(main) < path.index(ours)  # after forcevision's own tree
    assert seen["experiment"] is True


def _check_listing(proc: subprocess.CompletedProcess, run_dirs: list[Path]) -> None:
    assert "plugins loaded: setnets (entry point of forcevision-setnets 0.1.0)" in proc.stdout
    for name in ("dgcnn", "gated_sum", "causal_transformer"):
        assert re.search(rf"│ {name}\s+│ fv_setnets\.\w+ \(forcevision-setnets\)", proc.stdout), name


def _check_composition(proc: subprocess.CompletedProcess, run_dirs: list[Path]) -> None:
    assert "task_name: dgcnn_transformer_liver" in proc.stdout
    assert "name: gated_sum" in proc.stdout and "name: causal_transformer" in proc.stdout
    assert "ConfigStore schema" not in proc.stderr  # the YAML is the option, not merged with a node


def _check_fit(proc: subprocess.CompletedProcess, run_dirs: list[Path]) -> None:
    (run_dir,) = run_dirs
    assert json.loads((run_dir / "metrics.json").read_text())["test"]["n"] > 0
    assert "name: dgcnn" in (run_dir / "config.yaml").read_text()


def _check(cmd: str):
    if re.search(r"forcevision[ .]plugins\b", cmd):  # python -m forcevision plugins (or the old module form)
        return _check_listing
    return _check_composition if "--cfg job" in cmd else _check_fit


@pytest.mark.slow  # each imports torch and forcevision; the fits take 12-30 s on 2 shared cores
@pytest.mark.parametrize("cmd", [c for c in commands() if c.startswith("python -m forcevision")])
def test_the_tutorials_commands_run_on_the_install(installed, tmp_path, cmd):
    """Each ``python -m forcevision…`` command of the tutorial, as written, in a shell with the package
    installed (``PYTHONPATH=<target>``) and a fresh working directory (outputs land there)."""
    tokens = shlex.split(cmd)
    proc = subprocess.run(
        [sys.executable, *tokens[1:]], capture_output=True, text=True, cwd=tmp_path, env=_env(installed)
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    _check(cmd)(proc, [p.parent for p in (tmp_path / "outputs").glob("*/*/metrics.json")])
