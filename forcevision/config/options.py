"""The options of a config group, and a command line's group options checked against them.

The options of a group are the configs Hydra would find for it: the YAML files under ``conf/<group>/`` (and
its sub-folders, as ``explore/<name>``), those of the trees that search-path plugins add (a plugin package's
own configs) or that ``hydra.searchpath=[…]`` / ``--config-dir`` add, and the nodes in Hydra's ConfigStore
(every registered component: :func:`forcevision.config.components.register_component_configs`). A group
option that none of them holds (``model=rpctcnn``) fails before Hydra composes, with the closest options,
as a mistyped key does: ``model=rpctcnn: unknown option of model; did you mean model=rpctcn?``.
"""

from __future__ import annotations

import contextlib
import difflib
import io
from collections.abc import Iterator, Sequence
from typing import Any

from forcevision.config.errors import ConfigKeyError
from forcevision.config.renamed import REMOVED_EXPERIMENTS, check_renamed
from forcevision.registry import REGISTRIES

__all__ = ["UnknownOptionError", "check_group_options", "group_options", "option_message", "repository"]

#: groups left to Hydra: its own (launchers, sweepers, logging), which its plugins fill in their own ways
SKIPPED_PREFIXES = ("hydra",)
#: keys of an entry's primary config that name an option of a group: (entry, key) → group
OPTION_KEYS: dict[tuple[str, str], str] = {("ablation", "sweep"): "experiment"}


class UnknownOptionError(ConfigKeyError):
    """A command line names an option that its config group does not have; the message has the closest ones."""


def _parse_argv(argv: Sequence[str]) -> tuple[list[str], list[str]] | None:
    """(overrides, extra search-path dirs from ``--config-dir``) of a command line; None when not checked
    (``--help``, ``--config-path``: another primary config tree)."""
    from hydra._internal.utils import get_args_parser

    with contextlib.redirect_stderr(io.StringIO()):
        try:
            args, _ = get_args_parser().parse_known_args(list(argv))
        except SystemExit:
            return None
    if args.help or args.hydra_help or args.info or args.shell_completion or args.config_path:
        return None
    return list(args.overrides or []), [args.config_dir] if args.config_dir else []


def _searchpath_entries(overrides: Sequence[Any]) -> list[str]:
    """The entries of a ``hydra.searchpath=[…]`` override (``file://…``, ``pkg://…``)."""
    entries: list[str] = []
    for override in overrides:
        if override.get_key_element().lstrip("+~") != "hydra.searchpath" or override.is_sweep_override():
            continue
        value = override.value()
        entries.extend(str(v) for v in (value if isinstance(value, (list, tuple)) else [value]) if v)
    return entries


def repository(search_path: Sequence[str] = (), config_dirs: Sequence[str] = ()) -> Any:
    """Hydra's config repository over forcevision's search path: conf/, the search-path plugins' trees, Hydra's
    own, the ConfigStore, and ``search_path`` entries (``file://…``) and ``config_dirs`` added."""
    from pathlib import Path

    from hydra._internal.config_repository import ConfigRepository
    from hydra._internal.utils import create_config_search_path

    from forcevision.utils.paths import config_dir

    path = create_config_search_path(str(config_dir()))
    for folder in config_dirs:
        path.prepend(provider="command-line", path=f"file://{Path(folder).resolve()}")
    for entry in search_path:
        path.append(provider="hydra.searchpath in command-line", path=entry)
    return ConfigRepository(path)


def _walk(repo: Any, group: str, prefix: str = "") -> Iterator[str]:
    from hydra.core.object_type import ObjectType

    yield from (f"{prefix}{name}" for name in repo.get_group_options(group, ObjectType.CONFIG))
    components = {registry.group for registry in REGISTRIES.values()}
    for sub in repo.get_group_options(group, ObjectType.GROUP):
        if f"{group}/{sub}" not in components:  # model/encoder is a group of its own, not model's options
            yield from _walk(repo, f"{group}/{sub}", f"{prefix}{sub}/")


def group_options(group: str, repo: Any = None) -> list[str]:
    """Every option of config ``group`` (sorted), those in sub-folders as ``<folder>/<name>``
    (``experiment=explore/<name>``); the component groups under it (``model/encoder``) are groups of their own."""
    repo = repo if repo is not None else repository()
    if not repo.group_exists(group):
        return []
    return sorted(set(_walk(repo, group)))


def option_message(
    key: str, group: str, option: str, options: Sequence[str], removed: Sequence[str] = ()
) -> str:
    """``<key>=<option>: unknown option of <group>; did you mean <key>=<close>?``, then the group's options.

    Close options are matched on the whole name and on its last part (``explore/<name>``); ``removed``
    (experiment names that were removed) are matched too and named as removed.
    """

    def score(name: str) -> float:
        """How close ``name`` (or its last part) is to the option given (or its last part)."""
        probes = {option, option.rpartition("/")[2]}
        return max(
            difflib.SequenceMatcher(None, p, n).ratio()
            for p in probes
            for n in {name, name.rpartition("/")[2]}
        )

    def closest(names: Sequence[str], cutoff: float) -> list[tuple[float, str]]:
        scored = [(score(n), n) for n in names]
        return sorted((sn for sn in scored if sn[0] >= cutoff), key=lambda sn: (-sn[0], sn[1]))[:3]

    live = closest(options, 0.6)
    best = live[0][0] if live else 0.0
    # a removed name only when it is closer than every option (pc_tcn_livr: the removed pc_tcn_liver)
    gone = [n for s, n in closest([r for r in removed if r not in options], 0.6) if s > best][:1]
    live = [n for _, n in live]
    msg = f"{key}={option}: unknown option of {group}"
    if live:
        msg += f"; did you mean {' or '.join(f'{key}={c}' for c in live)}?"
    if gone:
        msg += "".join(f" ({key}={c} was removed: {REMOVED_EXPERIMENTS[c]})" for c in gone)
    return msg + f" (options of {group}: {', '.join(options) or '(none)'})"


def _values(override: Any) -> list[str]:
    """The option names a group override gives (sweeps and lists each value); non-strings are left to Hydra."""
    from hydra.core.override_parser.types import ChoiceSweep, Glob

    value = override.value()
    if isinstance(value, Glob):
        return []
    if isinstance(value, ChoiceSweep):
        value = list(value.list)
    elif override.is_sweep_override():
        return []  # range / interval sweeps over a group: Hydra reports them
    values = value if isinstance(value, (list, tuple)) else [value]
    return [v for v in values if isinstance(v, str) and v and "${" not in v]


def check_group_options(argv: Sequence[str], config_name: str | None = None, repo: Any = None) -> None:
    """Raise :class:`UnknownOptionError` for a group override whose option no config source holds.

    A removed experiment (:mod:`forcevision.config.renamed`) raises its own error with the replacement
    instead. Hydra's own groups (``hydra/…``) and malformed overrides are left to Hydra.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    parsed_argv = _parse_argv(argv)
    if parsed_argv is None:
        return
    lines, config_dirs = parsed_argv
    try:
        parsed = OverridesParser.create().parse_overrides(lines)
    except HydraException:
        return  # Hydra reports a malformed override itself
    if repo is None:
        repo = repository(_searchpath_entries(parsed), config_dirs)

    def exists(group: str, option: str) -> bool:
        return bool(repo.config_exists(f"{group}/{option}"))

    check_renamed(list(argv), config_name, exists=lambda name: exists("experiment", name))
    for override in parsed:
        if override.is_delete():
            continue
        key = override.key_or_group
        group = OPTION_KEYS.get((config_name or "", key.lstrip("+~")))
        if group is None:
            if key.startswith(SKIPPED_PREFIXES) or "." in key or not repo.group_exists(key):
                continue
            group = key
        for option in _values(override):
            if not exists(group, option):
                removed = list(REMOVED_EXPERIMENTS) if group == "experiment" else []
                shown = override.get_key_element().lstrip("+~")
                raise UnknownOptionError(
                    option_message(shown, group, option, group_options(group, repo), removed)
                )
