"""The errors a config raises: a key nothing reads, a component name no registry has, a composition that cannot work.

Each message names the config key at fault and what to change."""

from __future__ import annotations

from forcevision.registry import UnknownComponentError

__all__ = ["CompositionError", "ConfigKeyError", "UnknownComponentNameError"]


class ConfigKeyError(ValueError):
    """A config (YAML or command line) names a key that nothing reads; the message has the full key and
    the closest valid ones."""


class UnknownComponentNameError(ConfigKeyError, UnknownComponentError):
    """A component config names no registered component (a ConfigKeyError and an UnknownComponentError)."""


class CompositionError(ValueError):
    """A composition that cannot work (say, a depth encoder over data without depth); the message says
    what to change."""
