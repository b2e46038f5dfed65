"""Experiments that were removed or moved, and the overrides that replace them.

``conf/experiment/`` holds a few named studies; the specimen is chosen with ``data=`` (``experiment=
rpctcn_lite_liver data=synthetic_phantom``), and an experiment that only restated ``model=`` and ``data=`` is
the model option itself (``model=pc_tcn``). A removed name on the command line fails before Hydra composes,
with the command that replaces it: ``experiment=pc_tcn_liver was removed; run: python -m forcevision
model=pc_tcn``. The ablation app's ``sweep=<experiment>`` is checked the same way.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from forcevision.config.errors import ConfigKeyError

__all__ = ["REMOVED_EXPERIMENTS", "RemovedExperimentError", "check_renamed", "replacement_command"]

PHANTOM = "data=synthetic_phantom"

#: removed experiment name → the overrides (training command line) that replace it
REMOVED_EXPERIMENTS: dict[str, str] = {
    # liver experiments that only restated model= (the data default is synthetic_liver)
    "contact_xyz_liver": "model=contact_xyz_tcn",
    "pc_tcn_liver": "model=pc_tcn",
    "rdhtcn_lite_liver": "model=rdhtcn_lite",
    "rgb_tcn_liver": "model=rgb_tcn",
    "rpctcn_lite_causal_liver": "model=rpctcn_lite_causal",
    "single_frame_change_lite_liver": "model=single_frame_change_lite",
    "single_frame_rgb_liver": "model=single_frame_rgb",
    "single_frame_state_liver": "model=single_frame_state",
    "state_tcn_liver": "model=state_tcn",
    "state_deformation_tcn_liver": "model=state_deformation_tcn train_mode=end_to_end",
    # moved to conf/experiment/explore/
    "deformation_tcn_liver": "experiment=explore/deformation_tcn_liver",
    "ablation_lite_deformation_liver": "experiment=explore/ablation_lite_deformation_liver",
    # phantom twins: the liver experiment (or the model) with data=synthetic_phantom
    "ablation_phantom": f"experiment=ablation_liver {PHANTOM}",
    "ablation_lite_phantom": f"experiment=ablation_lite_liver {PHANTOM}",
    "ablation_lite_change_phantom": f"experiment=ablation_lite_change_liver {PHANTOM}",
    "ablation_lite_deformation_phantom": f"experiment=explore/ablation_lite_deformation_liver {PHANTOM}",
    "calibration_phantom": f"experiment=calibration_liver {PHANTOM}",
    "change_dh_tcn_lite_phantom": f"experiment=change_dh_tcn_lite_liver {PHANTOM}",
    "change_tcn_lite_phantom": f"experiment=change_tcn_lite_liver {PHANTOM}",
    "contact_tcn_ensemble_phantom": f"experiment=contact_tcn_ensemble_liver {PHANTOM}",
    "contact_tcn_phantom": f"experiment=contact_tcn_liver {PHANTOM}",
    "deformation_tcn_phantom": f"experiment=explore/deformation_tcn_liver {PHANTOM}",
    "dh_tcn_phantom": f"experiment=dh_tcn_liver {PHANTOM}",
    "hysteresis_phantom": f"experiment=hysteresis_liver {PHANTOM}",
    "rpctcn_lite_phantom": f"experiment=rpctcn_lite_liver {PHANTOM}",
    "contact_xyz_phantom": f"model=contact_xyz_tcn {PHANTOM}",
    "pc_tcn_phantom": f"model=pc_tcn {PHANTOM}",
    "rdhtcn_lite_phantom": f"model=rdhtcn_lite {PHANTOM}",
    "rgb_tcn_phantom": f"model=rgb_tcn {PHANTOM}",
    "rpctcn_lite_causal_phantom": f"model=rpctcn_lite_causal {PHANTOM}",
    "single_frame_change_lite_phantom": f"model=single_frame_change_lite {PHANTOM}",
    "single_frame_rgb_phantom": f"model=single_frame_rgb {PHANTOM}",
    "single_frame_state_phantom": f"model=single_frame_state {PHANTOM}",
    "state_tcn_phantom": f"model=state_tcn {PHANTOM}",
    "state_deformation_tcn_phantom": f"model=state_deformation_tcn train_mode=end_to_end {PHANTOM}",
}

#: the entry configs whose command line may name an experiment, and the key that names it there
EXPERIMENT_KEYS: dict[str, str] = {"train": "experiment", "ablation": "sweep"}


class RemovedExperimentError(ConfigKeyError):
    """The command line names an experiment that was removed; the message has the command that replaces it."""


def _key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def _value(override: str) -> str:
    return override.split("=", 1)[1].strip() if "=" in override else ""


def replacement_command(name: str, overrides: Sequence[str] = (), config_name: str | None = "train") -> str:
    """The command line that replaces experiment ``name`` in ``overrides`` (the rest of the user's command line,
    kept in its order; the replacement takes the removed name's place).

    The replacement's keys that the other overrides set too are left out (an override on the command line won
    over the removed experiment's setting, as it does over the replacement's). For the ablation app
    (``sweep=``) the experiment is the sweep and the rest of the replacement goes to every training job after
    ``--``.
    """
    key = EXPERIMENT_KEYS.get(config_name or "train", "experiment")
    at = next((i for i, o in enumerate(overrides) if _key(o) == key and name in _named(o)), None)
    others = [o for i, o in enumerate(overrides) if i != at]
    given = {_key(o) for o in others if "=" in o}
    replacement = [o for o in REMOVED_EXPERIMENTS[name].split() if _key(o) not in given]
    if config_name == "ablation":
        experiment = next((o for o in replacement if _key(o) == "experiment"), None)
        train = [o for o in replacement if o is not experiment]
        own = [f"sweep={_value(experiment)}" if experiment else "sweep=<experiment>", *others]
        return " ".join(["python -m forcevision ablation", *own, *(["--", *train] if train else [])])
    app = (
        "python -m forcevision" if config_name in (None, "train") else f"python -m forcevision {config_name}"
    )
    pos = len(others) if at is None else at
    return " ".join([app, *others[:pos], *replacement, *others[pos:]])


def _named(override: str) -> list[str]:
    """The experiment names an ``experiment=`` (or ``sweep=``) override gives, sweeps split at commas."""
    value = _value(override)
    if not value or "${" in value or "(" in value or value.startswith("["):
        return []
    return [v.strip().strip("'\"") for v in value.split(",") if v.strip()]


def check_renamed(
    overrides: Sequence[str],
    config_name: str | None = "train",
    exists: Callable[[str], bool] | None = None,
) -> None:
    """Raise :class:`RemovedExperimentError` when ``overrides`` name a removed experiment.

    ``config_name`` is the entry's primary config: ``train`` (and ``None``) read ``experiment=``, ``ablation``
    reads ``sweep=``. ``exists(name)`` (optional) says whether an experiment of that name is on the config
    search path after all (a user's or a plugin's own): such a name is left alone.
    """
    key = EXPERIMENT_KEYS.get(config_name or "train")
    if key is None:
        return
    for override in overrides:
        if _key(override) != key or override.startswith("~"):
            continue
        names = _named(override)
        removed = [n for n in names if n in REMOVED_EXPERIMENTS and not (exists and exists(n))]
        if not removed:
            continue
        if len(names) == 1:
            command = replacement_command(removed[0], overrides, config_name)
            raise RemovedExperimentError(f"{key}={removed[0]} was removed; run: {command}")
        now = "; ".join(f"{n} → {REMOVED_EXPERIMENTS[n]}" for n in removed)
        raise RemovedExperimentError(
            f"{key}={_value(override)}: {', '.join(removed)} {'was' if len(removed) == 1 else 'were'} removed; "
            f"replace {'it' if len(removed) == 1 else 'each'} with its overrides ({now})"
        )
