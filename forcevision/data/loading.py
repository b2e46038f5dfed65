"""Turn the ``data`` config into recordings: the built-in synthetic benchmark or real folders."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from forcevision.data.recording import Recording

FORMATS = ("auto", "gao2018", "synthetic")


def _is_gao2018(folder: Path) -> bool:
    return (
        any(folder.glob("rgbimage*")) and any(folder.glob("depthimage*")) and (folder / "Force_ori").is_dir()
    )


def load_recordings(data: Mapping[str, Any]) -> list[Recording]:
    """Recordings named by the ``data`` config (``root`` null → generated synthetic benchmark).

    ``root`` may be one recording folder or a folder whose sub-folders are recordings.
    """
    fmt = data.get("format", "auto")
    if fmt not in FORMATS:
        raise ValueError(f"data.format: unknown format '{fmt}'; valid: {', '.join(FORMATS)}")
    root = data.get("root")
    if root is None or fmt == "synthetic":
        from forcevision.synth.standin import generate_standin

        syn = dict(data.get("synthetic") or {})
        return generate_standin(**syn)
    folder = Path(str(root)).expanduser()
    if not folder.is_dir():
        raise FileNotFoundError(f"data.root: '{folder}' is not a folder")
    from forcevision.data.formats.gao2018 import read_gao2018

    if _is_gao2018(folder):
        return [read_gao2018(folder)]
    subs = sorted(p for p in folder.iterdir() if p.is_dir() and _is_gao2018(p))
    if not subs:
        raise ValueError(
            f"data.root: '{folder}' holds no recording in a known layout (format={fmt}); expected "
            "rgbimage*/, depthimage*/ and Force_ori/ (gao2018) in it or in its sub-folders"
        )
    return [read_gao2018(p) for p in subs]
