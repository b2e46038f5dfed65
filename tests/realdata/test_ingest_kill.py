"""Ingest killed with SIGKILL while writing its store (the shared real sample, 700 frames) leaves no
store behind, only a hidden temporary folder that readers skip; a re-run writes the whole store."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from forcevision.data.loading import load_recordings
from forcevision.data.store import open_store
from tests.conftest import LIVER_SAMPLE, requires_shared
from tests.unit.test_kill_safety import _kill_when

pytestmark = requires_shared


def test_ingest_killed_while_writing_the_store_leaves_nothing_half_read(tmp_path: Path) -> None:
    out = tmp_path / "stores" / "liver-1-1"
    cmd = [
        sys.executable, "-m", "forcevision.cli.ingest", "format=gao2018", f"source={LIVER_SAMPLE}", f"out={out}",
        "show=false", f"hydra.run.dir={tmp_path / 'run'}",
    ]  # fmt: skip

    def writing() -> bool:
        return out.parent.is_dir() and any(p.name.startswith(".") for p in out.parent.iterdir())

    _kill_when(cmd, writing, tmp_path / "killed.log")
    assert not out.exists()  # no store under the final name
    assert [p for p in out.parent.iterdir() if p.name.startswith(".")]  # the half-written one, hidden
    with pytest.raises(ValueError, match="holds no recording"):  # the hidden folder is not read as one
        load_recordings({"root": str(out.parent)})
    import subprocess

    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    assert rerun.returncode == 0, rerun.stdout[-1500:] + rerun.stderr[-1500:]
    assert len(open_store(out)) == 700
