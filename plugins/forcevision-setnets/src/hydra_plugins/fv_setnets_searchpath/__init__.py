"""Hydra search-path plugin: adds forcevision-setnets' configs (``pkg://fv_setnets.conf``) to forcevision's.

Hydra imports every module under the ``hydra_plugins`` namespace package of the environment and calls
each SearchPathPlugin when it builds a config search path, for *every* Hydra app. This one therefore adds
its configs only when the app's primary config tree is forcevision's, and not when forcevision's plugin
autoload is off (``FORCEVISION_DISABLE_PLUGIN_AUTOLOAD=1``: no entry point registers the components then).
It is appended after forcevision's own tree, so a built-in option of the same name always wins.
"""

from __future__ import annotations

from pathlib import Path

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin

#: the search-path entry of the plugin's configs (the package ``fv_setnets.conf``)
CONFIG_PATH = "pkg://fv_setnets.conf"
PROVIDER = "forcevision-setnets"


def is_forcevision_tree(path: str) -> bool:
    """Whether a search-path entry (``/dir`` or ``file:///dir``) is forcevision's config tree."""
    try:
        from forcevision.paths import config_dir
    except ImportError:  # forcevision is not installed: nothing to extend
        return False
    local = path.removeprefix("file://")
    return "://" not in local and Path(local).resolve() == config_dir()


def autoload_disabled() -> bool:
    """forcevision's plugin opt-out switch (``FORCEVISION_DISABLE_PLUGIN_AUTOLOAD``)."""
    from forcevision.discovery import autoload_disabled as disabled

    return disabled()


class SetnetsSearchPathPlugin(SearchPathPlugin):
    """Appends :data:`CONFIG_PATH` to the search path of forcevision's Hydra apps (autoload on)."""

    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        mains = [e.path or "" for e in search_path.get_path() if e.provider == "main"]
        if any(is_forcevision_tree(path) for path in mains) and not autoload_disabled():
            search_path.append(provider=PROVIDER, path=CONFIG_PATH)
