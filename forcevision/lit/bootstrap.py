"""Block-bootstrap weights for ensemble members: each member trains on its own resample of the training windows.

Deep-ensemble members that share every batch differ only in their initial weights; on small recordings what
varies from run to run is the data a model fits (which presses, in which order). Bagging (Breiman 1996) gives
each member its own bootstrap resample. Here it is a Poisson bootstrap (each unit's count ~ Poisson(1), the
large-sample limit of the multinomial resample, drawn independently per unit, so no pass over the data is
needed), over **blocks** of consecutive frames of each recording rather than single windows: neighbouring
windows overlap by all but one frame, so resampling them one by one would leave every member nearly the same
data. A window's count is that of the block holding its centre frame.

Counts are a pure function of (seed, member, recording, block): the same in every epoch, on every worker and
device, and reproducible from the seed alone.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

__all__ = ["POISSON_CDF", "block_bootstrap_counts", "check_member_bootstrap"]

#: P(K ≤ k) for K ~ Poisson(1), k = 0 … 11 (the remaining tail, < 1e-9, counts as 12)
POISSON_CDF = np.cumsum([math.exp(-1.0) / math.factorial(k) for k in range(12)])

_MASK = np.uint64(0xFFFFFFFFFFFFFFFF)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser (Steele et al. 2014): a bijective mix of uint64, so nearby keys look unrelated."""
    with np.errstate(over="ignore"):
        x = (x + np.uint64(0x9E3779B97F4A7C15)) & _MASK
        x = ((x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & _MASK
        x = ((x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & _MASK
        return x ^ (x >> np.uint64(31))


def block_bootstrap_counts(seed: int, members: int, recording: Tensor, frame: Tensor, block: int) -> Tensor:
    """Poisson(1) bootstrap counts ``[B, members]`` (float32, on ``frame``'s device) for windows centred on
    ``frame`` of ``recording`` (both ``[B]`` integer tensors): one count per (member, recording, block of
    ``block`` frames), so all windows whose centre lies in one block share it."""
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise ValueError(f"member_bootstrap: expected a positive number of frames per block, got {block!r}")
    rec = recording.detach().cpu().numpy().astype(np.uint64).reshape(-1)
    blk = (frame.detach().cpu().numpy().astype(np.int64).reshape(-1) // block).astype(np.uint64)
    key = _splitmix64(np.full(len(rec), np.uint64(seed & 0xFFFFFFFFFFFFFFFF)))
    key = _splitmix64(key ^ rec)
    key = _splitmix64(key ^ blk)
    counts = []
    for member in range(members):
        h = _splitmix64(key ^ np.uint64(member))
        u = (h >> np.uint64(11)).astype(np.float64) * 2.0**-53  # uniform on [0, 1)
        counts.append(np.searchsorted(POISSON_CDF, u, side="right"))
    return torch.as_tensor(np.stack(counts, axis=-1), dtype=torch.float32, device=frame.device)


def check_member_bootstrap(block: int | None, members: int) -> int | None:
    """``member_bootstrap`` as a block length in frames, or None; a clear error for a bad value or one member."""
    if block is None:
        return None
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise ValueError(
            f"member_bootstrap: expected null or a positive number of frames per block, got {block!r}"
        )
    if members < 2:
        raise ValueError(
            f"member_bootstrap={block} resamples the training windows per ensemble member, but model.members="
            f"{members}; set model.members > 1, or member_bootstrap=null"
        )
    return block
