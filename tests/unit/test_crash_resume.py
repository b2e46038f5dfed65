"""Crash safety and determinism of training: the same seed and config give the same metrics.json key by key,
and a run killed with SIGKILL mid-epoch, started again in its run dir, resumes from checkpoints/last.ckpt
and ends with the metrics of a run never interrupted (dropout on, so the restored RNG state matters)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from forcevision.runner.resume import LAST_CHECKPOINT, resume_checkpoint

#: a small composition with shuffling and dropout (both need restoring for an identical resume)
OVERRIDES = [
    "experiment=contact_tcn_liver",
    "debug=fast",
    "trainer.fast_dev_run=false",
    "trainer.max_epochs=4",
    "+model.temporal.dropout=0.3",
    "seed=3",
    "data.synthetic.frames=512",  # epochs long enough (about 0.8 s here) to be killed inside one
]
#: metrics.json entries that may differ between two identical runs
VOLATILE = {"wall_time_s"}


def _flat(node: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in node.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _differences(a: dict, b: dict) -> dict:
    fa, fb = _flat(a), _flat(b)
    return {
        k: (fa.get(k), fb.get(k))
        for k in fa.keys() | fb.keys()
        if k not in VOLATILE and fa.get(k) != fb.get(k)
    }


def _epoch_of(checkpoint: Path) -> int | None:
    """The epoch of a checkpoint file once it is whole (Lightning writes it in place, so it can be
    caught half-written), else None."""
    try:
        return int(torch.load(checkpoint, map_location="cpu", weights_only=True)["epoch"])
    except (OSError, RuntimeError, EOFError, KeyError):
        return None


def _command(run_dir: Path, cache: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "forcevision",
        *OVERRIDES,
        f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={cache}",
    ]


def _env() -> dict:
    return {**os.environ, "PYTHONUNBUFFERED": "1"}


def test_same_seed_and_config_give_identical_metrics_json(compose, tmp_path):
    from forcevision.cli.train import run

    metrics = []
    for name in ("first", "second"):
        cfg = compose([*OVERRIDES, f"paths.output_dir={tmp_path / name}"])
        run(cfg)
        metrics.append(json.loads((tmp_path / name / "metrics.json").read_text()))
    assert len(_flat(metrics[0])) > 30 and metrics[0]["test"]["mae"] > 0
    assert _differences(*metrics) == {}


def test_sigkill_mid_epoch_then_rerun_resumes_and_matches_an_uninterrupted_run(tmp_path):
    cache = tmp_path / "cache"
    whole = subprocess.run(
        _command(tmp_path / "whole", cache), capture_output=True, text=True, env=_env(), timeout=600
    )
    assert whole.returncode == 0, whole.stdout[-2000:] + whole.stderr[-2000:]
    run_dir = tmp_path / "killed"
    last = run_dir / LAST_CHECKPOINT
    with open(tmp_path / "killed.log", "w") as log:
        proc = subprocess.Popen(_command(run_dir, cache), stdout=log, stderr=subprocess.STDOUT, env=_env())
        try:
            deadline = time.monotonic() + 600
            while _epoch_of(last) is None and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.2)  # into the next epoch (an epoch of this run takes about 0.8 s here)
            proc.send_signal(signal.SIGKILL)
        finally:
            proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, (tmp_path / "killed.log").read_text()[-2000:]
    assert not (run_dir / "metrics.json").exists()  # it really died before the end
    interrupted_at = _epoch_of(last)
    assert interrupted_at is not None and interrupted_at < 3  # epochs were left to train after the resume

    resumed = subprocess.run(
        _command(run_dir, cache), capture_output=True, text=True, env=_env(), timeout=600
    )
    assert resumed.returncode == 0, resumed.stdout[-2000:] + resumed.stderr[-2000:]
    assert f"resuming from {last}" in resumed.stdout
    expected = json.loads((tmp_path / "whole" / "metrics.json").read_text())
    got = json.loads((run_dir / "metrics.json").read_text())
    # tolerance: none needed on one CPU (the same ops in the same order); stated as exact equality
    assert _differences(expected, got) == {}
    curves = (run_dir / "curves.csv").read_text().splitlines()
    assert curves == (tmp_path / "whole" / "curves.csv").read_text().splitlines() and len(curves) == 5


def test_resume_options_name_what_is_wrong(compose, tmp_path):
    cfg = compose([*OVERRIDES, f"paths.output_dir={tmp_path}"])
    assert resume_checkpoint(cfg, tmp_path) is None  # nothing to resume
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / LAST_CHECKPOINT).write_bytes(b"")
    assert resume_checkpoint(cfg, tmp_path) == str(tmp_path / LAST_CHECKPOINT)
    cfg.ckpt_path = "last"
    assert resume_checkpoint(cfg, tmp_path) == str(tmp_path / LAST_CHECKPOINT)
    cfg.ckpt_path = str(tmp_path / "nope.ckpt")
    with pytest.raises(FileNotFoundError, match="ckpt_path: .*nope.ckpt.* is not a file"):
        resume_checkpoint(cfg, tmp_path)
    cfg.ckpt_path = None
    cfg.resume = "never"
    assert resume_checkpoint(cfg, tmp_path) is None
    cfg.resume = "sometimes"
    with pytest.raises(ValueError, match="resume: unknown mode 'sometimes'; valid: auto, never"):
        resume_checkpoint(cfg, tmp_path)
    cfg.resume = "auto"
    from omegaconf import OmegaConf

    previous = OmegaConf.to_container(cfg, resolve=True)
    previous["seed"] = 4
    (tmp_path / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(previous)))
    with pytest.raises(ValueError, match="another config; changed: seed. Resume it with the same config"):
        resume_checkpoint(cfg, tmp_path)
