"""Turn the ``data`` config into recordings: the built-in synthetic benchmark or real folders."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from forcevision.data.recording import Recording

FORMATS = ("auto", "gao2018", "store", "synthetic")


def _is_gao2018(folder: Path) -> bool:
    return (
        any(folder.glob("rgbimage*")) and any(folder.glob("depthimage*")) and (folder / "Force_ori").is_dir()
    )


def synthetic_held_out(data: Mapping[str, Any]) -> int | None:
    """The recordings a ``data`` config holds out whole because it generates them as such: the last
    ``data.synthetic.held_out`` where the data is generated (``root`` null or ``format: synthetic``), else None
    (a user's ``data.root`` is split as ``data.split`` says, whatever the synthetic block holds)."""
    if data.get("root") is not None and data.get("format") != "synthetic":
        return None
    count = int((data.get("synthetic") or {}).get("held_out") or 0)
    return count or None


def load_recordings(data: Mapping[str, Any]) -> list[Recording]:
    """Recordings named by the ``data`` config (``root`` null → generated synthetic benchmark).

    ``root`` may be one recording folder or a folder whose sub-folders are recordings; ``auto`` accepts
    stores (see forcevision.data.store, opened memory-mapped unless ``mmap: false``) and the gao2018 layout.
    """
    fmt = data.get("format", "auto")
    if fmt not in FORMATS:
        raise ValueError(f"data.format: unknown format '{fmt}'; valid: {', '.join(FORMATS)}")
    root = data.get("root")
    if root is None or fmt == "synthetic":
        from forcevision.synth.generate import generate_recordings

        syn = dict(data.get("synthetic") or {})
        if syn.get("views") is not None:
            syn["views"] = list(syn["views"])
        return generate_recordings(**syn)
    folder = Path(str(root)).expanduser()
    if not folder.is_dir():
        raise FileNotFoundError(f"data.root: '{folder}' is not a folder")
    from forcevision.data.formats.gao2018 import read_gao2018
    from forcevision.data.store import is_store, open_store

    mmap = bool(data.get("mmap", True))
    kinds = ("store", "gao2018") if fmt == "auto" else (fmt,)

    def kind_of(p: Path) -> str | None:
        if "store" in kinds and is_store(p):
            return "store"
        if "gao2018" in kinds and _is_gao2018(p):
            return "gao2018"
        return None

    def read(p: Path, kind: str) -> Recording:
        return open_store(p, mmap=mmap) if kind == "store" else read_gao2018(p)

    own = kind_of(folder)
    if own is not None:
        return [read(folder, own)]
    subs = [(p, kind_of(p)) for p in sorted(folder.iterdir()) if p.is_dir() and not p.name.startswith(".")]
    found = [(p, k) for p, k in subs if k is not None]
    if not found:
        raise ValueError(
            f"data.root: '{folder}' holds no recording in a known layout (format={fmt}); expected a store "
            "(meta.json with schema_version) or rgbimage*/, depthimage*/ and Force_ori/ (gao2018) in it "
            "or in its sub-folders"
        )
    return [read(p, k) for p, k in found]
