"""The one place that silences warnings and notices forcevision expects and that leave the user nothing to do.

Each filter names its source and why it is harmless here, and matches the message's own words (never a
whole category or library), so everything else stays visible. Every app calls :func:`quiet_known_warnings`
once, before a trainer is built (calling it again adds nothing). Lightning's "does not have many workers"
notice is actionable where batches are decoded from frames (``data.num_workers``), so it is silenced only
around loaders over cached features, by :func:`in_memory_batches`.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["KNOWN_WARNINGS", "QUIET_LOG_PREFIXES", "in_memory_batches", "quiet_known_warnings"]

_LIGHTNING = r"lightning\.(pytorch|fabric)\."

#: (category, message regex, module regex, why it is harmless) for :func:`warnings.filterwarnings`
KNOWN_WARNINGS: tuple[tuple[type[Warning], str, str, str], ...] = (
    (
        FutureWarning,
        r"`isinstance\(treespec, LeafSpec\)` is deprecated",
        _LIGHTNING,
        "lightning's own _pytree helper against a newer torch; nothing in forcevision calls it",
    ),
    (
        Warning,
        r"Found \d+ module\(s\) in eval mode at the start of training",
        _LIGHTNING,
        "frozen encoders stay in eval mode on purpose (models/weights.py set_frozen: no BatchNorm updates, "
        "no dropout); staged training freezes every encoder and trains on its cached features",
    ),
)

#: (logger, message prefix) of log records dropped: advertisements, not information about the run
QUIET_LOG_PREFIXES: tuple[tuple[str, str], ...] = (
    ("lightning.pytorch.utilities.rank_zero", "💡 Tip:"),
    ("lightning.fabric.utilities.rank_zero", "💡 Tip:"),
)

#: Lightning's notice for a DataLoader with fewer than two workers
FEW_WORKERS = r".*does not have many workers"


class _DropPrefixes(logging.Filter):
    """Drops the records of a logger whose message starts with one of ``prefixes``."""

    def __init__(self, prefixes: tuple[str, ...]) -> None:
        super().__init__()
        self.prefixes = prefixes

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(self.prefixes)


def quiet_known_warnings() -> None:
    """Install the filters of :data:`KNOWN_WARNINGS` and :data:`QUIET_LOG_PREFIXES` (idempotent)."""
    for category, message, module, _why in KNOWN_WARNINGS:
        warnings.filterwarnings("ignore", message=message, category=category, module=module)
    by_logger: dict[str, tuple[str, ...]] = {}
    for name, prefix in QUIET_LOG_PREFIXES:
        by_logger[name] = (*by_logger.get(name, ()), prefix)
    for name, prefixes in by_logger.items():
        logger = logging.getLogger(name)
        if not any(isinstance(f, _DropPrefixes) for f in logger.filters):
            logger.addFilter(_DropPrefixes(prefixes))


@contextmanager
def in_memory_batches(active: bool = True) -> Iterator[None]:
    """Inside (when ``active``), Lightning's "does not have many workers" notice is silenced.

    For loaders over cached features: ForceDataModule.loader builds them with no workers whatever
    ``data.num_workers`` says (the features are already in memory), so the notice's advice cannot apply.
    """
    with warnings.catch_warnings():
        if active:
            warnings.filterwarnings("ignore", message=FEW_WORKERS, module=_LIGHTNING)
        yield
