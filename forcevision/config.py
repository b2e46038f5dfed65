"""Hydra glue: registered components become config-group options without any YAML.

Every registry entry is stored in Hydra's ConfigStore under its group (``model/encoder``,
``model/fusion``, ``model/temporal``) as ``{name: ..., **constructor defaults}``, so a plugin's
encoder is selectable as ``model/encoder@model.encoders.rgb=my_encoder``. A YAML file of the same
name in ``conf/`` takes precedence (Hydra searches the file tree first).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from forcevision.registry import REGISTRIES


def register_component_configs() -> int:
    """Store a config node for every registered component; returns how many were stored."""
    from forcevision.paths import config_dir

    cs = ConfigStore.instance()
    root = config_dir()
    count = 0
    for registry in REGISTRIES.values():
        for entry in registry.entries():
            if (root / registry.group / f"{entry.name}.yaml").is_file():
                continue  # the YAML is the option; a same-named node would become its schema
            node = {"name": entry.name, **entry.defaults(registry.injected)}
            cs.store(group=registry.group, name=entry.name, node=node, provider="forcevision")
            count += 1
    return count


def to_container(cfg: Any) -> Any:
    """A resolved plain-Python copy of an OmegaConf node (dicts and lists), or the value itself."""
    if isinstance(cfg, DictConfig) or OmegaConf.is_config(cfg):
        return OmegaConf.to_container(cfg, resolve=True)
    if isinstance(cfg, Mapping):
        return {k: to_container(v) for k, v in cfg.items()}
    return cfg
