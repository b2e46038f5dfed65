"""Running an ablation: the multirun of ``forcevision.cli.train`` an experiment declares, with one margin.

Every job gets the same ``data.margin``: the largest lookbehind or lookahead of the heads it trains
(:func:`common_margin`), so a single-frame and a 15-frame head are scored on the same target frames.
"""

from __future__ import annotations

import itertools
import json
import shlex
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from forcevision.config.app import quoted
from forcevision.runner.ablation import tabulate

__all__ = [
    "MARGIN_KEY",
    "TRAIN_SEPARATOR",
    "common_margin",
    "head_margin",
    "job_overrides",
    "run",
    "split_argv",
    "train_command",
]

#: the config key of the edge frames no job scores (forcevision.lit.datamodule)
MARGIN_KEY = "data.margin"
#: separates the ablation's own options from the overrides passed to every training job
TRAIN_SEPARATOR = "--"


@contextmanager
def _train_configs() -> Iterator[None]:
    """Hydra's compose API on forcevision's config tree: the running app's, or one opened for the call."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from forcevision.utils.paths import config_dir

    if GlobalHydra.instance().is_initialized():
        yield
        return
    with initialize_config_dir(str(config_dir()), version_base="1.3"):
        yield


def job_overrides(experiment: str, overrides: Sequence[str] = ()) -> list[list[str]]:
    """The overrides of every job of the experiment's multirun, split as Hydra's basic sweeper does.

    The sweep is the experiment's ``hydra.sweeper.params`` followed by ``overrides`` (a later value of
    the same key replaces an earlier one).
    """
    from hydra import compose
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    given = [f"experiment={experiment}", *overrides]
    fixed = [o.input_line for o in parser.parse_overrides(given) if not o.is_sweep_override()]
    with _train_configs():
        base = compose(config_name="train", overrides=fixed, return_hydra_config=True)
    params = base.hydra.sweeper.get("params") or {}
    lines = [f"{k}={v}" for k, v in params.items()] + given
    choices: dict[str, list[str]] = {}
    for o in parser.parse_overrides(lines):
        key = o.get_key_element()
        choices[key] = (
            [f"{key}={v}" for v in o.sweep_string_iterator()] if o.is_sweep_override() else [o.input_line]
        )
    return [list(job) for job in itertools.product(*choices.values())]


def head_margin(temporal: Mapping[str, Any]) -> int:
    """How far a temporal head's window reaches from its target frame: max(lookbehind, lookahead).

    Built from its ``model.temporal`` config alone (no encoders): its receptive field is declared there.
    """
    from forcevision.registry import TEMPORAL_HEADS

    head = TEMPORAL_HEADS.build(dict(temporal), config_key="model.temporal", in_dim=8)
    return max(int(head.lookbehind), int(head.lookahead))


def common_margin(experiment: str, overrides: Sequence[str] = ()) -> int:
    """The ``data.margin`` that scores every job of the multirun on the same target frames.

    The largest lookbehind or lookahead over the temporal heads of the compositions it runs (each job's
    config composed with Hydra's compose API), e.g. 7 when a 15-frame centred TCN is among them.
    """
    from hydra import compose

    from forcevision.config.components import prepare_composition

    prepare_composition(overrides)
    heads: dict[str, dict[str, Any]] = {}
    with _train_configs():
        for job in job_overrides(experiment, overrides):
            temporal = OmegaConf.to_container(
                compose(config_name="train", overrides=job).model.temporal, resolve=True
            )
            heads[json.dumps(temporal, sort_keys=True, default=str)] = temporal
    return max(head_margin(t) for t in heads.values())


def _sets_margin(overrides: Sequence[str]) -> bool:
    """Whether the training overrides set ``data.margin`` themselves."""
    return any(o.split("=", 1)[0].lstrip("+~") == MARGIN_KEY for o in overrides)


def _margin(cfg: DictConfig, train_overrides: Sequence[str]) -> int | None:
    """The margin to pass: None when the training overrides set one, else ``margin`` or the computed one."""
    if _sets_margin(train_overrides):
        return None
    if cfg.margin is not None:
        return int(cfg.margin)
    return common_margin(str(cfg.sweep), train_overrides)


def train_command(
    experiment: str, sweep_dir: str | Path, margin: int | None, split: str, overrides: Sequence[str] = ()
) -> list[str]:
    """The ``forcevision.cli.train`` multirun of the ablation: one margin, the sweep dir, the results table."""
    table = "hydra.callbacks.results_table"
    return [
        sys.executable,
        "-m",
        "forcevision.cli.train",
        "--multirun",
        f"experiment={experiment}",
        *([] if margin is None else [f"++{MARGIN_KEY}={margin}"]),
        f"hydra.sweep.dir={quoted(str(sweep_dir))}",
        f"++{table}.split={split}",
        # the paper's Fig. 5C/D: the reported split's MAE against epoch (val is always kept; test opt-in)
        *([f"++callbacks.learning_curves.score_splits=[{split}]"] if split != "val" else []),
        *overrides,
    ]


def run(cfg: DictConfig, train_overrides: Sequence[str] = ()) -> int:
    """Hydra task: run the experiment's multirun with a common margin, or rebuild a sweep's tables."""
    from hydra.core.hydra_config import HydraConfig

    if cfg.sweep is None:
        if cfg.sweep_dir is None:
            raise ValueError(
                "sweep: give sweep=<experiment> to run its multirun, or sweep_dir=<dir> to rebuild the "
                "tables of a finished sweep"
            )
        tabulate(cfg.sweep_dir, str(cfg.split))
        return 0
    sweep_dir = cfg.sweep_dir or HydraConfig.get().runtime.output_dir
    margin = _margin(cfg, train_overrides)
    cmd = train_command(str(cfg.sweep), sweep_dir, margin, str(cfg.split), train_overrides)
    told = "as the training overrides set it" if margin is None else str(margin)
    print(f"ablation: {MARGIN_KEY}={told} for every job; sweep dir {sweep_dir}")
    if cfg.dry_run:
        print(shlex.join(cmd))
        return 0
    return subprocess.run(cmd, check=False).returncode


def split_argv(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """The ablation's own overrides, and those after ``--`` that go to every training job."""
    args = list(argv)
    if TRAIN_SEPARATOR not in args:
        return args, []
    at = args.index(TRAIN_SEPARATOR)
    return args[:at], args[at + 1 :]
