"""The docs site builds with mkdocs-material in strict mode, and its reference pages come from the code."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytest.importorskip("mkdocs")
pytest.importorskip("material")

ROOT = Path(__file__).resolve().parents[2]
ENV = {"NO_MKDOCS_2_WARNING": "1"}


def _build(config: Path, site: Path) -> subprocess.CompletedProcess:
    import os

    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "--site-dir", str(site)],
        cwd=config.parent,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **ENV},
    )


def _nav_pages(nav: list) -> list[str]:
    pages: list[str] = []
    for item in nav:
        for value in item.values() if isinstance(item, dict) else [item]:
            pages += _nav_pages(value) if isinstance(value, list) else [value]
    return pages


def test_site_builds_strict_with_generated_reference(tmp_path):
    done = _build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert done.returncode == 0, done.stderr[-4000:]
    from forcevision.registry import REGISTRIES, discovery

    discovery.ensure_discovered()
    reference = (tmp_path / "site" / "configuration.html").read_text()
    for registry in REGISTRIES.values():
        for entry in registry.entries():
            if entry.module.startswith("forcevision.user_plugins") or entry.distribution is None:
                continue  # a test's ./plugins module or a clone's uninstalled example: not in the build's process
            assert f"<code>{entry.name}</code>" in reference, entry.name
    experiments = (tmp_path / "site" / "experiments.html").read_text()
    for path in (ROOT / "conf" / "experiment").glob("*.yaml"):
        assert f"<code>{path.stem}</code>" in experiments, path.stem
    for page in (
        "quickstart",
        "architecture",
        "data-format",
        "synthetic",
        "plugins",
        "results",
        "performance",
        "reliability",
        "sweeps",
        "scale-out",
    ):
        assert (tmp_path / "site" / f"{page}.html").is_file(), page


def test_every_docs_page_is_in_the_nav_and_generated_pages_are_not_committed():
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    nav = set(_nav_pages(config["nav"]))
    on_disk = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md")}
    from forcevision.docsite.reference import PAGES

    assert on_disk | set(PAGES) == nav
    assert not on_disk & set(PAGES)  # generated at build time only


def test_strict_build_fails_on_a_broken_link(tmp_path):
    """The strictness is real: a page linking to a missing page stops the build."""
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text("# Home\n\nSee [the missing page](missing.md).\n")
    config = tmp_path / "mkdocs.yml"
    own = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    config.write_text(
        yaml.safe_dump(
            {k: own[k] for k in ("site_name", "strict", "validation", "theme")} | {"nav": ["index.md"]}
        )
    )
    done = _build(config, tmp_path / "site")
    assert done.returncode != 0
    assert re.search(r"missing\.md", done.stdout + done.stderr)


def test_readme_says_how_to_build_the_site():
    readme = (ROOT / "README.md").read_text()
    assert "make docs" in readme and "mkdocs" in readme
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^docs:", makefile, re.M) and "mkdocs build --strict" in makefile
