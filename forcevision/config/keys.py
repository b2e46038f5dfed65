"""Strict configs: unknown keys and impossible compositions fail early, naming what to change.

- :func:`check_overrides` runs before Hydra composes (``config.prepare_composition``): a command-line key
  that the composed config lacks fails with its full dotted key and the closest valid keys at its level
  (Hydra itself only says "not in struct").
- :func:`check_keys` checks a composed config: every key must exist in the *schema*, the config composed
  from the same group options without the ``_global_`` overlays (experiment, debug, protocol), so a typo in
  an experiment YAML (which would silently add a key) fails. Component nodes (``model.encoders.<slot>``,
  ``model.fusion``, ``model.temporal``) are checked against the registered component's constructor,
  ``_target_`` nodes against their class's signature, ``data.synthetic`` against the generator's.
- :func:`check_composition` (the first thing ``pipeline.assemble`` does) adds what cannot work whatever
  the keys: an encoder over recordings without its modality (depth, robot state), a head's window longer
  than a recording or than its split block. Recordings are described from their config, stores from
  their meta.json: nothing is generated, read or encoded.
"""

from __future__ import annotations

import contextlib
import difflib
import inspect
import io
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from forcevision.data.numerics import SOURCES
from forcevision.registry import UnknownComponentError

__all__ = [
    "OPTIONAL_KEYS",
    "OVERLAY_GROUPS",
    "CompositionError",
    "ConfigKeyError",
    "RecordingSummary",
    "UnknownComponentNameError",
    "check_composition",
    "check_keys",
    "check_overrides",
    "recording_summaries",
    "unknown_key_message",
]

#: config groups whose options are ``_global_`` diffs over the others (not part of the key schema)
OVERLAY_GROUPS = ("experiment", "debug", "protocol", "hparams_search")
#: keys read when present that no group option's YAML writes (each documented where it is read)
OPTIONAL_KEYS: dict[str, tuple[str, ...]] = {
    "data": ("margin", "mmap"),  # data.margin: lit/datamodule.py; data.mmap: data/loading.py
    "optim": ("momentum",),  # optim.name=sgd: lit/module.py
}
#: nodes whose keys are free names (encoder slots); their children are checked one by one
FREE_KEYED = ("model.encoders",)
#: nodes of instantiable children (``_target_``): a child that is neither in the schema nor instantiable
#: (a mistyped callback name) would be silently skipped, so it is an unknown key
INSTANTIABLE = ("callbacks", "logger")
#: plain callables whose keyword arguments a config node is (checked like a component's)
SIGNATURES: dict[str, str] = {"data.synthetic": "forcevision.synth.generate:generate_recordings"}
#: Hydra's own keys of an instantiable node
HYDRA_NODE_KEYS = ("_target_", "_partial_", "_recursive_", "_convert_", "_args_")
#: ``_target_`` prefixes whose class is imported to read its signature (as safety.py allows them)
INSPECTED_TARGETS = ("lightning.", "forcevision.")


class ConfigKeyError(ValueError):
    """A config (YAML or command line) names a key that nothing reads; the message has the full key and
    the closest valid ones."""


class UnknownComponentNameError(ConfigKeyError, UnknownComponentError):
    """A component config names no registered component (a ConfigKeyError and an UnknownComponentError)."""


class CompositionError(ValueError):
    """A composition that cannot work (say, a depth encoder over data without depth); the message says
    what to change."""


def _join(parent: str, key: str) -> str:
    return f"{parent}.{key}" if parent else key


def unknown_key_message(
    parent: str,
    key: str,
    valid: Sequence[str],
    note: str = "",
    listed: Sequence[str] | None = None,
    elsewhere: Sequence[str] = (),
) -> str:
    """``<parent>.<key>: unknown key; did you mean <parent>.<close>?``, then the valid keys at that level
    (``listed`` when given: a shorter list than all ``valid`` ones). Without a close key at that level,
    the full keys of ``elsewhere`` (every key of the config) whose last part is close are suggested, so
    ``tolerance`` finds ``sync.tolerance_ms``."""
    valid = sorted({str(v) for v in valid})
    close = [_join(parent, c) for c in difflib.get_close_matches(str(key), valid, n=3, cutoff=0.6)]
    if not close and elsewhere:
        by_leaf: dict[str, list[str]] = {}
        for full in elsewhere:
            by_leaf.setdefault(str(full).rpartition(".")[2], []).append(str(full))
        leaves = difflib.get_close_matches(str(key), list(by_leaf), n=3, cutoff=0.6)
        close = [full for leaf in leaves for full in by_leaf[leaf]][:3]
    msg = f"{_join(parent, key)}: unknown key{note}"
    if close:
        msg += f"; did you mean {' or '.join(close)}?"
    where = parent or "the top level"
    shown = valid if listed is None else list(dict.fromkeys(str(v) for v in listed))
    return msg + f" (valid keys at {where}: {', '.join(shown) or '(none)'})"


# -- what keys a node may have ------------------------------------------------------------------------
def _registry_of(path: str) -> Any:
    """The registry whose component config lives at ``path``, or None."""
    from forcevision.registry import ENCODERS, FUSIONS, TEMPORAL_HEADS

    parts = path.split(".")
    if path == "model.fusion":
        return FUSIONS
    if path == "model.temporal":
        return TEMPORAL_HEADS
    if len(parts) == 3 and parts[:2] == ["model", "encoders"]:
        return ENCODERS
    return None


def _parameters(obj: Callable[..., Any], skip: Sequence[str] = ()) -> list[str] | None:
    """Keyword parameters of a callable, or None when it takes ``**kwargs`` (anything goes)."""
    try:
        params = inspect.signature(obj).parameters
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return None
    return [k for k, p in params.items() if k not in skip and k != "self" and p.kind is not p.VAR_POSITIONAL]


def _target_parameters(target: Any) -> list[str] | None:
    """Constructor parameters of an allowed ``_target_`` class (None: not inspected, anything goes)."""
    name = str(target)
    if not name.startswith(INSPECTED_TARGETS):
        return None
    from hydra.utils import get_object

    try:
        obj = get_object(name)
    except Exception:  # an unimportable target is reported where it is instantiated
        return None
    return _parameters(obj)


def _signature_parameters(path: str) -> list[str] | None:
    import importlib

    module, _, name = SIGNATURES[path].partition(":")
    return _parameters(getattr(importlib.import_module(module), name), skip=("progress",))


@dataclass(frozen=True)
class Allowed:
    """The keys a config node may have: all of them, the ones a message lists, and where they come from."""

    keys: tuple[str, ...]
    listed: tuple[str, ...] | None = None
    note: str = ""
    registry: Any = None  # a component node's registry (its validate() runs after the key check)


def allowed_keys(path: str, node: Mapping[str, Any], schema: Any) -> Allowed | None:
    """The keys a config node at ``path`` may have (None: not checked).

    ``schema`` is the same node of the schema config (None where it has none).
    """
    if path == "hydra" or path.startswith("hydra.") or path in FREE_KEYED:
        return None
    schema_keys = tuple(str(k) for k in schema) if isinstance(schema, Mapping) else ()
    registry = _registry_of(path)
    if registry is not None:
        if "name" not in node:
            return None
        try:
            entry = registry.get(str(node["name"]), config_key=f"{path}.name")
        except UnknownComponentError as exc:
            raise UnknownComponentNameError(str(exc)) from None
        params = _parameters(entry.obj, skip=tuple(registry.injected))
        if params is None:
            return None
        return Allowed(("name", *params), note=f" for {registry.kind} '{entry.name}'", registry=registry)
    if "_target_" in node:
        params = _target_parameters(node["_target_"])
        if params is None:
            return None
        listed = (*schema_keys, f"any argument of {node['_target_']}")
        return Allowed((*params, *HYDRA_NODE_KEYS, *schema_keys), listed)
    if path in INSTANTIABLE:
        own = (str(k) for k, v in node.items() if v is None or (isinstance(v, Mapping) and "_target_" in v))
        return Allowed((*schema_keys, *own), listed=(*schema_keys, "or any node with a _target_"))
    if path in SIGNATURES:
        params = _signature_parameters(path)
        return None if params is None else Allowed((*params, *schema_keys))
    if not isinstance(schema, Mapping):
        return None
    return Allowed((*schema_keys, *OPTIONAL_KEYS.get(path, ()), *(("hydra",) if not path else ())))


def _check_node(path: str, node: Mapping[str, Any], schema: Any, groups: Sequence[str] = ()) -> None:
    """Raise ConfigKeyError for the first key of ``node`` (at ``path``) that it may not have."""
    allowed = allowed_keys(path, node, schema)
    if allowed is None:
        return
    injected = allowed.registry.injected if allowed.registry is not None else frozenset()
    for key in node:
        if str(key) not in allowed.keys and str(key) not in injected:
            if not path and str(key) in groups:  # a group's options landed under its name
                raise ConfigKeyError(
                    f"{key}: the {key} file's keys sit under a '{key}:' node; an {key} file that sets keys "
                    f"across the config needs '# @package _global_' as its first line (see conf/{key}/)"
                )
            valid = [*allowed.keys, *groups] if not path else allowed.keys
            listed = allowed.listed
            if listed is None and not path:
                listed = [k for k in allowed.keys if k != "hydra"]
            raise ConfigKeyError(unknown_key_message(path, str(key), valid, allowed.note, listed))
    if allowed.registry is not None:  # derived (injected) keys and required ones, as the registry says
        from forcevision.registry import ComponentConfigError

        try:
            allowed.registry.validate(node, config_key=path)
        except ComponentConfigError as exc:
            raise ConfigKeyError(str(exc)) from None


def _leaf(path: str) -> bool:
    """Nodes whose children are values (component kwargs, call arguments), not further config nodes."""
    return _registry_of(path) is not None or path in SIGNATURES


def _walk(node: Any, schema: Any, path: str, groups: Sequence[str]) -> None:
    if not isinstance(node, Mapping):
        return
    _check_node(path, node, schema, groups)
    if _leaf(path) or "_target_" in node:
        return
    for key, value in node.items():
        sub = schema.get(key) if isinstance(schema, Mapping) else None
        _walk(value, sub, _join(path, str(key)), groups)


def check_keys(cfg: Any, schema: Mapping[str, Any] | None = None) -> None:
    """Raise ConfigKeyError for the first key of ``cfg`` that its schema (see the module) does not have.

    ``schema`` None: composed from the group choices in ``cfg.hydra`` or the running Hydra job's (without
    either, only component, ``_target_`` and ``data.synthetic`` nodes are checked).
    """
    plain = OmegaConf.to_container(cfg, resolve=False) if OmegaConf.is_config(cfg) else dict(cfg)
    groups: list[str] = []
    if schema is None:
        found = _job_schema(plain.get("hydra"))
        if found is not None:
            schema, groups = found
    if schema is None:  # no schema: check only what constructors and signatures define
        _walk_components(plain, "")
        return
    _walk(plain, schema, "", groups)


def _walk_components(node: Any, path: str) -> None:
    if not isinstance(node, Mapping) or path.startswith("hydra"):
        return
    if _leaf(path) or "_target_" in node:
        _check_node(path, node, None)
        return
    for key, value in node.items():
        _walk_components(value, _join(path, str(key)))


# -- the schema: the same group options without the overlays -------------------------------------------------
@contextlib.contextmanager
def _hydra_context() -> Any:
    """A Hydra context for ``compose``: the running one, or one initialised on the package's conf/."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from forcevision.utils.paths import config_dir

    if GlobalHydra.instance().is_initialized():
        yield
        return
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        yield


def _compose(config_name: str, overrides: Sequence[str], hydra_config: bool = False) -> DictConfig:
    from hydra import compose

    with _hydra_context():
        return compose(config_name=config_name, overrides=list(overrides), return_hydra_config=hydra_config)


def _group_names(choices: Mapping[str, Any]) -> list[str]:
    """Top-level config group names (chosen or not), for suggestions: ``experimnt=…`` → experiment."""
    return sorted(str(g) for g in choices if "/" not in str(g) and "@" not in str(g) and str(g) != "hydra")


def _top_groups(choices: Mapping[str, Any]) -> dict[str, str]:
    """Top-level config groups and their options, overlays and Hydra's own left out."""
    return {
        str(g): str(c)
        for g, c in choices.items()
        if c is not None and "/" not in str(g) and "@" not in str(g) and not str(g).startswith("hydra")
    }


@lru_cache(maxsize=32)
def _schema(config_name: str, choices: tuple[tuple[str, str], ...]) -> dict[str, Any]:
    overrides = [f"{g}={c}" for g, c in choices if g not in OVERLAY_GROUPS]
    return OmegaConf.to_container(_compose(config_name, overrides), resolve=False)


def _job_schema(hydra: Any = None) -> tuple[dict[str, Any], list[str]] | None:
    """The schema of a config and its group names, from its ``hydra`` node or the running Hydra job's; None
    without either."""
    from hydra.core.hydra_config import HydraConfig

    if isinstance(hydra, Mapping) and (hydra.get("runtime") or {}).get("choices") is not None:
        choices, name = hydra["runtime"]["choices"], (hydra.get("job") or {}).get("config_name")
    elif HydraConfig.initialized():
        hc = HydraConfig.get()
        choices = OmegaConf.to_container(hc.runtime.choices, resolve=False)
        name = hc.job.config_name
    else:
        return None
    if not name:
        return None
    groups = _top_groups(choices)
    try:
        schema = _schema(str(name), tuple(sorted(groups.items())))
    except Exception as exc:  # the schema itself does not compose: keys are checked by their consumers
        import logging

        logging.getLogger(__name__).warning("strict config keys not checked: %s", exc)
        return None
    return schema, _group_names(choices)


# -- the command line ------------------------------------------------------------------------------------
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
        _compose(name, overrides)
        return
    except Exception as exc:
        full_key = _missing_key(exc)
    if not full_key:
        return
    parent, _, leaf = full_key.rpartition(".")
    culprit = next((o for o in overrides if f"{_override_key(o)}.".startswith(f"{full_key}.")), None)
    rest = [o for o in overrides if o != culprit]
    try:
        base = _compose(name, rest, hydra_config=True)
    except Exception:
        return
    node = OmegaConf.select(base, parent) if parent else base
    plain = OmegaConf.to_container(node, resolve=False) if OmegaConf.is_config(node) else None
    if not isinstance(plain, Mapping):
        return
    present = [str(k) for k in plain if str(k) != "hydra"]
    groups = _group_names(OmegaConf.to_container(base.hydra.runtime.choices, resolve=False))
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
            full = _join(prefix, str(k))
            keys.append(full)
            keys.extend(_full_keys(v, full))
    return keys


# -- impossible compositions ---------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordingSummary:
    """What a recording offers, known before it is loaded: its name, frame count and modalities."""

    name: str
    frames: int
    modalities: frozenset[str]
    source: str  # the config key that names it, for messages
    #: ``frames`` is an upper bound (gao2018: frames that fail to load or sync are dropped)
    approximate: bool = False


WHAT = {"rgb": "RGB frames", "depth": "depth frames", "state": "robot state"}


def _store_summary(folder: Path) -> RecordingSummary | None:
    from forcevision.data.store import StoreError, read_meta

    try:
        doc = read_meta(folder)
    except StoreError:
        return None  # the loader names the broken file
    arrays = doc.get("arrays") or {}
    has = {"rgb"}
    depth = (arrays.get("depth") or {}).get("shape")
    if depth is None or (len(depth) == 3 and depth[1] * depth[2] > 0):
        has.add("depth")
    if "state" in arrays or (folder / "state.npy").is_file():
        has.add("state")
    n = doc.get("n_frames")
    if isinstance(n, bool) or not isinstance(n, int):
        return None  # the loader names the inconsistency
    return RecordingSummary(str(doc["name"]), n, frozenset(has), f"data.root={folder}")


def _gao2018_summary(folder: Path) -> RecordingSummary | None:
    rgb = sorted(folder.glob("rgbimage*"))
    if not rgb:
        return None
    n = sum(1 for _ in rgb[0].glob("data*"))
    name = rgb[0].name[len("rgbimage") :] or folder.name  # as read_gao2018 names it
    return RecordingSummary(name, n, frozenset({"rgb", "depth"}), f"data.root={folder}", approximate=True)


def recording_summaries(data: Mapping[str, Any]) -> list[RecordingSummary] | None:
    """The recordings ``data`` names, described without loading them (None when that is not known).

    Mirrors data/loading.py: ``root`` null → the synthetic benchmark (RGB, depth, robot state, ``frames``
    each); a store (from its meta.json) or a gao2018 folder (RGB and depth, no robot state), or a folder of
    them.
    """
    from forcevision.data.loading import FORMATS
    from forcevision.data.store import is_store

    fmt = data.get("format", "auto")
    if fmt not in FORMATS:
        return None
    root = data.get("root")
    if root is None or fmt == "synthetic":
        syn = dict(data.get("synthetic") or {})
        from forcevision.synth.generate import generate_recordings

        defaults = {k: p.default for k, p in inspect.signature(generate_recordings).parameters.items()}
        options = {**defaults, **syn}
        if not all(k in options for k in ("frames", "n_recordings", "preset", "seed")):
            return None
        n, count = int(options["frames"]), int(options["n_recordings"])
        preset, seed = options["preset"], options["seed"]
        has = frozenset({"rgb", "depth", "state"})
        return [
            RecordingSummary(f"synth-{preset}-{seed}-{i}", n, has, "data.synthetic") for i in range(count)
        ]
    folder = Path(str(root)).expanduser()
    if not folder.is_dir():
        return None
    kinds = ("store", "gao2018") if fmt == "auto" else (fmt,)

    def summary(p: Path) -> RecordingSummary | None:
        if "store" in kinds and is_store(p):
            return _store_summary(p)
        if "gao2018" in kinds and any(p.glob("rgbimage*")) and (p / "Force_ori").is_dir():
            return _gao2018_summary(p)
        return None

    own = summary(folder)
    if own is not None:
        return [own]
    found = [summary(p) for p in sorted(folder.iterdir()) if p.is_dir() and not p.name.startswith(".")]
    found = [s for s in found if s is not None]
    return found or None


def _encoder_modality(slot_cfg: Mapping[str, Any]) -> str | None:
    """The modality an encoder config reads, from its class (or its ``input`` option where it takes one)."""
    from forcevision.registry import ENCODERS

    entry = ENCODERS.get(str(slot_cfg.get("name")))
    key = getattr(entry.obj, "input_key", None)
    params = _parameters(entry.obj) or []
    if "input" in params and slot_cfg.get("input") is not None:
        key = str(slot_cfg["input"])
    elif "input" in params:
        default = inspect.signature(entry.obj).parameters["input"].default
        key = str(default) if isinstance(default, str) else key
    return key if isinstance(key, str) else None


#: a composition that works without each kind of recording data, for messages
WITHOUT = {"depth": "model=rgb_tcn", "state": "model=rpctcn", "rgb": "model=pc_tcn"}


def _check_modalities(model: Mapping[str, Any], recordings: Sequence[RecordingSummary]) -> None:
    for slot, enc in (model.get("encoders") or {}).items():
        key = _encoder_modality(enc)
        for need in SOURCES.get(key or "", ()):
            lacking = [r for r in recordings if need not in r.modalities]
            if not lacking:
                continue
            rec = lacking[0]
            also = f" ({len(lacking)} of {len(recordings)} recordings lack it)" if len(lacking) > 1 else ""
            raise CompositionError(
                f"model.encoders.{slot}: the '{enc.get('name')}' encoder reads {key} (computed from "
                f"{WHAT[need]}), but recording '{rec.name}' ({rec.source}) has no {WHAT[need]}{also}; it has "
                f"{', '.join(sorted(WHAT[m] for m in rec.modalities))}. Choose a model without {key} input "
                f"(e.g. {WITHOUT[need]}, or drop the slot with ~model.encoders.{slot}), or data with "
                f"{WHAT[need]}"
            )


def _head_window(temporal: Mapping[str, Any]) -> tuple[int, int]:
    """(lookbehind, lookahead) of the head a ``model.temporal`` config builds (a small throwaway one)."""
    import torch

    from forcevision.registry import TEMPORAL_HEADS

    try:  # parameters on the meta device: no memory, whatever the window
        with torch.device("meta"):
            head = TEMPORAL_HEADS.build(dict(temporal), config_key="model.temporal", in_dim=8)
    except (RuntimeError, NotImplementedError, TypeError):  # a head that computes on tensors as it builds
        head = TEMPORAL_HEADS.build(dict(temporal), config_key="model.temporal", in_dim=8)
    return int(head.lookbehind), int(head.lookahead)


def _check_window(
    data: Mapping[str, Any], temporal: Mapping[str, Any], recordings: Sequence[RecordingSummary]
) -> None:
    """Every recording has targets for the head's window, and (blocked, random) enough for each split."""
    from forcevision.data.splits import BLOCKED_FRACTIONS, RANDOM_FRACTIONS, blocked_split, random_split
    from forcevision.data.windows import WindowSpec

    lookbehind, lookahead = _head_window(temporal)
    spec = WindowSpec(lookbehind, lookahead)
    margin = data.get("margin") or 0
    if isinstance(margin, bool) or not isinstance(margin, int) or margin < 0:
        return  # the data module names a bad margin
    window = (
        f"the head's window is {spec.length} frames ({lookbehind} before the target, {lookahead} after"
        f"{f'; data.margin {margin}' if margin else ''})"
    )
    longer = " (data.synthetic.frames=…)" if recordings[0].source == "data.synthetic" else ""
    shorter = (
        "Use a shorter window (model.temporal.window=…, or model/temporal=single_frame) or longer "
        f"recordings{longer}"
    )
    split = data.get("split")
    split = dict(split) if isinstance(split, Mapping) else {}
    method = split.get("method") or "blocked"
    empty = [r for r in recordings if not len(spec.targets(r.frames, margin))]
    held_out = method not in ("blocked", "random") or data.get("split") == "all"
    if empty and (not held_out or len(empty) == len(recordings)):
        rec = min(empty, key=lambda r: r.frames)
        which = "every recording" if len(empty) == len(recordings) else f"recording '{rec.name}'"
        raise CompositionError(
            f"model.temporal: {window}, longer than {which} ('{rec.name}', {rec.source}, has "
            f"{'at most ' if rec.approximate else ''}{rec.frames} frames): no frame can be a target. {shorter}"
        )
    if held_out:
        return
    gap = split.get("gap")
    g = max(spec.length - 1, 2 * margin) if gap is None else int(gap)
    fractions = split.get("fractions") or (BLOCKED_FRACTIONS if method == "blocked" else RANDOM_FRACTIONS)
    for rec in recordings:
        if rec.approximate:  # an upper bound: only "no target at all" is certain
            continue
        targets = spec.targets(rec.frames, margin)
        try:
            if method == "blocked":
                blocked_split(targets, fractions, gap=g, name=rec.name)
            else:
                random_split(targets, fractions, seed=0, name=rec.name)
        except ValueError as exc:
            raise CompositionError(
                f"model.temporal: {window}, so recording '{rec.name}' ({rec.source}, {rec.frames} frames) has "
                f"{len(targets)} targets, too few for data.split.method={method}"
                f"{f' (gap {g} between blocks)' if method == 'blocked' else ''}: {exc}. {shorter}"
                f"{', a smaller data.split.gap' if method == 'blocked' else ''}, or other data.split.fractions"
            ) from None


def _plain(node: Any) -> dict[str, Any]:
    if OmegaConf.is_config(node):
        return OmegaConf.to_container(node, resolve=True)
    return dict(node or {})


def check_composition(cfg: Any) -> None:
    """Fail before any data is generated, read or encoded: unknown keys (:func:`check_keys`), encoders
    over recordings without their modality, windows longer than a recording or its split block."""
    check_keys(cfg)
    from forcevision.runner.crossfit import check_config  # intervals.calibrate_on, intervals.folds

    check_config(cfg)
    data, model = _plain(cfg.get("data")), _plain(cfg.get("model"))
    if model.get("target", "z") == "xyz" and cfg.get("train_mode") == "end_to_end":
        raise ValueError(
            "model.target=xyz needs train_mode=staged (end_to_end clips give the z force only); set "
            "train_mode=staged or model.target=z"
        )
    if int(model.get("members", 1) or 1) > 1 and cfg.get("train_mode") == "end_to_end":
        raise ValueError(
            f"model.members={model['members']} needs train_mode=staged (each member's own loss is computed on "
            "window batches); set train_mode=staged or model.members=1"
        )
    from forcevision.lit.bootstrap import check_member_bootstrap

    check_member_bootstrap(cfg.get("member_bootstrap"), int(model.get("members", 1) or 1))
    recordings = recording_summaries(data)
    if not recordings or not model.get("encoders") or not model.get("temporal"):
        return
    _check_modalities(model, recordings)
    _check_window(data, model["temporal"], recordings)
