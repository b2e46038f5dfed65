"""Command-line keys checked before Hydra composes: a key the composed config lacks fails with its full
dotted key and the closest valid keys at its level (Hydra itself only says "not in struct").

:func:`check_overrides` runs in ``config.prepare_composition`` and in every app's ``run_app``.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Mapping, Sequence
from typing import Any

from omegaconf import OmegaConf

from forcevision.config.errors import ConfigKeyError
from forcevision.config.keys import allowed_keys, compose_config, group_names, join_key, unknown_key_message

__all__ = ["check_overrides"]


def _parse_argv(argv: Sequence[str]) -> tuple[str | None, list[str]] | None:
    """(``--config-name`` or None, overrides) of a Hydra command line; None when it is not checked."""
    from hydra._internal.utils import get_args_parser

    with contextlib.redirect_stderr(io.StringIO()):
        try:
            args, _ = get_args_parser().parse_known_args(list(argv))
        except SystemExit:
            return None
    if (
        args.help
        or args.hydra_help
        or args.info
        or args.shell_completion
        or args.config_dir
        or args.config_path
    ):
        return None
    return args.config_name, list(args.overrides or [])


def _checked_overrides(overrides: Sequence[str]) -> list[str]:
    """The overrides as one composition: sweeps at their first value, Hydra's own keys left out."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
    except HydraException:
        return []  # Hydra reports a malformed override itself
    out = []
    for override in parsed:
        if override.key_or_group.startswith("hydra"):
            continue
        if override.is_sweep_override():
            try:
                first = next(iter(override.sweep_string_iterator()))
            except (HydraException, StopIteration, ValueError):
                continue  # interval sweeps
            out.append(f"{override.get_key_element()}={first}")
        else:
            out.append(override.input_line)
    return out


def _missing_key(exc: BaseException) -> str | None:
    """The full key of the "not in struct" error behind a composition failure, if that is what it is."""
    from omegaconf.errors import ConfigAttributeError
    from omegaconf.errors import ConfigKeyError as OmegaKeyError

    seen = exc
    while seen is not None:
        if isinstance(seen, (ConfigAttributeError, OmegaKeyError)) and "not in struct" in str(seen):
            return str(getattr(seen, "full_key", "") or "") or None
        seen = seen.__cause__ or seen.__context__
    return None


def _override_key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~").split("@", 1)[0]


def check_overrides(config_name: str, argv: Sequence[str]) -> None:
    """Raise ConfigKeyError when a command-line key of ``argv`` does not exist in ``conf/<config_name>``.

    Composes the config once as Hydra will (sweeps at their first value); only Hydra's own "not in struct"
    failure becomes this error, with the full key and the closest keys at its level (component keys from
    the component's constructor; a valid one that the YAML does not set gets "+key=value" as the fix).
    Anything else is left for Hydra to report.
    """
    parsed = _parse_argv(argv)
    if parsed is None:
        return
    name, overrides = parsed
    name = name or config_name
    overrides = _checked_overrides(overrides)
    if not overrides:
        return
    try:
        compose_config(name, overrides)
        return
    except Exception as exc:
        full_key = _missing_key(exc)
    if not full_key:
        return
    parent, _, leaf = full_key.rpartition(".")
    culprit = next((o for o in overrides if f"{_override_key(o)}.".startswith(f"{full_key}.")), None)
    rest = [o for o in overrides if o != culprit]
    try:
        base = compose_config(name, rest, hydra_config=True)
    except Exception:
        return
    node = OmegaConf.select(base, parent) if parent else base
    plain = OmegaConf.to_container(node, resolve=False) if OmegaConf.is_config(node) else None
    if not isinstance(plain, Mapping):
        return
    present = [str(k) for k in plain if str(k) != "hydra"]
    groups = group_names(OmegaConf.to_container(base.hydra.runtime.choices, resolve=False))
    try:
        allowed = allowed_keys(parent, plain, plain)
    except Exception:  # e.g. an unknown component name: Hydra's own error follows
        allowed = None
    keys = list(allowed.keys) if allowed is not None else []
    note = allowed.note if allowed is not None else ""
    used = f" (in {culprit})" if culprit and _override_key(culprit) != full_key else ""
    if leaf in keys and leaf not in present:
        raise ConfigKeyError(
            f"{full_key}: not set by the chosen config{note}, so it cannot be overridden; add it with "
            f"+{culprit or full_key + '=…'}"
        )
    valid = [k for k in dict.fromkeys([*present, *keys, *(groups if not parent else [])]) if k != "hydra"]
    listed = None
    if allowed is not None and allowed.listed is not None:
        listed = [*present, *allowed.listed]
    everywhere = _full_keys(OmegaConf.to_container(base, resolve=False))
    raise ConfigKeyError(unknown_key_message(parent, leaf, valid, note + used, listed, everywhere))


def _full_keys(node: Any, prefix: str = "") -> list[str]:
    """Every dotted key of a plain config (``hydra`` left out)."""
    keys: list[str] = []
    if isinstance(node, Mapping):
        for k, v in node.items():
            if str(k) == "hydra":
                continue
            full = join_key(prefix, str(k))
            keys.append(full)
            keys.extend(_full_keys(v, full))
    return keys
