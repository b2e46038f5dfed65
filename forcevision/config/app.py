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

from forcevision.registry import UnknownComponentError
from forcevision.utils.paths import config_dir

__all__ = [
    "HELP_RESOLVER",
    "REPORTED_ERRORS",
    "drop_unset",
    "group_options",
    "groups_text",
    "header",
    "help_text",
    "logging_restored",
    "options_text",
    "quoted",
    "run_app",
    "usage",
]

#: the resolver a tool's ``hydra.help.template`` names: ``${forcevision.help:<tool>}``
HELP_RESOLVER = "forcevision.help"
#: top-level keys of a tool's config that are Hydra's, not the tool's options
_HYDRA_KEYS = ("defaults", "hydra")
_TOP_KEY = re.compile(r"^([A-Za-z_][\w-]*)\s*:")
_PLAIN_PATH = re.compile(r"[A-Za-z0-9_./-]+")
_FOOTER = (
    "Override any option with key=value (nested keys as a.b=value; ??? marks a required one).\n"
    "hydra.run.dir=DIR and other hydra.* keys are accepted; --cfg job prints the composed options;\n"
    "--hydra-help lists Hydra's own flags. Powered by Hydra (https://hydra.cc)."
)


def _config_text(name: str) -> str:
    """The text of ``conf/<name>.yaml`` (comments included); a clear error when it is missing."""
    path = config_dir() / f"{name}.yaml"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: the config of 'forcevision {name}' is missing; reinstall the package"
        )
    return path.read_text()


def header(name: str) -> str:
    """The leading comment block of the tool's config (its usage line first), without the ``#``."""
    lines = []
    for line in _config_text(name).splitlines():
        if not line.startswith("#"):
            break
        lines.append(line[1:].removeprefix(" "))
    return "\n".join(lines)


def usage(name: str) -> str:
    """The usage lines at the top of the tool's header."""
    lines = header(name).splitlines()
    keep = [line for line in lines if line.lstrip().startswith(("usage:", "or:"))]
    return "\n".join(keep) + f"\n(python -m forcevision {name} --help lists every option)"


#: a defaults-list entry that merges a group option into the tool's top level, e.g. ``synthetic@_here_: x``
_HERE_ENTRY = re.compile(r"^\s*-\s*([\w/]+)@_here_\s*:\s*([\w-]+)")


def options_text(name: str) -> str:
    """The tool's options as written in its config: every key, default and comment, no Hydra sections;
    options merged from a config group (``- group@_here_: option`` in its defaults) come first."""
    body = _config_text(name).splitlines()
    merged = [m for m in (_HERE_ENTRY.match(line) for line in body) if m]
    included = [options_text(f"{m.group(1)}/{m.group(2)}") for m in merged]
    while body and body[0].startswith("#"):
        body.pop(0)  # the header
    kept, skipping = [*included], False
    for line in body:
        at_top = bool(line) and not line[0].isspace()
        if at_top:
            match = _TOP_KEY.match(line)
            skipping = bool(match) and match.group(1) in _HYDRA_KEYS
        if not skipping:
            kept.append(line)
    return "\n".join(kept).strip("\n")


#: a defaults-list entry that picks a group's option, e.g. ``- data: synthetic_liver``
_GROUP_ENTRY = re.compile(r"^\s*-\s*(?:override\s+/)?([\w/]+)\s*:\s*([\w/.-]+|null)\s*(?:#.*)?$")


def group_options(group: str) -> list[str]:
    """The options of a config group: the YAML files under ``conf/<group>/`` (sub-folders as ``a/b``)."""
    folder = config_dir() / group
    return sorted(str(p.relative_to(folder).with_suffix("")) for p in folder.rglob("*.yaml"))


def groups_text(name: str) -> str:
    """The config groups the tool's defaults list composes, each with its default and its options."""
    lines = []
    for line in _config_text(name).splitlines():
        match = _GROUP_ENTRY.match(line)
        if not match or match.group(1) in ("hydra", "_self_") or "@" in line:
            continue
        group, default = match.groups()
        options = group_options(group)
        top = [o for o in options if "/" not in o]
        nested = sorted({o.partition("/")[0] for o in options if "/" in o})
        more = "".join(f"|{sub}/…" for sub in nested)  # sub-groups (model/encoder) or folders (explore/)
        if options:
            lines.append(f"{group}={'|'.join(top)}{more}  (default: {default})")
    return "\n".join(lines)


def help_text(name: str) -> str:
    """``--help`` of a tool: its header, the groups it composes, its options (with comments) and how
    overrides work."""
    groups = groups_text(name)
    groups = f"\n\n== Config groups (group=option) ==\n{groups}" if groups else ""
    return (
        f"{header(name)}{groups}\n\n== Options (key: default  # meaning) ==\n{options_text(name)}"
        f"\n\n{_FOOTER}\n"
    )


def _help_template(name: str) -> str:
    """The help as a ``string.Template`` (what Hydra fills in): ``$`` escaped."""
    return help_text(name).replace("$", "$$")


def _register_help_resolver() -> None:
    """Make ``${forcevision.help:<tool>}`` available before Hydra composes a tool's config."""
    if not OmegaConf.has_resolver(HELP_RESOLVER):
        OmegaConf.register_new_resolver(HELP_RESOLVER, _help_template)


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

    _register_help_resolver()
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
