"""Compositions that cannot work whatever the keys, found before any data is generated, read or encoded.

:func:`check_composition` (the first thing the pipeline's assemble does) checks the keys
(:func:`forcevision.config.keys.check_keys`), the interval settings, then an encoder over recordings
without its modality (depth, robot state) and a head's window longer than a recording or than its split
block. Recordings are described from their config, stores from their meta.json.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from forcevision.config.errors import CompositionError
from forcevision.config.keys import check_keys, parameters
from forcevision.data.numerics import SOURCES

__all__ = [
    "CALIBRATE_ON",
    "DEFAULT_FOLDS",
    "BEST_FOR_DATA",
    "RecordingSummary",
    "best_composition",
    "check_composition",
    "check_intervals",
    "interval_settings",
    "no_calib_split",
    "recording_summaries",
]

# -- interval settings ------------------------------------------------------------------------------
#: values of ``intervals.calibrate_on``: the calib split held out of val (data.split.calibration), the val
#: split itself (which also picked the checkpoint), or either of those pooled with out-of-fold residuals
CALIBRATE_ON = ("calib", "val", "crossfit")
DEFAULT_FOLDS = 5


def interval_settings(intervals: Mapping[str, Any]) -> tuple[str, int]:
    """``intervals.calibrate_on`` (calib | val | crossfit) and ``intervals.folds`` (an integer >= 2), checked."""
    how = str(intervals.get("calibrate_on") or "val")
    if how not in CALIBRATE_ON:
        raise CompositionError(f"intervals.calibrate_on: unknown '{how}'; valid: {', '.join(CALIBRATE_ON)}")
    folds = intervals.get("folds", DEFAULT_FOLDS)
    folds = DEFAULT_FOLDS if folds is None else folds
    if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)) or folds < 2:
        raise CompositionError(
            f"intervals.folds must be an integer >= 2 (blocks per recording), got {folds!r}"
        )
    return how, int(folds)


def no_calib_split() -> CompositionError:
    """The error for ``intervals.calibrate_on=calib`` without frames held out of val."""
    return CompositionError(
        "intervals.calibrate_on=calib: data.split.calibration is 0, so no calib split is held out of val; "
        "set data.split.calibration (e.g. 0.5) or intervals.calibrate_on=val"
    )


def check_intervals(cfg: Mapping[str, Any]) -> tuple[str, int]:
    """:func:`interval_settings` of ``cfg.intervals``; for calib a data.split.calibration that holds frames out, and
    for crossfit a staged run without fine-tuned encoders (before any training: a config error, not a
    failure after the main model is trained)."""
    intervals = dict(cfg.get("intervals") or {})
    how, k = interval_settings(intervals)
    split = (cfg.get("data") or {}).get("split")
    asked = how == "calib" and intervals.get("coverage") is not None
    if asked and isinstance(split, Mapping) and not split.get("calibration"):
        raise no_calib_split()
    if how == "crossfit" and cfg.get("train_mode") != "staged":
        raise CompositionError(
            "intervals.calibrate_on=crossfit: needs train_mode=staged (the folds train heads on the cached "
            f"features), got train_mode={cfg.get('train_mode')}; use intervals.calibrate_on=val"
        )
    if how == "crossfit" and list((cfg.get("finetune") or {}).get("slots") or []):
        raise CompositionError(
            "intervals.calibrate_on=crossfit: finetune.slots fine-tunes the encoders on every training "
            "label, so the cached features already saw the held-out blocks; leave finetune.slots empty or "
            "use intervals.calibrate_on=val"
        )
    return how, k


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
    #: the recording carries a hand-eye calibration (``meta.camera_from_specimen``)
    calibrated: bool = False
    #: the names of its robot state's columns (``meta.state_fields``), where known
    state_fields: tuple[str, ...] | None = None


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
    meta = doc.get("meta") or {}
    calibrated = isinstance(meta.get("camera_from_specimen"), Mapping)
    fields = meta.get("state_fields")
    return RecordingSummary(
        str(doc["name"]),
        n,
        frozenset(has),
        f"data.root={folder}",
        calibrated=calibrated,
        state_fields=tuple(str(f) for f in fields) if isinstance(fields, list) else None,
    )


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
        from forcevision.synth.generate import generate_recordings, synthetic_state_fields

        defaults = {k: p.default for k, p in inspect.signature(generate_recordings).parameters.items()}
        options = {**defaults, **syn}
        if not all(k in options for k in ("frames", "n_recordings", "preset", "seed")):
            return None
        n, count = int(options["frames"]), int(options["n_recordings"]) + int(options.get("held_out") or 0)
        preset, seed = options["preset"], options["seed"]
        has = frozenset({"rgb", "depth", "state"})
        fields = synthetic_state_fields(int(options.get("n_tools") or 1))
        return [
            RecordingSummary(
                f"synth-{preset}-{seed}-{i}", n, has, "data.synthetic", calibrated=True, state_fields=fields
            )
            for i in range(count)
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
    params = parameters(entry.obj) or []
    if "input" in params and slot_cfg.get("input") is not None:
        key = str(slot_cfg["input"])
    elif "input" in params:
        default = inspect.signature(entry.obj).parameters["input"].default
        key = str(default) if isinstance(default, str) else key
    return key if isinstance(key, str) else None


#: the best measured composition for what recordings hold (docs/results.md; the README's "which experiment
#: fits your data"), most demanding first: (modalities needed, calibration needed, the overrides)
BEST_FOR_DATA: tuple[tuple[frozenset[str], bool, str], ...] = (
    (frozenset({"rgb", "depth", "state"}), True, "experiment=contact_tcn_ensemble_liver"),
    (
        frozenset({"rgb", "depth"}),
        False,
        "experiment=change_dh_tcn_lite_liver model=change_dh_attention_tcn_lite",
    ),
    (frozenset({"rgb"}), False, "experiment=change_tcn_lite_liver"),
)


def best_composition(recordings: Sequence[RecordingSummary]) -> str:
    """The overrides of the best composition that every one of ``recordings`` can feed."""
    have = frozenset.intersection(*(r.modalities for r in recordings)) if recordings else frozenset()
    calibrated = all(r.calibrated for r in recordings)
    for needs, needs_calibration, overrides in BEST_FOR_DATA:
        if needs <= have and (calibrated or not needs_calibration):
            return overrides
    return BEST_FOR_DATA[-1][2]


def _check_state_fields(slot: str, enc: Mapping[str, Any], recordings: Sequence[RecordingSummary]) -> None:
    """A state encoder's columns exist in every recording's state and hold the fields it ``names``."""
    columns = [int(c) for c in enc.get("fields") or ()]
    names = [str(n) for n in enc.get("names") or ()]
    for rec in recordings:
        if rec.state_fields is None or not columns:
            continue
        held = [rec.state_fields[c] if c < len(rec.state_fields) else "(none)" for c in columns]
        if (names and held != names) or "(none)" in held:
            wants = f" as {', '.join(names)}" if names else ""
            raise CompositionError(
                f"model.encoders.{slot}.fields: the state encoder reads columns {columns}{wants}, but "
                f"recording '{rec.name}' ({rec.source}) holds {', '.join(held)} there (its state: "
                f"{', '.join(rec.state_fields)}). Choose fields= among its columns, or log what the model "
                "reads (a shaft axis ax/ay/az needs the tool's orientation: ingest a quaternion or rotation "
                f"with kinematics.csv=…). The best composition for what the data holds is "
                f"{best_composition(recordings)}"
            )


def _check_modalities(model: Mapping[str, Any], recordings: Sequence[RecordingSummary]) -> None:
    for slot, enc in (model.get("encoders") or {}).items():
        key = _encoder_modality(enc)
        if key == "state":
            _check_state_fields(slot, enc, recordings)
        for need in SOURCES.get(key or "", ()):
            lacking = [r for r in recordings if need not in r.modalities]
            if not lacking:
                continue
            rec = lacking[0]
            also = f" ({len(lacking)} of {len(recordings)} recordings lack it)" if len(lacking) > 1 else ""
            raise CompositionError(
                f"model.encoders.{slot}: the '{enc.get('name')}' encoder reads {key} (computed from "
                f"{WHAT[need]}), but recording '{rec.name}' ({rec.source}) has no {WHAT[need]}{also}; it has "
                f"{', '.join(sorted(WHAT[m] for m in rec.modalities))}. The best composition for what the "
                f"data holds is {best_composition(recordings)} (or drop the slot with "
                f"~model.encoders.{slot}, or give data with {WHAT[need]})"
            )
        if key == "indentation" and not all(r.calibrated for r in recordings):
            rec = next(r for r in recordings if not r.calibrated)
            raise CompositionError(
                f"model.encoders.{slot}: the '{enc.get('name')}' encoder maps the tool tips into the camera "
                f"with the hand-eye calibration, but recording '{rec.name}' ({rec.source}) has none "
                "(meta.camera_from_specimen; ingest … calibration=<file>). The best composition for what the "
                f"data holds is {best_composition(recordings)}"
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
    check_intervals(cfg)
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
