"""Reference pages generated from the code: the registries, the config groups and the experiments.

The docs site (``mkdocs.yml``, hook :mod:`forcevision.docsite.hook`) renders them at build time, so the
reference can never drift from what the registries and ``conf/`` hold. ``python -m forcevision.docsite.reference
<dir>`` writes the same pages as Markdown files, for reading without a site.
"""

from __future__ import annotations

import sys
from pathlib import Path

from forcevision.registry import REGISTRIES, discovery
from forcevision.utils.paths import config_dir

__all__ = ["PAGES", "configuration_reference", "experiments_reference", "main", "pages"]

#: entry configs (``conf/<name>.yaml``) and the command each one configures
ENTRY_CONFIGS = {
    "train": "python -m forcevision",
    "eval": "python -m forcevision eval",
    "predict": "python -m forcevision predict",
    "stream": "python -m forcevision stream",
    "export": "python -m forcevision export",
    "ingest": "python -m forcevision ingest",
    "ply": "python -m forcevision ply",
    "synth": "python -m forcevision synth",
    "ablation": "python -m forcevision ablation",
    "bench": "python -m forcevision bench",
    "plugins": "python -m forcevision plugins",
}


def _header_comment(path: Path) -> str:
    """The leading comment lines of a YAML file (``# @package`` lines left out), joined."""
    lines = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        text = line.lstrip("#").strip()
        if not text.startswith("@package"):
            lines.append(text)
    return " ".join(lines)


def _cell(text: str) -> str:
    """Text safe inside a Markdown table cell."""
    return text.replace("|", "\\|").replace("\n", " ")


def _first_doc_line(obj: object) -> str:
    doc = (getattr(obj, "__doc__", None) or "").strip()
    return doc.splitlines()[0] if doc else ""


def _group_options(conf: Path) -> dict[str, list[Path]]:
    """Config groups (folders of ``conf/``, nested ones as ``a/b``) and their option files."""
    groups: dict[str, list[Path]] = {}
    for folder in sorted(p for p in conf.rglob("*") if p.is_dir()):
        options = sorted(folder.glob("*.yaml"))
        if options:
            groups[folder.relative_to(conf).as_posix()] = options
    return groups


def configuration_reference(conf: Path | None = None) -> str:
    """Markdown: every registered component with its parameters, every config group with its options,
    and the entry configs verbatim (their comments document each key)."""
    conf = conf or config_dir()
    discovery.ensure_discovered()
    out = [
        "# Configuration reference",
        "",
        "Generated from the registries and `conf/` when the site is built "
        "(`forcevision/docsite/reference.py`); `python -m forcevision plugins` prints the same component listing.",
        "",
        "## Components",
        "",
    ]
    for key, registry in REGISTRIES.items():
        injected = ", ".join(sorted(registry.injected)) or "none"
        out += [
            f"### {key}",
            "",
            f"Selected with `{registry.group}=<name>`; injected by the framework (never in YAML): {injected}.",
            "",
            "| name | parameters (defaults) | what | origin |",
            "| --- | --- | --- | --- |",
        ]
        for entry in registry.entries():
            signature = entry.signature(registry.injected)
            out.append(
                f"| `{entry.name}` | `{_cell(signature)}` | {_cell(_first_doc_line(entry.obj))} "
                f"| {_cell(entry.owner)} |"
            )
        out.append("")
    out += ["## Config groups", "", "| group | option | what |", "| --- | --- | --- |"]
    for group, options in _group_options(conf).items():
        if group == "experiment":
            continue  # its own page
        for option in options:
            out.append(f"| `{group}` | `{option.stem}` | {_cell(_header_comment(option))} |")
    out += ["", "Experiments are listed in [Experiments](experiments.md).", "", "## Entry configs", ""]
    for name, command in ENTRY_CONFIGS.items():
        path = conf / f"{name}.yaml"
        if path.is_file():
            out += [
                f"### `{command}` (conf/{name}.yaml)",
                "",
                "```yaml",
                path.read_text(encoding="utf-8").rstrip(),
                "```",
                "",
            ]
    return "\n".join(out) + "\n"


#: the README section that says which experiment fits which data, repeated on the experiments page
FITS_YOUR_DATA = "## Which experiment fits your data"


def fits_your_data(readme: Path) -> list[str]:
    """The README's "which experiment fits your data" section (its table of data → composition, with the
    measured × median), as lines; empty where there is no README (an installed wheel)."""
    if not readme.is_file():
        return []
    lines = readme.read_text(encoding="utf-8").splitlines()
    if FITS_YOUR_DATA not in lines:
        return []
    start = lines.index(FITS_YOUR_DATA)
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    return [line.replace("](docs/", "](") for line in lines[start:end]]


def experiments_reference(conf: Path | None = None) -> str:
    """Markdown: which experiment fits which data (the README's table), then every ``experiment=`` with its
    description and the file that composes it."""
    conf = conf or config_dir()
    out = [
        "# Experiments",
        "",
        "Each is a small diff over `conf/train.yaml`: `python -m forcevision experiment=<name>`. Generated "
        "from `conf/experiment/` when the site is built. Measured results are in [Results](results.md).",
        "",
        *fits_your_data(conf.parent / "README.md"),
        "## Every experiment",
        "",
        "| experiment | what |",
        "| --- | --- |",
    ]
    root = conf / "experiment"
    # the named studies first, then the exploratory ones (experiment=explore/<name>)
    files = sorted(root.rglob("*.yaml"), key=lambda p: (len(p.relative_to(root).parts), p.as_posix()))
    names = {p: p.relative_to(root).with_suffix("").as_posix() for p in files}
    out += [f"| `{names[p]}` | {_cell(_header_comment(p))} |" for p in files]
    out.append("")
    for path in files:
        out += [f"## {names[path]}", "", "```yaml", path.read_text(encoding="utf-8").rstrip(), "```", ""]
    return "\n".join(out) + "\n"


#: generated page (path inside the site) → its builder
PAGES = {"configuration.md": configuration_reference, "experiments.md": experiments_reference}


def pages() -> dict[str, str]:
    """Every generated page: its path inside the site → Markdown."""
    return {name: build() for name, build in PAGES.items()}


def main(argv: list[str] | None = None) -> int:
    """``python -m forcevision.docsite.reference <dir>``: write the generated pages into ``dir``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m forcevision.docsite.reference <output folder>", file=sys.stderr)
        return 2
    folder = Path(args[0])
    folder.mkdir(parents=True, exist_ok=True)
    from forcevision.utils.outputs import atomic_write_text

    for name, text in pages().items():
        atomic_write_text(folder / name, text)
        print(folder / name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
