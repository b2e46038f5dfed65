"""Named registries of swappable components (encoders, fusion ops, temporal heads).

A component config is ``{name: <registered name>, **kwargs}``. The registry resolves the name,
validates the kwargs against the constructor's signature and builds the object; every error names
the config key that caused it and suggests the closest valid spelling.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import inspect
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "ComponentConfigError",
    "DuplicateComponentError",
    "Entry",
    "Registry",
    "UnknownComponentError",
    "ENCODERS",
    "FUSIONS",
    "TEMPORAL_HEADS",
    "REGISTRIES",
]


class ComponentConfigError(ValueError):
    """A component config names an unknown key or misses a required one."""


class UnknownComponentError(KeyError):
    """A config asks for a component name that no registry entry has."""

    def __str__(self) -> str:  # KeyError quotes its message; show it plainly
        return str(self.args[0])


class DuplicateComponentError(ValueError):
    """Two owners registered the same name without ``replace=True``."""


@functools.lru_cache(maxsize=4)
def _top_level_distributions(path: tuple[str, ...]) -> Mapping[str, list[str]]:
    """``packages_distributions()`` for one ``sys.path``: it reads every installed distribution's file list
    (~0.3 s with ~200 installed), so it is read once per path, not once per registered component."""
    from importlib.metadata import packages_distributions

    return packages_distributions()


def _distribution_of(module: str) -> str | None:
    """The installed distribution that provides a top-level module, if any."""
    top = module.split(".")[0]
    dists = _top_level_distributions(tuple(sys.path)).get(top)
    return dists[0] if dists else None


@dataclass(frozen=True)
class Entry:
    """One registered component and where it came from."""

    name: str
    obj: Callable[..., Any]
    module: str
    distribution: str | None

    @property
    def owner(self) -> str:
        """Human-readable origin: module plus the distribution that shipped it (``built-in`` for
        forcevision's own components, whether it is installed from a wheel or editable from a clone)."""
        if self.distribution:
            dist = self.distribution
        elif self.module.startswith("forcevision.") and not self.module.startswith(
            "forcevision.user_plugins"
        ):
            dist = "built-in"
        else:
            dist = "not an installed distribution"
        return f"{self.module} ({dist})"

    def parameters(self, injected: frozenset[str] = frozenset()) -> dict[str, inspect.Parameter]:
        """User-configurable constructor parameters (injected ones such as ``in_dim`` removed)."""
        params = inspect.signature(self.obj).parameters
        return {
            k: p
            for k, p in params.items()
            if k not in injected and k != "self" and p.kind not in (p.VAR_POSITIONAL,)
        }

    def defaults(self, injected: frozenset[str] = frozenset()) -> dict[str, Any]:
        """Defaults of the configurable parameters that are plain YAML values."""
        out: dict[str, Any] = {}
        for k, p in self.parameters(injected).items():
            if p.kind is p.VAR_KEYWORD or p.default is p.empty:
                continue
            if _is_plain(p.default):
                out[k] = list(p.default) if isinstance(p.default, tuple) else p.default
        return out

    def signature(self, injected: frozenset[str] = frozenset()) -> str:
        """The configurable part of the constructor signature, for listings."""
        parts = []
        for k, p in self.parameters(injected).items():
            if p.kind is p.VAR_KEYWORD:
                parts.append(f"**{k}")
            elif p.default is p.empty:
                parts.append(k)
            else:
                parts.append(f"{k}={p.default!r}")
        return f"({', '.join(parts)})"


def _is_plain(value: Any) -> bool:
    if value is None or isinstance(value, (bool, int, float, str)):
        return True
    if isinstance(value, (list, tuple)):
        return all(_is_plain(v) for v in value)
    return False


class Registry:
    """A name → component table with validated construction.

    ``injected`` names constructor arguments that the framework supplies (dimensions derived from
    other components), which therefore never appear in YAML.
    """

    def __init__(self, kind: str, group: str, injected: tuple[str, ...] = ()) -> None:
        self.kind = kind
        self.group = group
        self.injected = frozenset(injected)
        self._entries: dict[str, Entry] = {}

    # -- registration -------------------------------------------------------------------------
    def register(
        self,
        name: str | None = None,
        obj: Callable[..., Any] | None = None,
        *,
        replace: bool = False,
        distribution: str | None = None,
    ) -> Callable[..., Any]:
        """Register ``obj`` under ``name``; usable as ``@REG.register("name")`` or directly."""

        def add(target: Callable[..., Any]) -> Callable[..., Any]:
            key = name or getattr(target, "__name__", None)
            if not key:
                raise ValueError(f"{self.kind}: a component needs a name")
            module = getattr(target, "__module__", "?")
            entry = Entry(key, target, module, distribution or _distribution_of(module))
            old = self._entries.get(key)
            if old is not None and old.obj is not target and not replace:
                if old.module == entry.module and getattr(old.obj, "__qualname__", None) == getattr(
                    target, "__qualname__", None
                ):
                    # the same module imported again (e.g. discovery in a re-imported plugin file)
                    self._entries[key] = entry
                    return target
                raise DuplicateComponentError(
                    f"{self.kind} '{key}' is registered twice: first by {old.owner}, "
                    f"then by {entry.owner}. Rename one, or pass replace=True to override on purpose."
                )
            self._entries[key] = entry
            return target

        if obj is not None:
            return add(obj)
        return add

    def unregister(self, name: str) -> None:
        """Remove a name (used by tests and by plugins that withdraw a component)."""
        self._entries.pop(name, None)

    # -- lookup -------------------------------------------------------------------------------
    def _ensure_discovered(self) -> None:
        from forcevision.registry import discovery

        discovery.ensure_discovered()

    def names(self) -> list[str]:
        """Sorted registered names (after discovery)."""
        self._ensure_discovered()
        return sorted(self._entries)

    def entries(self) -> Iterator[Entry]:
        """Entries in name order (after discovery)."""
        self._ensure_discovered()
        for key in sorted(self._entries):
            yield self._entries[key]

    def __contains__(self, name: object) -> bool:
        self._ensure_discovered()
        return name in self._entries

    def get(self, name: str, *, config_key: str | None = None) -> Entry:
        """The entry for ``name``, or an error listing valid names, close matches and failed plugins."""
        self._ensure_discovered()
        if name in self._entries:
            return self._entries[name]
        from forcevision.registry import discovery

        where = f"{config_key}: " if config_key else ""
        valid = sorted(self._entries)
        close = difflib.get_close_matches(str(name), valid, n=3, cutoff=0.5)
        msg = f"{where}unknown {self.kind} '{name}'."
        if close:
            msg += f" Did you mean {' or '.join(repr(c) for c in close)}?"
        msg += f" Valid names: {', '.join(valid) or '(none)'}."
        failed = discovery.failed_plugins()
        if failed:
            reasons = "; ".join(f"plugin '{p}' failed to load: {why}" for p, why in failed.items())
            msg += f" It may come from a plugin that could not be imported — {reasons}"
        raise UnknownComponentError(msg)

    # -- construction -------------------------------------------------------------------------
    def validate(self, cfg: Mapping[str, Any], *, config_key: str) -> tuple[Entry, dict[str, Any]]:
        """Check a component config; return its entry and the kwargs (without ``name``)."""
        if not isinstance(cfg, Mapping) or "name" not in cfg:
            raise ComponentConfigError(
                f"{config_key}: a {self.kind} config needs a 'name' key, got {dict(cfg) if isinstance(cfg, Mapping) else cfg!r}"
            )
        entry = self.get(str(cfg["name"]), config_key=f"{config_key}.name")
        kwargs = {k: v for k, v in cfg.items() if k != "name"}
        params = entry.parameters(self.injected)
        takes_any = any(p.kind is p.VAR_KEYWORD for p in params.values())
        allowed = [k for k, p in params.items() if p.kind is not p.VAR_KEYWORD]
        for key in kwargs:
            if key in self.injected:
                raise ComponentConfigError(
                    f"{config_key}: key '{key}' of {entry.name} is derived by forcevision from the "
                    f"other components; remove it from the config"
                )
            if key not in params and not takes_any:
                close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
                hint = f" — did you mean '{close[0]}'?" if close else ""
                raise ComponentConfigError(
                    f"{config_key}: unknown key '{key}' for {entry.name}{hint} "
                    f"Valid keys: {', '.join(allowed) or '(none)'}."
                )
        for key, p in params.items():
            if p.default is p.empty and p.kind not in (p.VAR_KEYWORD,) and key not in kwargs:
                raise ComponentConfigError(f"{config_key}: {entry.name} needs key '{key}'")
        return entry, kwargs

    def build(self, cfg: Mapping[str, Any], *, config_key: str, **injected: Any) -> Any:
        """Validate ``cfg`` and construct the component, passing framework-derived ``injected`` args."""
        entry, kwargs = self.validate(cfg, config_key=config_key)
        params = inspect.signature(entry.obj).parameters
        extra = {k: v for k, v in injected.items() if k in params}
        obj = entry.obj(**kwargs, **extra)
        with contextlib.suppress(AttributeError):
            obj.component_name = entry.name
        return obj


ENCODERS = Registry("encoder", group="model/encoder")
FUSIONS = Registry("fusion", group="model/fusion", injected=("in_dims",))
TEMPORAL_HEADS = Registry("temporal head", group="model/temporal", injected=("in_dim",))
REGISTRIES: dict[str, Registry] = {"encoders": ENCODERS, "fusions": FUSIONS, "temporal_heads": TEMPORAL_HEADS}
