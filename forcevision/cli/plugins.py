"""``python -m forcevision plugins``: list every registered component with its origin and signature.

A Hydra app on ``conf/plugins.yaml`` (``json=true``, ``plugins.dirs=[DIR]``; ``--help`` lists them). The
former flags ``--json`` and ``--plugin-dir DIR`` are still accepted and mean the same.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence

from omegaconf import DictConfig

from forcevision.config.app import quoted, run_app
from forcevision.registry import REGISTRIES, discovery
from forcevision.registry.listing import component_listing


def print_tables(data: dict[str, list[dict[str, str]]], failed: dict[str, str]) -> None:
    """The listing as one rich table per registry, then the plugins loaded and those that failed."""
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


def run(cfg: DictConfig) -> int:
    """Hydra task: discover (``plugins.dirs`` too), then print the listing as tables or as JSON."""
    discovery.discover(plugin_dirs=[str(d) for d in cfg.plugins.dirs or []])
    data, failed = component_listing(), discovery.failed_plugins()
    if cfg.json:
        print(json.dumps({"components": data, "failed_plugins": failed}, indent=2))
    else:
        print_tables(data, failed)
    return 0


def from_legacy_flags(argv: Sequence[str]) -> list[str]:
    """The former argparse flags as overrides: ``--json`` → ``json=true``, ``--plugin-dir D`` → ``plugins.dirs``."""
    out, dirs, args = [], [], list(argv)
    while args:
        arg = args.pop(0)
        if arg == "--json":
            out.append("json=true")
        elif arg == "--plugin-dir" and args:
            dirs.append(args.pop(0))
        elif arg.startswith("--plugin-dir="):
            dirs.append(arg.split("=", 1)[1])
        else:
            out.append(arg)
    if dirs:
        out.append("plugins.dirs=[" + ",".join(quoted(d) for d in dirs) + "]")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/plugins.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    args = from_legacy_flags(sys.argv[1:] if argv is None else argv)
    return run_app("plugins", run, args)


if __name__ == "__main__":
    sys.exit(main())
