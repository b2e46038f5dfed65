"""What the benchmarks time: the compositions, untrained modules of them, and frames as a camera delivers them.

Timing does not depend on the weights' values, so every module is untrained (seeded). The frames come from
the folder the ``source`` key of ``conf/bench.yaml`` names (the shared Gao sample by default), decoded from
PNG per frame; from a synthetic recording where that folder is missing.
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = [
    "DH_TCN_CAUSAL",
    "LITE_POINTNET_CAUSAL",
    "RPCTCN",
    "RPCTCN_VGG16",
    "decode",
    "default_source",
    "resolve_source",
    "sample_frames",
    "untrained_module",
]

#: the reference code's composition with each encoder's defaults (what bench/ scripts encode and train)
RPCTCN = {
    "encoders": {"rgb": {"name": "vgg16"}, "points": {"name": "pointnet"}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn"},
}
#: the paper's composition and the lite one, as model configs (causal: lookahead 0, as for haptics)
RPCTCN_VGG16 = {
    "encoders": {"rgb": {"name": "vgg16", "pretrained": False}, "points": {"name": "pointnet"}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 15},
}
LITE_POINTNET_CAUSAL = {
    "encoders": {"rgb": {"name": "efficientnet_lite0"}, "points": {"name": "pointnet"}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 15, "causal": True},
}
#: the vision-only composition below the median on held-out blocks, causal: depth − rest depth histogram → TCN
DH_TCN_CAUSAL = {
    "encoders": {"deformation": {"name": "deformation_histogram"}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 15, "causal": True},
}


def untrained_module(model: Mapping[str, Any]) -> Any:
    """An untrained ForceLitModule of ``model`` in eval mode (timing does not depend on the weights' values)."""
    from forcevision.lit.module import ForceLitModule

    torch.manual_seed(0)
    return ForceLitModule(model=dict(model)).eval()


def default_source() -> str | None:
    """The ``source`` default of ``conf/bench.yaml``: the one place the shared sample's path is written."""
    from omegaconf import OmegaConf

    from forcevision.utils.paths import config_dir

    value = OmegaConf.load(config_dir() / "bench.yaml").get("source")
    return str(value) if value is not None else None


def resolve_source(source: str | Path | None, key: str = "source") -> Path | None:
    """The recording folder ``source`` names, or None (synthetic frames): None when not given, and None with
    a message naming ``key`` when the folder is missing (so a machine without ``../shared`` still runs)."""
    if source is None or str(source) == "":
        return None
    path = Path(source).expanduser()
    if not path.is_dir():
        print(
            f"bench: {key}={source} is not a folder (resolved to {path.resolve()}); "
            "timing synthetic frames instead (give a recording folder, or null, to silence this)",
            file=sys.stderr,
        )
        return None
    return path


def sample_frames(source: Path | None, n: int) -> tuple[list[dict[str, Any]], Any]:
    """``n`` frames as a camera delivers them (decoded from PNG when ``source`` is a gao2018 recording
    folder) and the recording they come from (for intrinsics); a synthetic recording otherwise."""
    import cv2

    from forcevision.data.loading import load_recordings

    if source is not None and source.is_dir():
        rec = load_recordings({"root": str(source)})[0]
        rgb_dir = next(source.glob("rgbimage*"))
        depth_dir = next(source.glob("depthimage*"))
        paths = [
            (rgb_dir / f"data{i + 1}.png", depth_dir / f"data{i + 1}.png") for i in range(min(n, len(rec)))
        ]
        return [{"rgb_path": str(r), "depth_path": str(d)} for r, d in paths], rec
    from forcevision.synth.generate import generate_recordings

    rec = generate_recordings(n_recordings=1, frames=max(n, 32), seed=0)[0]
    tmp = Path(tempfile.mkdtemp(prefix="forcevision-bench-"))
    frames = []
    for i in range(n):
        rgb, depth = tmp / f"rgb{i}.png", tmp / f"depth{i}.png"
        cv2.imwrite(str(rgb), cv2.cvtColor(rec.rgb[i], cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(depth), rec.depth[i])
        frames.append({"rgb_path": str(rgb), "depth_path": str(depth)})
    return frames, rec


def decode(frame: Mapping[str, str]) -> dict[str, np.ndarray]:
    """PNG files → the frame mapping the streaming predictor takes (RGB order, raw depth)."""
    import cv2

    bgr = cv2.imread(frame["rgb_path"], cv2.IMREAD_COLOR)
    depth = cv2.imread(frame["depth_path"], cv2.IMREAD_UNCHANGED)
    return {"rgb": cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), "depth": depth}
