"""The config tree is found from a clone and from an installed wheel's package folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from forcevision.utils import paths


def test_clone_layout_finds_top_level_conf():
    assert (paths.config_dir() / "train.yaml").is_file()
    assert paths.config_dir().is_absolute()


def test_wheel_layout_prefers_packaged_conf(tmp_path, monkeypatch):
    pkg = tmp_path / "site-packages" / "forcevision"
    (pkg / "conf").mkdir(parents=True)
    (pkg / "conf" / "train.yaml").write_text("task_name: x\n")
    monkeypatch.setattr(paths, "_PACKAGE_DIR", pkg)
    assert paths.config_dir() == pkg / "conf"


def test_missing_conf_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "_PACKAGE_DIR", tmp_path / "nowhere" / "forcevision")
    with pytest.raises(FileNotFoundError, match="config tree"):
        paths.config_dir()


@pytest.mark.slow
def test_built_wheel_carries_the_config_tree(tmp_path):
    import subprocess
    import sys
    import zipfile

    repo = Path(__file__).resolve().parents[2]
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(tmp_path), str(repo)],
        check=True,
        capture_output=True,
    )
    (wheel,) = tmp_path.glob("forcevision-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "forcevision/conf/train.yaml" in names
    assert "forcevision/conf/experiment/rpctcn_liver.yaml" in names
