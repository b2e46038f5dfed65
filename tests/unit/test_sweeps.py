"""Sweeps (the ``sweeps`` extra): an Optuna search over head and optimiser settings that minimises the validation
metric the train function returns, and the submitit launchers (SLURM composes and writes its sbatch script
without a cluster; a local submitit multirun runs its jobs). Skipped where the extra is not installed."""

from __future__ import annotations

import json
import logging
import math
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from tests.conftest import REPO

#: the documented search space of conf/hparams_search/optuna.yaml
SEARCH_SPACE = {"optim.lr", "optim.weight_decay", "++model.temporal.dropout", "++model.temporal.hidden"}


@pytest.fixture
def optuna_sweeper():
    pytest.importorskip("optuna")
    return pytest.importorskip("hydra_plugins.hydra_optuna_sweeper._impl")


@pytest.fixture
def submitit_launcher():
    pytest.importorskip("submitit")
    return pytest.importorskip("hydra_plugins.hydra_submitit_launcher.submitit_launcher")


def _compose(overrides: list[str]):
    """The train config with its ``hydra`` node, composed as the CLI composes it."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from forcevision.config.components import register_component_configs
    from forcevision.utils.paths import config_dir

    register_component_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config_name="train", overrides=overrides, return_hydra_config=True)


def _run_cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``python -m forcevision <args>`` as a user runs it (offline, this checkout on the path)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCEVISION_OFFLINE": "1"}
    return subprocess.run(
        [sys.executable, "-m", "forcevision", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=600,
    )


def _extremes(distributions: dict) -> list[dict[str, object]]:
    """Two points of the search space: every parameter at its low end, then at its high end."""
    points: list[dict[str, object]] = [{}, {}]
    for name, dist in distributions.items():
        values = list(dist.choices) if hasattr(dist, "choices") else [dist.low, dist.high]
        points[0][name], points[1][name] = values[0], values[-1]
    return points


# -- Optuna --------------------------------------------------------------------------------------------------
def test_optuna_search_is_a_seeded_tpe_minimisation_over_real_head_and_optimiser_keys(optuna_sweeper):
    import optuna
    from hydra.types import RunMode
    from hydra.utils import instantiate

    from forcevision.config.keys import check_keys
    from forcevision.config.overrides import check_overrides
    from forcevision.registry import TEMPORAL_HEADS

    cmd = ["experiment=contact_tcn_liver", "hparams_search=optuna"]
    check_overrides("train", ["-m", *cmd, "hydra.sweeper.n_trials=2"])  # the strict command-line check passes
    cfg = _compose(cmd)
    check_keys(cfg)  # ... and so does the strict check of the composed config (hparams_search is an overlay)
    sweeper = cfg.hydra.sweeper
    assert cfg.hydra.runtime.choices["hydra/sweeper"] == "optuna"
    assert sweeper._target_.endswith("OptunaSweeper") and sweeper.direction == "minimize"
    assert cfg.hydra.mode == RunMode.MULTIRUN  # a search without `-m`
    assert cfg.optimized_metric == "val/mae"  # what train_entry returns; test/... is refused by the pipeline
    assert sweeper.sampler._target_ == "optuna.samplers.TPESampler" and isinstance(sweeper.sampler.seed, int)
    assert set(sweeper.params) == SEARCH_SPACE

    spaces, fixed = optuna_sweeper.create_params_from_overrides(
        [f"{k}={v}" for k, v in sweeper.params.items()]
    )
    assert not fixed and set(spaces) == SEARCH_SPACE
    assert type(spaces["optim.lr"]).__name__ == "LogUniformDistribution"  # log interval
    assert type(spaces["optim.weight_decay"]).__name__ == "LogUniformDistribution"

    # the configured seed makes the proposals reproducible
    def first_proposal() -> dict[str, object]:
        study = optuna.create_study(sampler=instantiate(sweeper.sampler), direction="minimize")
        return study.ask(fixed_distributions=spaces).params

    assert first_proposal() == first_proposal()

    # every key of the space is read: its low end on a tcn head and its high end on an lstm head compose,
    # pass the strict check (each head key against the head's constructor) and build the head
    for head, point in zip(("tcn", "lstm"), _extremes(spaces), strict=True):
        run = _compose(
            [
                "experiment=contact_tcn_liver",
                f"model/temporal={head}",
                *(f"{k}={v}" for k, v in point.items()),
            ]
        )
        check_keys(run)
        assert run.optim.lr == point["optim.lr"] and run.optim.weight_decay == point["optim.weight_decay"]
        assert run.model.temporal.dropout == point["++model.temporal.dropout"]
        assert run.model.temporal.hidden == point["++model.temporal.hidden"]
        built = TEMPORAL_HEADS.build(
            OmegaConf.to_container(run.model.temporal), config_key="model.temporal", in_dim=8
        )
        assert built.receptive_field == 15


def _train_main(args: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """The ``forcevision`` console entry with ``args``, in this process (a subprocess would spend most of the
    test importing torch again); Hydra's global state and its logging setup are put back afterwards."""
    from hydra.core.global_hydra import GlobalHydra

    from forcevision.cli import train

    monkeypatch.setattr(sys, "argv", ["forcevision", *args])
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    GlobalHydra.instance().clear()
    try:
        train.main()
    finally:
        GlobalHydra.instance().clear()
        for handler in root.handlers:
            if handler not in handlers:
                handler.close()
        root.handlers[:] = handlers
        root.setLevel(level)


def test_two_trial_optuna_sweep_selects_the_smallest_validation_metric(optuna_sweeper, tmp_path, monkeypatch):
    sweep = tmp_path / "sweep"
    monkeypatch.chdir(tmp_path)
    cmd = [
        "-m",
        "experiment=contact_tcn_liver",
        "debug=fast",
        "logger=none",
        "hparams_search=optuna",
        "hydra.sweeper.n_trials=2",
        f"hydra.sweep.dir={sweep}",
        f"paths.cache_dir={tmp_path / 'cache'}",
    ]
    _train_main(cmd, monkeypatch)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "sweep"]  # nothing else written

    results = OmegaConf.load(sweep / "optimization_results.yaml")
    assert results.name == "optuna" and set(results.best_params) == SEARCH_SPACE
    trials = sorted(p.parent for p in sweep.glob("*/metrics.json"))
    assert [t.name for t in trials] == ["0", "1"]
    returned, proposed = [], []
    for trial in trials:
        metrics = json.loads((trial / "metrics.json").read_text())
        # what train_entry returned to the sweeper: the validation MAE, never a test metric
        assert metrics["optimized_metric"]["name"] == "val/mae"
        assert metrics["optimized_metric"]["value"] == pytest.approx(metrics["val"]["mae"])
        assert math.isfinite(metrics["val"]["mae"])
        returned.append(metrics["optimized_metric"]["value"])
        overrides = dict(o.split("=", 1) for o in OmegaConf.load(trial / ".hydra" / "overrides.yaml"))
        params = {k: v for k, v in overrides.items() if k in SEARCH_SPACE}
        assert set(params) == SEARCH_SPACE
        proposed.append(params)
        run = OmegaConf.load(trial / "config.yaml")  # the proposal is what the trial trained with
        assert run.optim.lr == pytest.approx(float(params["optim.lr"]))
        assert run.model.temporal.dropout == pytest.approx(float(params["++model.temporal.dropout"]))
        assert run.model.temporal.hidden == int(params["++model.temporal.hidden"])
    assert proposed[0] != proposed[1]
    best = min(range(2), key=lambda i: returned[i])
    assert results.best_value == pytest.approx(min(returned))
    assert results.best_params["optim.lr"] == pytest.approx(float(proposed[best]["optim.lr"]))
    best_metrics = json.loads((trials[best] / "metrics.json").read_text())
    # the validation metric, not the test one
    assert results.best_value != pytest.approx(best_metrics["test"]["mae"])
    # every multirun ends with the table of its jobs (conf/hydra/default.yaml): a row per trial, baselines beside
    table = (sweep / "results.md").read_text()
    assert "| model | runs | MAE (N) |" in table and "interval coverage (90% nominal)" in table
    assert table.count("| contact_tcn [") == 2 and "| baseline: median" in table

    # the best parameters paste onto a plain run's command line (docs/sweeps.md: re-run, then read its test row)
    from forcevision.config.overrides import check_overrides

    rerun = ["experiment=contact_tcn_liver", *(f"{k}={v}" for k, v in results.best_params.items())]
    check_overrides("train", rerun)
    assert _compose(rerun).model.temporal.hidden == results.best_params["++model.temporal.hidden"]


# -- submitit ------------------------------------------------------------------------------------------------
def test_slurm_launcher_composes_with_forcevision_defaults(submitit_launcher):
    from hydra.errors import ConfigCompositionException

    from forcevision.config.overrides import check_overrides

    check_overrides("train", ["-m", "hydra/launcher=slurm", "hydra.launcher.partition=gpu", "seed=0,1"])
    ours = _compose(["experiment=rpctcn_liver", "hydra/launcher=slurm", "hydra.launcher.partition=gpu"])
    launcher = ours.hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert (launcher.timeout_min, launcher.nodes, launcher.tasks_per_node) == (240, 1, 1)
    assert (launcher.gpus_per_node, launcher.cpus_per_task, launcher.mem_gb) == (1, 8, 32)
    assert launcher.partition == "gpu" and launcher.max_num_timeout == 0
    assert OmegaConf.select(ours, "hydra.launcher.name") == "rpctcn_liver"  # the task name shows in squeue

    stock = _compose(["hydra/launcher=submitit_slurm"]).hydra.launcher  # the plugin's own option composes too
    assert stock._target_ == launcher._target_ and stock.timeout_min == 60 and stock.gpus_per_node is None
    assert _compose(["hydra/launcher=slurm"]).hydra.launcher.partition is None  # the cluster's default
    with pytest.raises(ConfigCompositionException, match="partiton"):  # the plugin's schema types our file
        _compose(["hydra/launcher=slurm", "hydra.launcher.partiton=gpu"])


def _fake_slurm(folder: Path) -> Path:
    """``srun`` (submitit looks for it) and an ``sbatch`` that keeps the script it is given and fails."""
    folder.mkdir()
    scripts = {
        "srun": "#!/bin/sh\nexit 0\n",
        "sbatch": '#!/bin/sh\ncp "$1" "$FAKE_SBATCH_SCRIPT"\necho "sbatch: no cluster here" >&2\nexit 1\n',
    }
    for name, body in scripts.items():
        (folder / name).write_text(body)
        (folder / name).chmod(stat.S_IRWXU)
    return folder


def test_slurm_launcher_submits_one_array_with_those_resources(submitit_launcher, tmp_path, monkeypatch):
    from hydra.core.plugins import Plugins
    from hydra.types import HydraContext
    from submitit.core.utils import FailedJobError

    from forcevision.cli.train import train_entry

    monkeypatch.setenv("PATH", f"{_fake_slurm(tmp_path / 'bin')}{os.pathsep}{os.environ['PATH']}")
    script = tmp_path / "sbatch.sh"
    monkeypatch.setenv("FAKE_SBATCH_SCRIPT", str(script))
    sweep = tmp_path / "sweep"
    overrides = ["experiment=contact_tcn_liver", "hydra/launcher=slurm", "hydra.launcher.partition=gpu"]
    cfg = _compose([*overrides, f"hydra.sweep.dir={sweep}"])
    # as a sweeper does: the launcher of the composed config, then one launch for the two jobs of seed=0,1
    launcher = Plugins.instance().instantiate_launcher(
        hydra_context=HydraContext(config_loader=None, callbacks=None), task_function=train_entry, config=cfg
    )
    with pytest.raises(FailedJobError, match="sbatch: no cluster here"):  # submitted, then refused
        launcher.launch([["seed=0"], ["seed=1"]], initial_job_idx=0)
    lines = set(script.read_text().splitlines())
    for line in (
        "#SBATCH --array=0-1%2",  # the two jobs
        "#SBATCH --partition=gpu",
        "#SBATCH --time=240",
        "#SBATCH --gpus-per-node=1",
        "#SBATCH --cpus-per-task=8",
        "#SBATCH --mem=32GB",
        "#SBATCH --nodes=1",
        "#SBATCH --ntasks-per-node=1",
        "#SBATCH --job-name=contact_tcn_liver",
        "#SBATCH --signal=USR2@120",
        f"#SBATCH --output={sweep}/.submitit/%A_%a/%A_%a_0_log.out",
    ):
        assert line in lines, (line, sorted(lines))
    assert any(line.startswith("srun ") and "submitit.core._submit" in line for line in lines)
    assert not list(sweep.glob("*/metrics.json"))  # nothing ran here


@pytest.mark.slow  # 55-75 s on 2 shared cores: each job is a fresh process that imports torch and Lightning
def test_submitit_local_multirun_runs_both_jobs(submitit_launcher, tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [
        "-m",
        "experiment=contact_tcn_liver",
        "debug=fast",
        "logger=none",
        "optim.lr=1e-3,1e-4",
        "hydra/launcher=submitit_local",
        f"hydra.sweep.dir={sweep}",
        f"paths.cache_dir={tmp_path / 'cache'}",
    ]
    proc = _run_cli(cmd, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Submitit 'local' sweep output dir" in proc.stderr + proc.stdout
    lrs = {}
    for job in ("0", "1"):
        metrics = json.loads((sweep / job / "metrics.json").read_text())
        assert math.isfinite(metrics["val"]["mae"]) and metrics["optimized_metric"]["name"] == "val/mae"
        lrs[job] = OmegaConf.load(sweep / job / "config.yaml").optim.lr
    assert sorted(lrs.values()) == [1e-4, 1e-3]
    logs = sorted(p.name for p in (sweep / ".submitit").glob("*/*_log.out"))
    assert len(logs) == 2  # each job ran in its own submitit process
