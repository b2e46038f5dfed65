"""Killed midway (a real SIGKILL of a subprocess), store writing and feature-cache building leave nothing
corrupt behind: every store and cache file that exists reads back whole, half-written ones only ever lie
under hidden temporary names that readers skip, and a re-run completes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from forcevision.data.loading import load_recordings
from forcevision.data.store import open_store


def _kill_when(cmd: list[str], ready: Callable[[], bool], log: Path, timeout: float = 600) -> None:
    """Run ``cmd``; SIGKILL it as soon as ``ready()`` holds (it must still be running then)."""
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env={**os.environ})
        try:
            deadline = time.monotonic() + timeout
            while not ready() and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.005)
            proc.send_signal(signal.SIGKILL)
        finally:
            proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, f"it finished before the kill: {log.read_text()[-1500:]}"


def _visible(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if not p.name.startswith(".")) if folder.is_dir() else []


def test_synth_killed_while_writing_stores_leaves_only_whole_stores(tmp_path):
    out = tmp_path / "stores"
    cmd = [
        sys.executable, "-m", "forcevision.synth", f"out={out}", "n_recordings=4", "frames=90",
        "rgb_size=224", "depth_size=151", f"hydra.run.dir={tmp_path / 'run'}",
    ]  # fmt: skip

    def writing() -> bool:  # a store is being written: its hidden temporary folder exists
        return out.is_dir() and any(p.name.startswith(".") for p in out.iterdir())

    _kill_when(cmd, writing, tmp_path / "killed.log")
    written = _visible(out)
    assert len(written) < 4  # killed midway
    half_written = [p for p in out.iterdir() if p.name.startswith(".")]
    assert half_written  # the store being written when the kill came, under its hidden temporary name
    for store in written:  # each visible store is complete and passes its checks
        assert len(open_store(store, mmap=False)) == 90
    if written:  # the readers skip the hidden half-written store
        assert [r.name for r in load_recordings({"root": str(out)})] == [p.name for p in written]
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stdout[-1500:] + rerun.stderr[-1500:]
    recordings = load_recordings({"root": str(out)})
    assert len(recordings) == 4 and all(len(r) == 90 for r in recordings)


def test_training_killed_while_building_the_feature_cache_leaves_a_readable_cache(tmp_path):
    cache = tmp_path / "cache"
    cmd = [
        sys.executable, "-m", "forcevision", "model=pc_tcn", "debug=fast",
        "trainer.fast_dev_run=false", "trainer.max_epochs=1",  # the whole cache (fast_dev_run encodes 1 batch)
        "data.synthetic.n_recordings=4", f"paths.cache_dir={cache}", f"hydra.run.dir={tmp_path / 'run'}",
    ]  # fmt: skip

    def entries() -> list[Path]:
        return [p for d in _visible(cache) for p in _visible(d)]

    _kill_when(cmd, lambda: len(entries()) >= 1, tmp_path / "killed.log")
    for path in entries():  # every entry under its final name is a whole array
        array = np.load(path, allow_pickle=False)
        assert array.ndim == 2 and np.isfinite(array).all()
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stdout[-1500:] + rerun.stderr[-1500:]
    assert len(entries()) == 4  # one per recording for the one encoder, the killed run's reused or rebuilt
