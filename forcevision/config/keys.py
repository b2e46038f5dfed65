"""Strict configs: unknown keys and impossible compositions fail early, naming what to change.

- :func:`forcevision.config.overrides.check_overrides` (before Hydra composes) uses the same schema for
  command-line keys.
- :func:`check_keys` checks a composed config: every key must exist in the *schema*, the config composed
  from the same group options without the ``_global_`` overlays (experiment, debug, protocol), so a typo in
  an experiment YAML (which would silently add a key) fails. Component nodes (``model.encoders.<slot>``,
  ``model.fusion``, ``model.temporal``) are checked against the registered component's constructor,
  ``_target_`` nodes against their class's signature, ``data.synthetic`` against the generator's.

What cannot work whatever the keys (an encoder over recordings without its modality, a window longer
than a block) is :mod:`forcevision.runner.composition`'s.
"""

from __future__ import annotations

import contextlib
import difflib
import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from omegaconf import DictConfig, OmegaConf

from forcevision.config.errors import CompositionError, ConfigKeyError, UnknownComponentNameError
from forcevision.registry import UnknownComponentError

__all__ = [
    "allowed_keys",
    "compose_config",
    "group_names",
    "join_key",
    "OPTIONAL_KEYS",
    "OVERLAY_GROUPS",
    "CompositionError",
    "ConfigKeyError",
    "UnknownComponentNameError",
    "check_keys",
    "parameters",
    "unknown_key_message",
]

#: config groups whose options are ``_global_`` diffs over the others (not part of the key schema)
OVERLAY_GROUPS = ("experiment", "debug", "protocol", "hparams_search")
#: keys read when present that no group option's YAML writes (each documented where it is read)
OPTIONAL_KEYS: dict[str, tuple[str, ...]] = {
    "data": ("margin", "mmap"),  # data.margin: lit/datamodule.py; data.mmap: data/loading.py
    "optim": ("momentum",),  # optim.name=sgd: lit/module.py
}
#: nodes whose keys are free names (encoder slots); their children are checked one by one
FREE_KEYED = ("model.encoders",)
#: nodes of instantiable children (``_target_``): a child that is neither in the schema nor instantiable
#: (a mistyped callback name) would be silently skipped, so it is an unknown key
INSTANTIABLE = ("callbacks", "logger")
#: plain callables whose keyword arguments a config node is (checked like a component's)
SIGNATURES: dict[str, str] = {"data.synthetic": "forcevision.synth.generate:generate_recordings"}
#: Hydra's own keys of an instantiable node
HYDRA_NODE_KEYS = ("_target_", "_partial_", "_recursive_", "_convert_", "_args_")
#: ``_target_`` prefixes whose class is imported to read its signature (as safety.py allows them)
INSPECTED_TARGETS = ("lightning.", "forcevision.")


def join_key(parent: str, key: str) -> str:
    return f"{parent}.{key}" if parent else key


def unknown_key_message(
    parent: str,
    key: str,
    valid: Sequence[str],
    note: str = "",
    listed: Sequence[str] | None = None,
    elsewhere: Sequence[str] = (),
) -> str:
    """``<parent>.<key>: unknown key; did you mean <parent>.<close>?``, then the valid keys at that level
    (``listed`` when given: a shorter list than all ``valid`` ones). Without a close key at that level,
    the full keys of ``elsewhere`` (every key of the config) whose last part is close are suggested, so
    ``tolerance`` finds ``sync.tolerance_ms``."""
    valid = sorted({str(v) for v in valid})
    close = [join_key(parent, c) for c in difflib.get_close_matches(str(key), valid, n=3, cutoff=0.6)]
    if not close and elsewhere:
        by_leaf: dict[str, list[str]] = {}
        for full in elsewhere:
            by_leaf.setdefault(str(full).rpartition(".")[2], []).append(str(full))
        leaves = difflib.get_close_matches(str(key), list(by_leaf), n=3, cutoff=0.6)
        close = [full for leaf in leaves for full in by_leaf[leaf]][:3]
    msg = f"{join_key(parent, key)}: unknown key{note}"
    if close:
        msg += f"; did you mean {' or '.join(close)}?"
    where = parent or "the top level"
    shown = valid if listed is None else list(dict.fromkeys(str(v) for v in listed))
    return msg + f" (valid keys at {where}: {', '.join(shown) or '(none)'})"


# -- what keys a node may have ------------------------------------------------------------------------
def _registry_of(path: str) -> Any:
    """The registry whose component config lives at ``path``, or None."""
    from forcevision.registry import ENCODERS, FUSIONS, TEMPORAL_HEADS

    parts = path.split(".")
    if path == "model.fusion":
        return FUSIONS
    if path == "model.temporal":
        return TEMPORAL_HEADS
    if len(parts) == 3 and parts[:2] == ["model", "encoders"]:
        return ENCODERS
    return None


def parameters(obj: Callable[..., Any], skip: Sequence[str] = ()) -> list[str] | None:
    """Keyword parameters of a callable, or None when it takes ``**kwargs`` (anything goes)."""
    try:
        params = inspect.signature(obj).parameters
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return None
    return [k for k, p in params.items() if k not in skip and k != "self" and p.kind is not p.VAR_POSITIONAL]


def _target_parameters(target: Any) -> list[str] | None:
    """Constructor parameters of an allowed ``_target_`` class (None: not inspected, anything goes)."""
    name = str(target)
    if not name.startswith(INSPECTED_TARGETS):
        return None
    from hydra.utils import get_object

    try:
        obj = get_object(name)
    except Exception:  # an unimportable target is reported where it is instantiated
        return None
    return parameters(obj)


def _signature_parameters(path: str) -> list[str] | None:
    import importlib

    module, _, name = SIGNATURES[path].partition(":")
    return parameters(getattr(importlib.import_module(module), name), skip=("progress",))


@dataclass(frozen=True)
class Allowed:
    """The keys a config node may have: all of them, the ones a message lists, and where they come from."""

    keys: tuple[str, ...]
    listed: tuple[str, ...] | None = None
    note: str = ""
    registry: Any = None  # a component node's registry (its validate() runs after the key check)


def allowed_keys(path: str, node: Mapping[str, Any], schema: Any) -> Allowed | None:
    """The keys a config node at ``path`` may have (None: not checked).

    ``schema`` is the same node of the schema config (None where it has none).
    """
    if path == "hydra" or path.startswith("hydra.") or path in FREE_KEYED:
        return None
    schema_keys = tuple(str(k) for k in schema) if isinstance(schema, Mapping) else ()
    registry = _registry_of(path)
    if registry is not None:
        if "name" not in node:
            return None
        try:
            entry = registry.get(str(node["name"]), config_key=f"{path}.name")
        except UnknownComponentError as exc:
            raise UnknownComponentNameError(str(exc)) from None
        params = parameters(entry.obj, skip=tuple(registry.injected))
        if params is None:
            return None
        return Allowed(("name", *params), note=f" for {registry.kind} '{entry.name}'", registry=registry)
    if "_target_" in node:
        params = _target_parameters(node["_target_"])
        if params is None:
            return None
        listed = (*schema_keys, f"any argument of {node['_target_']}")
        return Allowed((*params, *HYDRA_NODE_KEYS, *schema_keys), listed)
    if path in INSTANTIABLE:
        own = (str(k) for k, v in node.items() if v is None or (isinstance(v, Mapping) and "_target_" in v))
        return Allowed((*schema_keys, *own), listed=(*schema_keys, "or any node with a _target_"))
    if path in SIGNATURES:
        params = _signature_parameters(path)
        return None if params is None else Allowed((*params, *schema_keys))
    if not isinstance(schema, Mapping):
        return None
    return Allowed((*schema_keys, *OPTIONAL_KEYS.get(path, ()), *(("hydra",) if not path else ())))


def _check_node(path: str, node: Mapping[str, Any], schema: Any, groups: Sequence[str] = ()) -> None:
    """Raise ConfigKeyError for the first key of ``node`` (at ``path``) that it may not have."""
    allowed = allowed_keys(path, node, schema)
    if allowed is None:
        return
    injected = allowed.registry.injected if allowed.registry is not None else frozenset()
    for key in node:
        if str(key) not in allowed.keys and str(key) not in injected:
            if not path and str(key) in groups:  # a group's options landed under its name
                raise ConfigKeyError(
                    f"{key}: the {key} file's keys sit under a '{key}:' node; an {key} file that sets keys "
                    f"across the config needs '# @package _global_' as its first line (see conf/{key}/)"
                )
            valid = [*allowed.keys, *groups] if not path else allowed.keys
            listed = allowed.listed
            if listed is None and not path:
                listed = [k for k in allowed.keys if k != "hydra"]
            raise ConfigKeyError(unknown_key_message(path, str(key), valid, allowed.note, listed))
    if allowed.registry is not None:  # derived (injected) keys and required ones, as the registry says
        from forcevision.registry import ComponentConfigError

        try:
            allowed.registry.validate(node, config_key=path)
        except ComponentConfigError as exc:
            raise ConfigKeyError(str(exc)) from None


def _leaf(path: str) -> bool:
    """Nodes whose children are values (component kwargs, call arguments), not further config nodes."""
    return _registry_of(path) is not None or path in SIGNATURES


def _walk(node: Any, schema: Any, path: str, groups: Sequence[str]) -> None:
    if not isinstance(node, Mapping):
        return
    _check_node(path, node, schema, groups)
    if _leaf(path) or "_target_" in node:
        return
    for key, value in node.items():
        sub = schema.get(key) if isinstance(schema, Mapping) else None
        _walk(value, sub, join_key(path, str(key)), groups)


def check_keys(cfg: Any, schema: Mapping[str, Any] | None = None) -> None:
    """Raise ConfigKeyError for the first key of ``cfg`` that its schema (see the module) does not have.

    ``schema`` None: composed from the group choices in ``cfg.hydra`` or the running Hydra job's (without
    either, only component, ``_target_`` and ``data.synthetic`` nodes are checked).
    """
    plain = OmegaConf.to_container(cfg, resolve=False) if OmegaConf.is_config(cfg) else dict(cfg)
    groups: list[str] = []
    if schema is None:
        found = _job_schema(plain.get("hydra"))
        if found is not None:
            schema, groups = found
    if schema is None:  # no schema: check only what constructors and signatures define
        _walk_components(plain, "")
        return
    _walk(plain, schema, "", groups)


def _walk_components(node: Any, path: str) -> None:
    if not isinstance(node, Mapping) or path.startswith("hydra"):
        return
    if _leaf(path) or "_target_" in node:
        _check_node(path, node, None)
        return
    for key, value in node.items():
        _walk_components(value, join_key(path, str(key)))


# -- the schema: the same group options without the overlays -------------------------------------------------
@contextlib.contextmanager
def _hydra_context() -> Any:
    """A Hydra context for ``compose``: the running one, or one initialised on the package's conf/."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from forcevision.utils.paths import config_dir

    if GlobalHydra.instance().is_initialized():
        yield
        return
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        yield


def compose_config(config_name: str, overrides: Sequence[str], hydra_config: bool = False) -> DictConfig:
    from hydra import compose

    with _hydra_context():
        return compose(config_name=config_name, overrides=list(overrides), return_hydra_config=hydra_config)


def group_names(choices: Mapping[str, Any]) -> list[str]:
    """Top-level config group names (chosen or not), for suggestions: ``experimnt=…`` → experiment."""
    return sorted(str(g) for g in choices if "/" not in str(g) and "@" not in str(g) and str(g) != "hydra")


def _top_groups(choices: Mapping[str, Any]) -> dict[str, str]:
    """Top-level config groups and their options, overlays and Hydra's own left out."""
    return {
        str(g): str(c)
        for g, c in choices.items()
        if c is not None and "/" not in str(g) and "@" not in str(g) and not str(g).startswith("hydra")
    }


@lru_cache(maxsize=32)
def _schema(config_name: str, choices: tuple[tuple[str, str], ...]) -> dict[str, Any]:
    overrides = [f"{g}={c}" for g, c in choices if g not in OVERLAY_GROUPS]
    return OmegaConf.to_container(compose_config(config_name, overrides), resolve=False)


def _job_schema(hydra: Any = None) -> tuple[dict[str, Any], list[str]] | None:
    """The schema of a config and its group names, from its ``hydra`` node or the running Hydra job's; None
    without either."""
    from hydra.core.hydra_config import HydraConfig

    if isinstance(hydra, Mapping) and (hydra.get("runtime") or {}).get("choices") is not None:
        choices, name = hydra["runtime"]["choices"], (hydra.get("job") or {}).get("config_name")
    elif HydraConfig.initialized():
        hc = HydraConfig.get()
        choices = OmegaConf.to_container(hc.runtime.choices, resolve=False)
        name = hc.job.config_name
    else:
        return None
    if not name:
        return None
    groups = _top_groups(choices)
    try:
        schema = _schema(str(name), tuple(sorted(groups.items())))
    except Exception as exc:  # the schema itself does not compose: keys are checked by their consumers
        import logging

        logging.getLogger(__name__).warning("strict config keys not checked: %s", exc)
        return None
    return schema, group_names(choices)


# -- the command line ------------------------------------------------------------------------------------
