"""Every registered component as plain rows (name, config group, origin, signature), after discovery."""

from __future__ import annotations

from forcevision.registry import REGISTRIES, discovery

__all__ = ["component_listing"]


def component_listing() -> dict[str, list[dict[str, str]]]:
    """Components per registry: name, config group, origin (module and distribution), signature."""
    discovery.ensure_discovered()
    out: dict[str, list[dict[str, str]]] = {}
    for key, registry in REGISTRIES.items():
        out[key] = [
            {
                "name": e.name,
                "group": registry.group,
                "origin": e.owner,
                "signature": e.signature(registry.injected),
            }
            for e in registry.entries()
        ]
    return out
