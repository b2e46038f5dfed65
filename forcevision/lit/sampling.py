"""Training order that depends on (seed, epoch) alone, so a resumed run shuffles as an uninterrupted one.

A DataLoader with ``shuffle=True`` draws each epoch's order from a generator whose state lives only in
memory (and, without an explicit generator, from the global RNG, which anything else may advance). After
a crash and a resume from ``last.ckpt`` that state is gone, and the remaining epochs would see other
orders. :class:`EpochShuffle` derives epoch ``e``'s permutation from ``(seed, e)``; Lightning calls its
``set_epoch`` at the start of every training epoch (``lightning.fabric.utilities.data._set_sampler_epoch``).
"""

from __future__ import annotations

from collections.abc import Iterator

import torch
from torch.utils.data import Sampler

__all__ = ["EpochShuffle", "loader_generator"]

#: mixes the epoch into the seed (a large odd constant: epochs of nearby seeds never share an order)
_EPOCH_STRIDE = 1_000_003


class EpochShuffle(Sampler[int]):
    """A random permutation of ``range(n)`` per epoch, a function of ``seed`` and the epoch only."""

    def __init__(self, n: int, seed: int) -> None:
        self.n = int(n)
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Called by Lightning at the start of each training epoch."""
        self.epoch = int(epoch)

    def __iter__(self) -> Iterator[int]:
        generator = torch.Generator().manual_seed(self.seed + _EPOCH_STRIDE * self.epoch)
        return iter(torch.randperm(self.n, generator=generator).tolist())

    def __len__(self) -> int:
        return self.n


def loader_generator(seed: int) -> torch.Generator:
    """A DataLoader's own generator: its iterators draw their worker base seed from it, not from the
    global RNG, so creating a loader (scoring, a sanity check) never shifts training randomness."""
    return torch.Generator().manual_seed(int(seed))
