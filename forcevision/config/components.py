"""Hydra glue: registered components become config-group options without any YAML.

Every registry entry is stored in Hydra's ConfigStore under its group (``model/encoder``,
``model/fusion``, ``model/temporal``) as ``{name: ..., **constructor defaults}``, so a plugin's
encoder is selectable as ``model/encoder@model.encoders.rgb=my_encoder``. A YAML file of the same
name in ``conf/``, or in a tree that a Hydra search-path plugin adds (a plugin package's own configs),
takes precedence: no node is stored for it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from forcevision.config.help import register_help_resolver
from forcevision.registry import REGISTRIES


def _file_sources() -> list[Any]:
    """The config sources of forcevision's search path that hold files: its conf/ tree and the trees that
    search-path plugins add (Hydra's own and the ConfigStore left out)."""
    from hydra._internal.config_repository import ConfigRepository
    from hydra._internal.utils import create_config_search_path

    from forcevision.utils.paths import config_dir

    repo = ConfigRepository(create_config_search_path(str(config_dir())))
    return [s for s in repo.get_sources() if s.provider not in ("hydra", "schema") and s.available()]


def _drop_stored(cs: ConfigStore, group: str, name: str) -> None:
    """Remove a node this module stored earlier for an option that now has a YAML on the search path."""
    node: Any = cs.repo
    for part in group.split("/"):
        node = node.get(part, {})
    if getattr(node.get(f"{name}.yaml"), "provider", None) == "forcevision":
        del node[f"{name}.yaml"]


def register_component_configs() -> int:
    """Store a config node for every registered component; returns how many were stored. (The help
    resolver that the primary configs' ``hydra.help.template`` names is registered too, so any composition
    with the Hydra node resolves.)"""
    register_help_resolver()
    cs = ConfigStore.instance()
    sources = _file_sources()
    count = 0
    for registry in REGISTRIES.values():
        for entry in registry.entries():
            if any(s.is_config(f"{registry.group}/{entry.name}") for s in sources):
                # the YAML is the option; a same-named node would become its schema (Hydra merges the two)
                _drop_stored(cs, registry.group, entry.name)
                continue
            node = {"name": entry.name, **entry.defaults(registry.injected)}
            cs.store(group=registry.group, name=entry.name, node=node, provider="forcevision")
            count += 1
    return count


#: the config key naming extra plugin folders (read from the command line before Hydra composes)
PLUGIN_DIRS_KEY = "plugins.dirs"


def plugin_dirs_from_overrides(overrides: Sequence[str]) -> list[str]:
    """Folders named by ``plugins.dirs=[…]`` (or ``+``/``++``) among command-line overrides.

    Read before composition, so that their components can be chosen as config-group options in the
    same command line. Every value of a sweep (``plugins.dirs=[a],[b]``) counts.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    wanted = [o for o in overrides if o.lstrip("+~").split("=", 1)[0] == PLUGIN_DIRS_KEY and "=" in o]
    if not wanted:
        return []
    dirs: list[str] = []
    for override in OverridesParser.create().parse_overrides(wanted):
        values = list(override.sweep_iterator()) if override.is_sweep_override() else [override.value()]
        for value in values:
            dirs.extend([str(v) for v in value] if isinstance(value, (list, tuple)) else [str(value)])
    return dirs


def prepare_composition(overrides: Sequence[str], config_name: str | None = None) -> list[str]:
    """Discover components (plugin folders on the command line included) and expose them as config
    options: what every Hydra entry point runs once, before Hydra composes. Returns the extra folders.

    The command line's group options are checked first (:mod:`forcevision.config.options`): a removed
    experiment raises :class:`forcevision.config.renamed.RemovedExperimentError` with the command that
    replaces it, an option its group lacks an ``UnknownOptionError`` with the closest ones (both are
    ``ConfigKeyError``s). With ``config_name`` (the entry's primary config: ``train``, ``eval``, ``ablation``,
    whose ``sweep=`` names an experiment) the keys are checked too: a key the composed config lacks raises
    :class:`forcevision.config.errors.ConfigKeyError` with its full key and suggestions.
    """
    from forcevision.registry import discovery

    dirs = plugin_dirs_from_overrides(overrides)
    discovery.discover(plugin_dirs=dirs)
    register_component_configs()
    # a removed experiment names its replacement; a mistyped group option (model=rpctcnn) the closest ones
    from forcevision.config.options import check_group_options

    check_group_options(overrides, config_name)
    if config_name is not None:
        from forcevision.config.overrides import check_overrides

        check_overrides(config_name, overrides)
    return dirs


def to_container(cfg: Any) -> Any:
    """A resolved plain-Python copy of an OmegaConf node (dicts and lists), or the value itself."""
    if isinstance(cfg, DictConfig) or OmegaConf.is_config(cfg):
        return OmegaConf.to_container(cfg, resolve=True)
    if isinstance(cfg, Mapping):
        return {k: to_container(v) for k, v in cfg.items()}
    return cfg
