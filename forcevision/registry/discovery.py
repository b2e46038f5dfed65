"""Finds components: built-ins, entry points (group ``forcevision.plugins``), ``plugins/`` folders.

Discovery is idempotent (safe to call repeatedly, and it runs lazily on the first registry lookup,
so spawned worker processes discover too). ``FORCEVISION_DISABLE_PLUGIN_AUTOLOAD=1`` limits it to
built-ins and explicitly given folders. A plugin that fails to import is a warning; the failure is
remembered and quoted when a config asks for a name no registry has.
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback
import warnings
from collections.abc import Iterable
from importlib.metadata import entry_points
from pathlib import Path

ENTRY_POINT_GROUP = "forcevision.plugins"
DISABLE_ENV = "FORCEVISION_DISABLE_PLUGIN_AUTOLOAD"
PATH_ENV = "FORCEVISION_PLUGIN_PATH"
DEFAULT_PLUGIN_DIR = "plugins"

BUILTIN_MODULES = (
    "forcevision.models.encoders.vgg",
    "forcevision.models.encoders.resnet",
    "forcevision.models.encoders.timm_backbone",
    "forcevision.models.encoders.pointnet",
    "forcevision.models.encoders.depth_cnn",
    "forcevision.models.encoders.state",
    "forcevision.models.encoders.indentation",
    "forcevision.models.encoders.deformation_histogram",
    "forcevision.models.fusion.concat",
    "forcevision.models.fusion.attention",
    "forcevision.models.fusion.products",
    "forcevision.models.temporal.tcn",
    "forcevision.models.temporal.lstm",
    "forcevision.models.temporal.single_frame",
)

_loaded: dict[str, str] = {}  # plugin name -> origin
_failed: dict[str, str] = {}  # plugin name -> reason
_state = {"builtins": False, "autoload": False, "busy": False}


class PluginLoadError(RuntimeError):
    """Raised instead of a warning when ``strict=True``."""


def autoload_disabled() -> bool:
    """Whether the user switched plugin autoload off."""
    return os.environ.get(DISABLE_ENV, "").strip().lower() in {"1", "true", "yes", "on"}


def failed_plugins() -> dict[str, str]:
    """Plugins that failed to import, with the reason."""
    return dict(_failed)


def loaded_plugins() -> dict[str, str]:
    """Plugins imported so far (name → origin such as ``entry point of dist 1.0``)."""
    return dict(_loaded)


def _record_failure(name: str, exc: BaseException, strict: bool) -> None:
    reason = f"{type(exc).__name__}: {exc}"
    _failed[name] = reason
    if strict:
        raise PluginLoadError(f"plugin '{name}' failed to load: {reason}") from exc
    warnings.warn(
        f"forcevision: plugin '{name}' failed to load and is skipped ({reason}). "
        "Its components are unavailable until the error is fixed.\n"
        + "".join(traceback.format_exception_only(type(exc), exc)).strip(),
        RuntimeWarning,
        stacklevel=3,
    )


def load_builtins() -> None:
    """Import the built-in component modules (registering them)."""
    if _state["builtins"]:
        return
    for mod in BUILTIN_MODULES:
        importlib.import_module(mod)
    _state["builtins"] = True


def load_entry_points(strict: bool = False) -> None:
    """Import every module advertised in the ``forcevision.plugins`` entry-point group."""
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _loaded:
            continue
        dist = getattr(ep, "dist", None)
        origin = f"entry point of {dist.name} {dist.version}" if dist else "entry point"
        try:
            target = ep.load()
            if callable(target) and not isinstance(target, type):
                target()  # an entry point may name a register() function instead of a module
        except Exception as exc:  # noqa: BLE001 - any plugin error becomes a warning
            _record_failure(ep.name, exc, strict)
            continue
        _failed.pop(ep.name, None)
        _loaded[ep.name] = origin


def plugin_dirs_from_env() -> list[Path]:
    """Folders listed in ``FORCEVISION_PLUGIN_PATH``."""
    return [Path(p) for p in os.environ.get(PATH_ENV, "").split(os.pathsep) if p]


def _add_to_namespace(folder: Path) -> None:
    import forcevision.user_plugins as ns

    text = str(folder)
    if text not in ns.__path__:
        ns.__path__.append(text)
    env = [p for p in os.environ.get(PATH_ENV, "").split(os.pathsep) if p]
    if text not in env:
        os.environ[PATH_ENV] = os.pathsep.join([*env, text])  # inherited by spawned workers


def load_plugin_dir(folder: str | os.PathLike[str], strict: bool = False) -> list[str]:
    """Import each module (``*.py``) and package (folder with ``__init__.py``) in ``folder``.

    Folders without ``__init__.py`` (e.g. pip-installable example distributions) are ignored here;
    they register through their entry points once installed.
    """
    path = Path(folder).expanduser().resolve()
    if not path.is_dir():
        return []
    _add_to_namespace(path)
    names: list[str] = []
    for child in sorted(path.iterdir()):
        if child.name.startswith(("_", ".")):
            continue
        if child.suffix == ".py":
            names.append(child.stem)
        elif child.is_dir() and (child / "__init__.py").exists() and child.name.isidentifier():
            names.append(child.name)
    loaded = []
    for name in names:
        key = f"{path.name}/{name}"
        if key in _loaded:
            loaded.append(name)
            continue
        modname = f"forcevision.user_plugins.{name}"
        try:
            if modname in sys.modules:
                importlib.reload(sys.modules[modname])
            else:
                importlib.import_module(modname)
        except Exception as exc:  # noqa: BLE001
            _record_failure(key, exc, strict)
            continue
        _failed.pop(key, None)
        _loaded[key] = f"plugin folder {path}"
        loaded.append(name)
    return loaded


def discover(plugin_dirs: Iterable[str | os.PathLike[str]] | None = None, strict: bool = False) -> None:
    """Run discovery: built-ins always; entry points and plugin folders unless autoload is off.

    ``plugin_dirs`` (e.g. from the config key ``plugins.dirs``) are loaded even with autoload off,
    because the user named them explicitly.
    """
    if _state["busy"]:
        return
    _state["busy"] = True
    try:
        load_builtins()
        if not autoload_disabled():
            load_entry_points(strict=strict)
            for folder in [Path(DEFAULT_PLUGIN_DIR), *plugin_dirs_from_env()]:
                load_plugin_dir(folder, strict=strict)
            _state["autoload"] = True
        for folder in plugin_dirs or ():
            load_plugin_dir(folder, strict=strict)
    finally:
        _state["busy"] = False


def ensure_discovered() -> None:
    """Discover once per process (called lazily by every registry lookup)."""
    if _state["busy"]:
        return
    if not _state["builtins"] or (not _state["autoload"] and not autoload_disabled()):
        discover()


def reset_for_tests() -> None:
    """Forget what was loaded so a test can run discovery afresh."""
    _loaded.clear()
    _failed.clear()
    _state.update(builtins=False, autoload=False, busy=False)
