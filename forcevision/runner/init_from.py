"""Start a run from another run's weights (``init_from=<ckpt>``): pretrain on one dataset, fine-tune on another.

Sim-to-real: train a composition on the synthetic benchmark, then start the same composition on a lab's
recording from that checkpoint instead of from random weights. :func:`load_initial_weights` copies the
parts named in ``init_parts`` (``encoders``, ``fusion``, ``temporal``: the temporal head with its
uncertainty and axis heads and, for an ensemble, every member's fusion and head) from the checkpoint into
the run's estimator, before any feature is extracted, and freezes the parts named in ``init_freeze``.

Parts are matched by registry name, never by position: every encoder slot of the run must exist in the
checkpoint with the same component (``model.encoders.<slot>.name``), and the fusion and temporal head must
be the checkpoint's kind; tensor shapes must agree. A mismatch is an error naming the slot or key and both
sides, raised before anything trains. What the new data decides stays the new data's: the feature
standardisers and the target scaling are computed on the new training frames, as in any run.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from forcevision.models.estimator import ForceEstimator
from forcevision.models.weights import set_frozen
from forcevision.utils.safety import safe_load

__all__ = ["PARTS", "load_initial_weights"]

#: the parts a checkpoint can start, and the estimator state-dict keys each one covers (regular expressions)
PARTS: dict[str, tuple[str, ...]] = {
    "encoders": (r"encoders\.",),
    "fusion": (r"fusion\.", r"more_members\.\d+\.fusion\."),
    "temporal": (r"temporal\.", r"more_members\.\d+\.temporal\.", r"uncertainty_heads\.", r"axis_heads\."),
}
_PREFIX = "estimator."


def _checked_parts(values: Iterable[str], key: str) -> list[str]:
    out = [str(v) for v in values]
    unknown = [v for v in out if v not in PARTS]
    if unknown:
        raise ValueError(f"{key}: unknown part '{unknown[0]}'; valid: {', '.join(PARTS)}")
    return out


def _in_part(key: str, part: str) -> bool:
    """Whether an estimator state-dict key (without ``estimator.``) belongs to ``part``."""
    return any(re.match(pattern, key) for pattern in PARTS[part])


def _model_config(checkpoint: Mapping[str, Any], path: Path) -> Mapping[str, Any]:
    hparams = checkpoint.get("hyper_parameters") if isinstance(checkpoint, Mapping) else None
    model = hparams.get("model") if isinstance(hparams, Mapping) else None
    if not isinstance(model, Mapping) or not isinstance(checkpoint.get("state_dict"), Mapping):
        raise ValueError(
            f"init_from: '{path}' is not a forcevision checkpoint (no model config or state_dict)"
        )
    return model


def _check_components(
    model: Mapping[str, Any], estimator: ForceEstimator, parts: Sequence[str], path: Path
) -> None:
    """Every part to load is the same registered component in the checkpoint as in this run."""
    if "encoders" in parts:
        theirs = dict(model.get("encoders") or {})
        for slot, cfg in estimator.encoder_configs.items():
            if slot not in theirs:
                raise ValueError(
                    f"init_from: '{path}' has no encoder slot '{slot}' (it has {sorted(theirs)}); "
                    "leave encoders out of init_parts, or start from a checkpoint of the same composition"
                )
            mine, other = cfg.get("name"), (theirs[slot] or {}).get("name")
            if mine != other:
                raise ValueError(
                    f"init_from: model.encoders.{slot} is '{mine}' here but '{other}' in '{path}'"
                )
    for part in ("fusion", "temporal"):
        if part in parts:
            mine = getattr(getattr(estimator, part), "component_name", None)
            other = (model.get(part) or {}).get("name")
            if mine != other:
                raise ValueError(f"init_from: model.{part} is '{mine}' here but '{other}' in '{path}'")


def load_initial_weights(
    estimator: ForceEstimator,
    path: str | Path,
    parts: Iterable[str] = tuple(PARTS),
    freeze: Iterable[str] = (),
) -> dict[str, Any]:
    """Copy ``parts`` of the checkpoint at ``path`` into ``estimator`` and freeze ``freeze``; returns what
    was done (the checkpoint, the parts, how many tensors each, the frozen parts) for metrics.json."""
    file = Path(path).expanduser()
    loaded = _checked_parts(parts, "init_parts")
    frozen = _checked_parts(freeze, "init_freeze")
    if not loaded:
        raise ValueError("init_parts: empty; name at least one of " + ", ".join(PARTS))
    not_loaded = [p for p in frozen if p not in loaded]
    if not_loaded:
        raise ValueError(
            f"init_freeze: '{not_loaded[0]}' is not in init_parts {loaded}: freeze what you load"
        )
    checkpoint = safe_load(file, key="init_from")
    _check_components(_model_config(checkpoint, file), estimator, loaded, file)
    theirs = {k[len(_PREFIX) :]: v for k, v in checkpoint["state_dict"].items() if k.startswith(_PREFIX)}
    mine = estimator.state_dict()
    counts = dict.fromkeys(loaded, 0)
    update: dict[str, torch.Tensor] = {}
    for key, tensor in mine.items():
        part = next((p for p in loaded if _in_part(key, p)), None)
        if part is None:
            continue
        if key not in theirs:
            raise ValueError(
                f"init_from: '{file}' has no tensor '{_PREFIX}{key}' ({part}); same composition?"
            )
        if tuple(theirs[key].shape) != tuple(tensor.shape):
            raise ValueError(
                f"init_from: '{_PREFIX}{key}' is {tuple(tensor.shape)} here but {tuple(theirs[key].shape)} in "
                f"'{file}' (another width, window or number of members?)"
            )
        update[key] = theirs[key]
        counts[part] += 1
    estimator.load_state_dict(update, strict=False)
    for part in frozen:
        for name, param in estimator.named_parameters():
            if _in_part(name, part):
                param.requires_grad_(False)
        if part == "encoders":
            for encoder in estimator.encoders.values():
                set_frozen(encoder)
    return {"checkpoint": str(file), "parts": loaded, "tensors": counts, "frozen": frozen}
