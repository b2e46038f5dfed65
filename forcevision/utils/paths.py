"""Where forcevision's own files live: the Hydra config tree (from a clone or an installed wheel)."""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parents[1]  # the forcevision package


def config_dir() -> Path:
    """Absolute path of the Hydra config tree.

    An installed wheel carries it as ``forcevision/conf``; a clone or editable install keeps it at the
    repository's top-level ``conf/``. An absolute path keeps Hydra working from any entry point
    (``python -m forcevision``, console scripts, tests), unlike a relative ``config_path``.
    """
    for candidate in (_PACKAGE_DIR / "conf", _PACKAGE_DIR.parent / "conf"):
        if (candidate / "train.yaml").is_file():
            return candidate
    raise FileNotFoundError(
        f"forcevision's config tree (train.yaml) is neither in {_PACKAGE_DIR / 'conf'} nor in "
        f"{_PACKAGE_DIR.parent / 'conf'}; reinstall the package"
    )
