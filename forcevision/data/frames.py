"""Per-frame model inputs from recordings: the tensors each modality's encoder consumes.

One place converts stored arrays to model inputs (RGB HWC uint8 → CHW, depth units → metres,
depth → normalised point cloud), shared by feature extraction, window datasets and live inference.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from forcevision.data.contact import indentation_inputs
from forcevision.data.deformation import deformation_inputs, rgb_change_inputs
from forcevision.data.geometry import depth_frames_to_points
from forcevision.data.recording import Recording


@dataclass(frozen=True)
class PointCloudSpec:
    """How depth frames become point clouds (stored in checkpoints so inference does the same)."""

    n: int = 2048
    sampling: str = "stride"
    centring: str = "reference"
    #: a 4th per-point channel: displacement along the view ray from the rest depth (cm); derived from the
    #: points encoder (pointnet ``displacement: true``), never written in data YAML
    displacement: bool = False

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | None) -> PointCloudSpec:
        """Build from the ``data.points`` config node, naming a bad key."""
        cfg = dict(cfg or {})
        unknown = set(cfg) - {"n", "sampling", "centring", "displacement"}
        if unknown:
            raise ValueError(f"data.points: unknown key(s) {sorted(unknown)}; valid: n, sampling, centring")
        return cls(**cfg)


def frame_inputs(
    recording: Recording, frames: np.ndarray, keys: Iterable[str], points: PointCloudSpec
) -> dict[str, np.ndarray]:
    """Model inputs of ``frames`` of one recording for the modalities in ``keys``.

    rgb → uint8 [n, 3, H, W]; rgb_change → uint8 [n, 6, H, W] (the frame, then the rest image); depth →
    float32 [n, 1, h, w] metres; deformation → float32 [n, 2, h, w] (depth − rest depth in metres, validity); indentation → float32 [n, tools] metres (data/contact.py);
    points → float32 [n, P, 3] ([n, P, 4] with displacement); state → float32 [n, S].
    """
    frames = np.asarray(frames, dtype=np.int64)
    out: dict[str, np.ndarray] = {}
    for key in keys:
        if key == "rgb":
            out["rgb"] = np.ascontiguousarray(recording.rgb[frames].transpose(0, 3, 1, 2))
        elif key == "depth":
            out["depth"] = (recording.depth[frames].astype(np.float32) * recording.depth_scale)[:, None]
        elif key == "points":
            out["points"] = depth_frames_to_points(
                recording.depth[frames],
                recording.depth_scale,
                recording.intrinsics,
                n_points=points.n,
                sampling=points.sampling,
                centring=points.centring,
                rest_depth_raw=_rest_depth(recording) if points.displacement else None,
            ).astype(np.float32)
        elif key == "deformation":
            out["deformation"] = deformation_inputs(recording, frames)
        elif key == "rgb_change":
            out["rgb_change"] = rgb_change_inputs(recording, frames)
        elif key == "indentation":
            out["indentation"] = indentation_inputs(recording, frames)
        elif key == "state":
            if recording.state is None:
                raise ValueError(
                    f"recording '{recording.name}' has no robot state, but an encoder needs 'state'"
                )
            out["state"] = recording.state[frames].astype(np.float32)
        else:
            raise ValueError(f"unknown modality '{key}'")
    return out


def _rest_depth(recording: Recording) -> np.ndarray:
    if recording.rest_depth is None:
        raise ValueError(
            f"recording '{recording.name}' has no rest depth, but the points encoder asks for displacement "
            "(the data module fits it from the training frames)"
        )
    return recording.rest_depth
