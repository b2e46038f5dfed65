"""Safe loading: checkpoints are read without running code, and configs instantiate only allowed classes.

Checkpoints and state-dict files are untrusted input (labs share them): :func:`safe_load` is the one way
forcevision reads them. It unpickles with ``torch.load(weights_only=True)`` plus the explicit allowlist
:data:`CHECKPOINT_GLOBALS`, and a file that holds anything else is refused with
:class:`UnsafeCheckpointError`; there is no fallback to an unsafe load.

A config's ``_target_`` is a Python callable Hydra would call. :func:`check_targets` refuses, before
anything is instantiated, every ``_target_`` that is not a Lightning trainer, callback, logger (or a
trainer part: strategy, accelerator, plugin, profiler) or a forcevision class. Encoders, fusion ops and
temporal heads never go through ``_target_``: they are looked up by name in the registries.
"""

from __future__ import annotations

import os
import pickle
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "ALLOWED_TARGET_MODULES",
    "ALLOWED_TARGET_PREFIXES",
    "CHECKPOINT_GLOBALS",
    "UnsafeCheckpointError",
    "UnsafeConfigError",
    "check_targets",
    "safe_load",
]

#: the non-tensor types a forcevision checkpoint holds beyond what ``weights_only=True`` accepts itself
#: (tensors, storages, ``OrderedDict``, dicts, lists, tuples, str, int, float, bool, None). None so far:
#: hyper-parameters are plain containers (``ForceLitModule`` saves ``to_container`` copies and
#: ``TargetStatistics.to_dict()``), and Lightning's own entries (loops, callbacks such as ModelCheckpoint
#: and EarlyStopping, optimiser and scheduler states) are plain as well. Add a type here only if a real
#: checkpoint needs it, and never a callable.
CHECKPOINT_GLOBALS: tuple[Any, ...] = ()

_GLOBAL = re.compile(r"GLOBAL ([\w.]+)")


class UnsafeCheckpointError(ValueError):
    """A checkpoint or state-dict file holds objects outside the allowlist; it was not loaded."""


class UnsafeConfigError(ValueError):
    """A config's ``_target_`` names a callable outside the allowlist; nothing was instantiated."""


def _refusal(path: Path, exc: BaseException, key: str) -> str:
    found = _GLOBAL.findall(str(exc))
    what = f" (it references {', '.join(dict.fromkeys(found))})" if found else ""
    return (
        f"{key}: '{path}' was refused: it contains objects outside the allowlist of a forcevision "
        f"checkpoint{what}. Unpickling them could run code, so nothing in it was loaded (forcevision reads "
        "checkpoints with torch.load(weights_only=True) only, never unsafely). Use a checkpoint written by "
        "forcevision training, or a plain state dict of tensors."
    )


def safe_load(path: str | os.PathLike[str], map_location: Any = "cpu", *, key: str = "ckpt_path") -> Any:
    """The contents of a checkpoint or state-dict file, unpickled with ``weights_only=True``.

    Only tensors, plain containers and :data:`CHECKPOINT_GLOBALS` are accepted; anything else raises
    :class:`UnsafeCheckpointError` naming the file (its payload never runs). ``key`` is the config
    option the errors name first.
    """
    file = Path(path).expanduser()
    if not file.is_file():
        raise FileNotFoundError(f"{key}: '{file}' is not a file")
    try:
        with torch.serialization.safe_globals(list(CHECKPOINT_GLOBALS)):
            return torch.load(file, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        raise UnsafeCheckpointError(_refusal(file, exc, key)) from None


# -- Hydra _target_ allowlist -------------------------------------------------------------------
#: what a config's ``_target_`` may be written as (checked before anything is imported)
ALLOWED_TARGET_PREFIXES: tuple[str, ...] = ("lightning.", "forcevision.")
#: where the class it names must be defined: the Lightning trainer and its parts, callbacks, loggers;
#: forcevision. A target must be a class, so a function reached through a re-export (say
#: ``lightning.pytorch.loggers.tensorboard.os.system``) is refused as well.
ALLOWED_TARGET_MODULES: tuple[str, ...] = (
    "lightning.pytorch.trainer.",
    "lightning.pytorch.callbacks.",
    "lightning.pytorch.loggers.",
    "lightning.pytorch.strategies.",
    "lightning.pytorch.accelerators.",
    "lightning.pytorch.plugins.",
    "lightning.pytorch.profilers.",
    "forcevision.",
)
#: top-level config keys not checked: Hydra instantiates its own nodes before the task runs
_UNCHECKED_KEYS = ("hydra",)


def _targets(node: Any, path: str) -> list[tuple[str, Any]]:
    """Every ``(config key, value)`` of a ``_target_`` in a plain nested mapping/list, depth first."""
    found: list[tuple[str, Any]] = []
    if isinstance(node, Mapping):
        for key, value in node.items():
            sub = f"{path}.{key}" if path else str(key)
            if key == "_target_":
                found.append((sub, value))
            else:
                found.extend(_targets(value, sub))
    elif isinstance(node, Sequence) and not isinstance(node, (str, bytes)):
        for i, value in enumerate(node):
            found.extend(_targets(value, f"{path}[{i}]"))
    return found


def _top_level(cfg: Any) -> dict[str, Any]:
    """The config's top-level entries but ``hydra``, as plain resolved values (``???`` ones left out)."""
    from omegaconf import OmegaConf
    from omegaconf.errors import MissingMandatoryValue

    if not OmegaConf.is_config(cfg):
        return (
            {str(k): v for k, v in cfg.items() if k not in _UNCHECKED_KEYS}
            if isinstance(cfg, Mapping)
            else {}
        )
    out: dict[str, Any] = {}
    for key in cfg:
        if key in _UNCHECKED_KEYS:
            continue
        try:
            value = cfg[key]
        except MissingMandatoryValue:
            continue
        out[str(key)] = (
            OmegaConf.to_container(value, resolve=True, throw_on_missing=False)
            if OmegaConf.is_config(value)
            else value
        )
    return out


def _allowed_class(name: str) -> bool:
    from hydra.utils import get_object

    try:
        obj = get_object(name)
    except Exception:  # not importable: Hydra would fail on it too; refused here with the allowlist
        return False
    module = getattr(obj, "__module__", None) or ""
    return isinstance(obj, type) and module.startswith(ALLOWED_TARGET_MODULES)


def check_targets(cfg: Any) -> None:
    """Refuse a config whose ``_target_`` (at any depth) names anything but an allowed class.

    Checked over the whole config (the ``hydra`` node excepted) before anything is instantiated. The
    error names the config key, e.g. ``callbacks.evil._target_``, and the allowed prefixes.
    """
    for top, node in _top_level(cfg).items():
        for key, target in _targets(node, str(top)):
            name = str(target)
            if not (name.startswith(ALLOWED_TARGET_PREFIXES) and _allowed_class(name)):
                raise UnsafeConfigError(
                    f"{key}: '{name}' is not allowed; a _target_ may only name a Lightning trainer, "
                    f"callback or logger class or a forcevision class (allowed: "
                    f"{', '.join(p + '*' for p in ALLOWED_TARGET_MODULES)}). Nothing was instantiated. "
                    "Encoders, fusion ops and temporal heads are chosen by name (model.encoders.<slot>.name)."
                )
