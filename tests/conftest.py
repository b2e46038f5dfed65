"""Shared test helpers: paths, Hydra composition of the real config tree, and the shared real data."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = (REPO / ".." / "shared").resolve()
LIVER_SAMPLE = SHARED / "data" / "gao2018-liver-1-1"

# tests never reach the network: pretrained weights resolve offline (auto → random init, with a warning)
os.environ.setdefault("FORCEVISION_OFFLINE", "1")
# entry points run without hydra.run.dir (ingest, synth, ablation) write their run folders here, not in the cwd
os.environ.setdefault("FORCEVISION_OUTPUTS", tempfile.mkdtemp(prefix="forcevision-test-outputs-"))
# under pytest-xdist (make test: one worker per core) each worker computes on one thread, and so do the
# processes it starts: two workers with a thread pool each would oversubscribe the cores
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)


def compose_train(overrides: list[str], output_dir: Path, config_name: str = "train"):
    """Compose ``conf/<config_name>.yaml`` like the CLI does, with the run dir set to ``output_dir``."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from forcevision.config.components import register_component_configs
    from forcevision.utils.paths import config_dir

    register_component_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=overrides, return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(output_dir)
        cfg.hydra.runtime.cwd = str(REPO)
        cfg.hydra.job.num = 0
    HydraConfig.instance().set_config(cfg)
    return cfg


@pytest.fixture
def compose(tmp_path):
    """``compose(overrides)`` → a resolved-able train config whose outputs go to a temporary folder."""

    def _compose(overrides: list[str]):
        cache = (
            []
            if any(o.startswith("paths.cache_dir=") for o in overrides)
            else [f"paths.cache_dir={tmp_path / 'cache'}"]
        )
        return compose_train([*overrides, *cache], tmp_path / "run")

    return _compose


def run_multirun(tmp_path: Path, overrides: list[str]) -> list[dict]:
    """``python -m forcevision -m <overrides>`` in a subprocess (offline, no logger, its own feature cache
    under ``tmp_path``); the jobs' metrics.json in job order."""
    sweep = tmp_path / "sweep"
    cmd = [
        sys.executable, "-m", "forcevision", "-m", *overrides,
        "logger=none", f"hydra.sweep.dir={sweep}", f"paths.cache_dir={tmp_path / 'cache'}",
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCEVISION_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = sorted(sweep.glob("*/metrics.json"), key=lambda p: int(p.parent.name))
    return [json.loads(p.read_text()) for p in jobs]


def train_on_liver_sample(tmp_path: Path, overrides: list[str], seed: int) -> tuple[dict, dict]:
    """Train one seed on the shared real sample (blocked split, ``encoder_seed=0``, a feature cache shared by
    the seeds under ``tmp_path``) in ``tmp_path/seed<seed>``: (the returned metrics, the metrics.json)."""
    from forcevision.cli.train import run

    out = tmp_path / f"seed{seed}"
    cfg = compose_train(
        [
            *overrides,
            "data=gao2018",
            f"data.root={LIVER_SAMPLE}",
            "logger=none",
            "encoder_seed=0",
            f"seed={seed}",
            f"paths.cache_dir={tmp_path / 'cache'}",
        ],
        out,
    )
    metrics = run(cfg)
    return metrics, json.loads((out / "metrics.json").read_text())


def window_module_forces(module, recording):
    """The module's forces for every full window of ``recording``, batched as training batches them."""
    import torch
    from torch.utils.data import DataLoader

    from forcevision.data.datasets import WindowDataset, collate_windows
    from forcevision.data.windows import WindowSpec
    from forcevision.inference.backends import TorchBackend

    backend = TorchBackend(module)  # the window and point-cloud spec as inference reads them
    spec = WindowSpec(backend.lookbehind, backend.lookahead)
    targets = [(0, spec.targets(len(recording)))]
    dataset = WindowDataset([recording], targets, spec, module.estimator.input_keys, backend.points)
    with torch.no_grad():
        return torch.cat([module(b) for b in DataLoader(dataset, batch_size=8, collate_fn=collate_windows)])


requires_shared = pytest.mark.skipif(
    not LIVER_SAMPLE.is_dir(), reason=f"the shared real sample is absent ({LIVER_SAMPLE})"
)


def tiny_recording(n: int, name: str = "r", **meta: object):
    """A recording of ``n`` 2×2 frames with zero force (splits, windows and datasets need no pixels)."""
    import numpy as np

    from forcevision.data.recording import Intrinsics, Recording

    return Recording(
        name=name,
        rgb=np.zeros((n, 2, 2, 3), np.uint8),
        depth=np.zeros((n, 2, 2), np.uint16),
        force=np.zeros((n, 3), np.float32),
        t=np.arange(n, dtype=np.int64),
        intrinsics=Intrinsics(1.0, 1.0, 0.0, 0.0),
        meta=dict(meta),
    )


def fuzz(n: int):
    """Reproducible, bounded hypothesis settings (no example database, same inputs on every run);
    ``FORCEVISION_FUZZ_SCALE=10`` runs ten times the examples, for a deeper search by hand."""
    from hypothesis import HealthCheck, settings

    return settings(
        max_examples=n * int(os.environ.get("FORCEVISION_FUZZ_SCALE", "1")),
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )
