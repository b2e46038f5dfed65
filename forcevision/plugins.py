"""``python -m forcevision.plugins``: list every registered component with its origin and signature."""

from __future__ import annotations

import argparse
import json
import sys

from forcevision import discovery
from forcevision.registry import REGISTRIES


def listing() -> dict[str, list[dict[str, str]]]:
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


def main(argv: list[str] | None = None) -> int:
    """Print the listing as a table (or JSON with ``--json``); report plugins that failed to load."""
    parser = argparse.ArgumentParser(prog="python -m forcevision.plugins", description=__doc__)
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.add_argument("--plugin-dir", action="append", default=[], help="also load this plugins folder")
    args = parser.parse_args(argv)
    discovery.discover(plugin_dirs=args.plugin_dir)
    data = listing()
    failed = discovery.failed_plugins()
    if args.json:
        print(json.dumps({"components": data, "failed_plugins": failed}, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    console = Console(width=max(Console().width, 140))
    for key, rows in data.items():
        table = Table(title=f"{key} (select with {REGISTRIES[key].group}=<name>)")
        for col in ("name", "origin", "signature"):
            table.add_column(col, overflow="fold")
        for row in rows:
            table.add_row(row["name"], row["origin"], row["signature"])
        console.print(table)
    loaded = discovery.loaded_plugins()
    if loaded:
        console.print("plugins loaded: " + ", ".join(f"{k} ({v})" for k, v in loaded.items()))
    for name, why in failed.items():
        console.print(f"[red]plugin '{name}' failed to load: {why}[/red]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
