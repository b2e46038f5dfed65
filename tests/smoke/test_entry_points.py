"""The train entry's contract with Hydra: plugin folders named on the command line are config options,
and a sweep gets the configured validation metric back (never a test metric)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from forcevision.registry import discovery
from forcevision.runner.pipeline import objective
from tests.unit.test_discovery import TINY_RUN, write_plugin_folder

REPO = Path(__file__).resolve().parents[2]

#: a Hydra callback that records what each job's task function returned (what a sweeper sees)
RECORDER = """
import json
from pathlib import Path
from hydra.experimental.callback import Callback


class RecordReturns(Callback):
    def __init__(self, path: str) -> None:
        self.path = Path(path)

    def on_job_end(self, config, job_return, **kwargs) -> None:
        with open(self.path, "a") as fh:
            fh.write(json.dumps({"dir": config.hydra.runtime.output_dir, "value": job_return.return_value}) + "\\n")
"""


def _forcevision(args: list[str], cwd: Path, pythonpath: list[Path] = ()) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(str(p) for p in [REPO, *pythonpath])}
    env.pop(discovery.PATH_ENV, None)
    env[discovery.DISABLE_ENV] = "1"  # nothing but the folder named on the command line
    return subprocess.run(
        [sys.executable, "-m", "forcevision", *args], capture_output=True, text=True, cwd=cwd, env=env
    )


def test_a_plugins_dirs_component_is_a_config_option_on_the_command_line(tmp_path):
    """`plugins.dirs=[…]` and the component it brings, chosen as a group option, in one command line."""
    folder = write_plugin_folder(tmp_path / "elsewhere", name="dirs_patch_colour")
    run_dir = tmp_path / "run"
    proc = _forcevision(
        [
            *TINY_RUN,
            f"plugins.dirs=[{folder}]",
            "model/encoder@model.encoders.rgb=dirs_patch_colour",
            "model.encoders.rgb.grid=3",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=tmp_path,  # no ./plugins here, and autoload is off: only plugins.dirs can supply it
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    resolved = (run_dir / "config.yaml").read_text()
    assert "name: dirs_patch_colour" in resolved and "grid: 3" in resolved
    assert json.loads((run_dir / "metrics.json").read_text())["test"]["n"] > 0


def test_objective_is_the_validation_metric_and_ignores_test():
    metrics = {"val": {"mae": 2.5, "pearson_r": 0.9}, "test": {"mae": 7.0}}
    assert objective(metrics, "val/mae") == 2.5
    assert objective({**metrics, "test": {"mae": 0.1}}, "val/mae") == 2.5  # test changes: same value
    assert objective({**metrics, "val": {"mae": 3.5}}, "val/mae") == 3.5  # val changes: value follows
    assert objective({"val": {"mae": float("nan")}}, "val/mae") is None
    for bad in ("test/mae", "mae", "val/"):
        with pytest.raises(ValueError, match="optimized_metric: .* not a validation metric"):
            objective(metrics, bad)


def test_a_two_trial_sweep_gets_validation_mae_back(tmp_path):
    """Hydra multirun of the real entry point: each job returns its own val MAE, not its test MAE."""
    (tmp_path / "recorder.py").write_text(RECORDER)
    returns = tmp_path / "returns.jsonl"
    proc = _forcevision(
        [
            "-m",
            "model=state_tcn",
            "debug=fast",
            "logger=none",
            "trainer.fast_dev_run=false",
            "trainer.max_epochs=2",
            "seed=0,1",
            f"paths.cache_dir={tmp_path / 'cache'}",
            f"hydra.sweep.dir={tmp_path / 'sweep'}",
            "+hydra.callbacks.record._target_=recorder.RecordReturns",
            f"+hydra.callbacks.record.path={returns}",
        ],
        cwd=tmp_path,
        pythonpath=[tmp_path],
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = [json.loads(line) for line in returns.read_text().splitlines()]
    assert len(jobs) == 2
    for job in jobs:
        metrics = json.loads((Path(job["dir"]) / "metrics.json").read_text())
        assert job["value"] == pytest.approx(metrics["val"]["mae"])
        assert metrics["optimized_metric"] == {"name": "val/mae", "value": job["value"]}
        assert job["value"] != pytest.approx(metrics["test"]["mae"])
    assert jobs[0]["value"] != jobs[1]["value"]  # another seed, another validation score
