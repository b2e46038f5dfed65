"""A recording in memory: synchronised RGB, depth, force and timestamps of one session."""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Kinect-v1 style constants used by the reference code for the 151×151 depth crop
GAO2018_INTRINSICS = (582.62448167737955, 582.69103270988637, 313.04475870804731, 238.44389626620386)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the depth image's pixel grid (pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float


@dataclass
class Recording:
    """One synchronised recording; frame i of every array belongs to the same instant.

    rgb: uint8 [T, H, W, 3] RGB order; depth: uint16 [T, h, w] in units of ``depth_scale`` metres
    (0 = invalid); force: float32 [T, 3] newtons (x, y, z); t: int64 [T] nanoseconds.
    """

    name: str
    rgb: np.ndarray
    depth: np.ndarray
    force: np.ndarray
    t: np.ndarray
    intrinsics: Intrinsics
    depth_scale: float = 0.001
    force_axis: int = 2
    state: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    #: rest-state depth [h, w] in depth units (0 = invalid), fitted without labels (data/deformation.py)
    rest_depth: np.ndarray | None = None
    #: rest-state image uint8 [H, W, 3], per-pixel median of the training frames (data/deformation.py)
    rest_rgb: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.force)
        for key in ("rgb", "depth", "t"):
            if len(getattr(self, key)) != n:
                raise ValueError(
                    f"recording '{self.name}': {key} has {len(getattr(self, key))} frames, force has {n}"
                )
        if n == 0:
            raise ValueError(f"recording '{self.name}' has no frames")

    def __setattr__(self, key: str, value: Any) -> None:
        if key in _TARGET_SOURCES:  # replaced forces (or axis): the cached target column is stale
            _TARGETS.pop(id(self), None)
        super().__setattr__(key, value)

    def __len__(self) -> int:
        return len(self.force)

    @property
    def target(self) -> np.ndarray:
        """The force component that models predict, float32 [T], read-only.

        Built once from ``force[:, force_axis]`` and cached (datasets index it per item; copying the column
        per item would cost O(T) each, O(T²) per epoch); assigning ``force`` or ``force_axis`` rebuilds it.
        """
        cached = _TARGETS.get(id(self))
        if cached is None:
            cached = np.array(self.force[:, self.force_axis], dtype=np.float32)
            cached.flags.writeable = False
            _TARGETS[id(self)] = cached
            weakref.finalize(self, _TARGETS.pop, id(self), None)
        return cached


#: Recording attributes the cached ``target`` column is derived from
_TARGET_SOURCES = frozenset({"force", "force_axis"})
#: cached target columns by id(recording), outside the instance so ``Recording(**rec.__dict__)`` still
#: clones it; an entry goes when its recording is collected
_TARGETS: dict[int, np.ndarray] = {}
