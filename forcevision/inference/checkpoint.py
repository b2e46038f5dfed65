"""Loading a checkpoint for inference: the Lightning module it describes, rebuilt from its configs and weights.

Evaluation, prediction, streaming and export need nothing but the checkpoint: component configs,
normalisation statistics, the point-cloud spec and the weights are in it.
"""

from __future__ import annotations

from pathlib import Path

from forcevision.lit.module import ForceLitModule
from forcevision.models.weights import weights_from_checkpoint
from forcevision.utils.safety import safe_load

__all__ = ["load_checkpoint"]


def load_checkpoint(path: str | Path) -> ForceLitModule:
    """The Lightning module of a checkpoint, on the CPU, in eval mode; a clear error for a bad path.

    Read with :func:`forcevision.utils.safety.safe_load` (``weights_only=True`` and an explicit allowlist): a
    checkpoint holding anything else is refused with :class:`~forcevision.utils.safety.UnsafeCheckpointError`.
    The model is rebuilt from the hyper-parameters (components by registry name) and the weights.
    """
    path = Path(path)
    checkpoint = safe_load(path, map_location="cpu")
    if not isinstance(checkpoint, dict) or not isinstance(checkpoint.get("hyper_parameters"), dict):
        raise ValueError(f"ckpt_path: '{path}' is not a forcevision checkpoint (no hyper_parameters)")
    with weights_from_checkpoint():  # no pretrained download or weights file: the state dict has them all
        module = ForceLitModule(**checkpoint["hyper_parameters"])
    module.load_state_dict(checkpoint["state_dict"])
    module.on_load_checkpoint(
        checkpoint
    )  # what the checkpoint carries besides weights (e.g. the calibration)
    return module.eval()
