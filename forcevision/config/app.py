"""Run a forcevision command-line tool as a Hydra app on its own primary config, ``conf/<name>.yaml``.

So every entry point reads the same way: ``key=value`` overrides (nested keys as ``a.b=value``),
``hydra.*`` keys such as ``hydra.run.dir=DIR``, ``--cfg job``, and ``--help``, which lists the options
of the config file with their defaults and comments. ``main(argv)`` of each tool goes through
:func:`run_app`, which returns an exit code, so it is callable from tests as well as from the shell.
"""

from __future__ import annotations

import logging
import re
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from omegaconf import DictConfig, OmegaConf

from forcevision.config.help import register_help_resolver, usage
from forcevision.registry import UnknownComponentError
from forcevision.utils.paths import config_dir
from forcevision.utils.warning_filters import quiet_known_warnings

__all__ = [
    "REPORTED_ERRORS",
    "drop_unset",
    "logging_restored",
    "quoted",
    "run_app",
]

_PLAIN_PATH = re.compile(r"[A-Za-z0-9_./-]+")


def quoted(value: str) -> str:
    """``value`` as a string value of a Hydra override: as is if it is a plain path, else quoted.

    So any path survives the override grammar (spaces, commas, ``=``, quotes) and a name such as
    ``1`` or ``true`` stays a string.
    """
    if "/" in value and _PLAIN_PATH.fullmatch(value):
        return value
    # Hydra unescapes backslashes only before a quote (or the closing one)
    escaped = re.sub(r"(\\*)('|$)", lambda m: m.group(1) * 2 + ("\\'" if m.group(2) else ""), value)
    return f"'{escaped}'"


def drop_unset(options: Any) -> Any:
    """A copy of nested options without ``null`` leaves and the mappings they leave empty.

    An option left at ``null`` means "not given", so the Python API's own default applies.
    """
    if not isinstance(options, dict):
        return options
    out = {}
    for key, value in options.items():
        value = drop_unset(value)
        if value is not None and value != {}:
            out[key] = value
    return out


@contextmanager
def logging_restored() -> Iterator[None]:
    """Undo Hydra's logging set-up when the app returns (it adds handlers to the root logger)."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    try:
        yield
    finally:
        for handler in list(root.handlers):
            if handler not in handlers:
                root.removeHandler(handler)
                handler.close()
        for handler in handlers:
            if handler not in root.handlers:
                root.addHandler(handler)
        root.setLevel(level)


@contextmanager
def _argv(prog: str, argv: Sequence[str] | None) -> Iterator[None]:
    """``sys.argv`` as Hydra will parse it: the given arguments, or the process's own."""
    if argv is None:
        yield
        return
    saved = sys.argv
    sys.argv = [prog, *argv]
    try:
        yield
    finally:
        sys.argv = saved


#: errors a tool reports as ``<tool> failed: <message>`` (exit code 1) rather than as a traceback: those
#: whose message names the config key or file at fault
REPORTED_ERRORS: tuple[type[BaseException], ...] = (ValueError, FileNotFoundError, UnknownComponentError)


def _missing(cfg: DictConfig) -> list[str]:
    """Required options (``???``) the command line did not give."""
    return sorted(OmegaConf.missing_keys(cfg))


def _exit_code(exc: SystemExit) -> int:
    """The integer exit code of a ``SystemExit`` (Hydra exits 0 after --help, 1 on a config error)."""
    if exc.code is None:
        return 0
    return exc.code if isinstance(exc.code, int) else 1


def run_app(
    name: str,
    task: Callable[[DictConfig], Any],
    argv: Sequence[str] | None = None,
    errors: tuple[type[BaseException], ...] = REPORTED_ERRORS,
    *,
    components: bool = False,
    sweep_value: bool = False,
) -> int:
    """Run ``task`` on ``conf/<name>.yaml`` composed with the overrides in ``argv`` (default: sys.argv).

    Returns the exit code: the task's (0 when it returns None), 1 when a required option is missing
    or the task raises one of ``errors`` (printed to stderr, naming the key), Hydra's own otherwise.
    ``components``: the app composes the component groups (train, eval), so plugins are discovered and
    every registered component becomes a config option first (:func:`prepare_composition`).
    ``sweep_value``: the task returns the value a sweeper minimises (train), handed to Hydra, not an
    exit code.
    """
    import hydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    register_help_resolver()
    quiet_known_warnings()  # notices that leave the user nothing to do (utils/warning_filters.py)
    reported = (*errors, HydraException, OmegaConfBaseException)
    outcome = {"code": 0}

    def job(cfg: DictConfig) -> Any:
        missing = _missing(cfg)
        if missing:
            keys = ", ".join(missing)
            given = " ".join(f"{k}=…" for k in missing)
            print(f"{name} failed: missing {keys} (required: give {given})\n{usage(name)}", file=sys.stderr)
            outcome["code"] = 1
            return None
        try:
            value = task(cfg)
        except reported as exc:
            print(f"{name} failed: {exc}", file=sys.stderr)
            outcome["code"] = 1
            return None
        if sweep_value:
            return value
        outcome["code"] = int(value or 0)
        return None

    from forcevision.config.errors import ConfigKeyError
    from forcevision.config.overrides import check_overrides

    args = list(argv) if argv is not None else sys.argv[1:]
    try:  # a mistyped key: its full name and the closest valid ones (Hydra says only "not in struct")
        if components:
            from forcevision.config.components import prepare_composition

            prepare_composition(args, config_name=name)
        else:
            check_overrides(name, args)
    except (ConfigKeyError, ValueError) as exc:
        print(f"{name} failed: {exc}", file=sys.stderr)
        return 1
    app = hydra.main(version_base="1.3", config_path=str(config_dir()), config_name=name)(job)
    try:
        with _argv(f"python -m forcevision {name}", argv), logging_restored():
            app()
    except SystemExit as exc:
        return _exit_code(exc)
    return outcome["code"]
