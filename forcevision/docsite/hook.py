"""MkDocs hook (``mkdocs.yml: hooks``): adds the pages generated from the code to the site at build time."""

from __future__ import annotations

from typing import Any


def on_files(files: Any, config: Any) -> Any:
    """Add :data:`forcevision.docsite.reference.PAGES` (configuration reference, experiments) as generated files."""
    from mkdocs.structure.files import File

    from forcevision.docsite.reference import pages

    for name, text in pages().items():
        existing = files.get_file_from_path(name)
        if existing is not None:
            files.remove(existing)
        files.append(File.generated(config, name, content=text))
    return files
