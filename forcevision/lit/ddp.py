"""Multi-process training (``trainer=ddp``) through Lightning: who the ranks are, and what they share.

- :func:`start_ranks`: with Lightning's own launcher (``python -m forcevision trainer=ddp``), the other
  local ranks start before the run is assembled, not at ``fit``, so that every rank builds the feature
  cache (each its share, :mod:`forcevision.data.sharding`); torchrun and SLURM start them all anyway.
- :class:`EpochShuffleShare`: a rank's share of the one-process training order, so that the ranks' batch
  ``k`` together are the one-process batch ``k`` of ``world ×`` the per-rank batch size.
- :func:`unrepeated_share`: a rank's share of a validation split with no window repeated (Lightning's
  default DistributedSampler pads with repeats, which would bias ``val/mae``, the checkpoint metric).
- :func:`leave_process_group`: after ``fit`` the ranks part; rank 0 alone evaluates, on one device, so
  that each test window is scored exactly once.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Mapping
from contextlib import AbstractContextManager
from typing import Any

import lightning as L
import torch
from torch.utils.data import DistributedSampler, Sampler

from forcevision.data.sharding import DEFAULT_TIMEOUT_S, Shard, timeout_s
from forcevision.lit.sampling import EpochShuffle
from forcevision.utils.progress import logger_level

__all__ = ["EpochShuffleShare", "leave_process_group", "rank_of", "start_ranks", "unrepeated_share"]

_LIGHTNING_LOGGER = "lightning.pytorch"


def _lightning_quiet() -> AbstractContextManager[None]:
    """The probe trainer's start-up lines ("GPU available …") are the real trainer's to print."""
    return logger_level(_LIGHTNING_LOGGER, logging.WARNING)


def _script_launched(trainer: L.Trainer) -> bool:
    """Whether every rank runs this script from the top (Lightning's launcher, torchrun, SLURM), as
    opposed to ddp_spawn/ddp_fork, whose ranks run ``fit`` alone."""
    from lightning.pytorch.strategies.launchers.subprocess_script import _SubprocessScriptLauncher

    return isinstance(getattr(trainer.strategy, "launcher", None), _SubprocessScriptLauncher)


def rank_of(trainer: L.Trainer, timeout_s: float = DEFAULT_TIMEOUT_S) -> Shard | None:
    """This process's :class:`Shard` of the feature cache, when several ranks each run the whole script
    (None for one process, and for ddp_spawn, whose ranks do not assemble). The ranks are Lightning's own
    (its cluster environment: LOCAL_RANK/NODE_RANK, torchrun's RANK/WORLD_SIZE, SLURM_PROCID/NTASKS)."""
    if trainer.world_size <= 1 or not _script_launched(trainer):
        return None
    return Shard(rank=int(trainer.global_rank), world=int(trainer.world_size), timeout_s=float(timeout_s))


def start_ranks(trainer_cfg: Mapping[str, Any]) -> Shard | None:
    """Start the other local ranks now, when Lightning's launcher would start them at ``fit``; this rank's
    :class:`Shard` (None for one process), waiting ``$FORCEVISION_SHARD_TIMEOUT_S`` (default 600 s) at most.

    A probe trainer is built from ``trainer_cfg`` (no loggers, no callbacks) for its strategy; the ranks
    it starts re-run the command line (Lightning passes them the Hydra run dir) and find ``LOCAL_RANK``
    set, as the real trainer of this process will, so nothing is started twice.
    """
    from hydra.utils import instantiate

    with _lightning_quiet():
        probe: L.Trainer = instantiate(
            trainer_cfg, logger=False, callbacks=[], enable_checkpointing=False, enable_progress_bar=False
        )
    shard = rank_of(probe, timeout_s())
    launcher = probe.strategy.launcher
    if shard is not None and not launcher.cluster_environment.creates_processes_externally:
        launcher.launch(lambda: None)  # Popen the local ranks 1..n-1; sets LOCAL_RANK=0 here
    return shard


class EpochShuffleShare(DistributedSampler):
    """Rank ``rank``'s share of :class:`~forcevision.lit.sampling.EpochShuffle`'s order: positions
    ``rank, rank + world, …`` of the epoch's permutation, padded by wrapping so that every rank draws
    ``ceil(n / world)`` windows (as torch's DistributedSampler pads). Per-rank batches of ``b`` then
    make, across the ranks, the one-process batches of ``world · b``: the same windows in each step.
    A DistributedSampler, so Lightning uses it as it is."""

    def __init__(self, n: int, seed: int, rank: int, world: int) -> None:
        if not 0 <= rank < world:
            raise ValueError(f"EpochShuffleShare: rank must be in [0, world), got {rank} of {world}")
        super().__init__(range(int(n)), num_replicas=int(world), rank=int(rank), shuffle=True, seed=int(seed))
        self.order = EpochShuffle(int(n), int(seed))
        self.per_rank = math.ceil(self.order.n / self.num_replicas) if self.order.n else 0

    def set_epoch(self, epoch: int) -> None:
        """Called by Lightning at the start of each training epoch (the permutation changes with it)."""
        super().set_epoch(epoch)
        self.order.set_epoch(epoch)

    def __iter__(self) -> Iterator[int]:
        idx = list(self.order)
        padded = self.per_rank * self.num_replicas
        while len(idx) < padded:
            idx += idx[: padded - len(idx)]
        return iter(idx[self.rank : padded : self.num_replicas])

    def __len__(self) -> int:
        return self.per_rank


def unrepeated_share(n: int, rank: int, world: int) -> Sampler[int]:
    """Rank ``rank``'s windows of an ``n``-window evaluation split: ``rank, rank + world, …``, no repeats
    (ranks may differ by one window; synced metrics then count each window once)."""
    from lightning.pytorch.overrides.distributed import UnrepeatedDistributedSampler

    return UnrepeatedDistributedSampler(range(n), num_replicas=world, rank=rank, shuffle=False)


def leave_process_group(trainer: L.Trainer) -> None:
    """After ``fit``: wait for every rank, then close the process group, so that rank 0 evaluates alone
    (torchmetrics would otherwise try to sync with ranks that have gone) and scores each window once."""
    if not (torch.distributed.is_available() and torch.distributed.is_initialized()):
        return
    trainer.strategy.barrier("forcevision.leave_process_group")
    torch.distributed.destroy_process_group()
