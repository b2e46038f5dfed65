"""Progress bars for the long loops (synthesis, ingest, feature caching, fine-tuning, training) and quiet mode.

One policy for every entry point, so a terminal shows counts, elapsed time and an ETA while CI logs stay
clean:

- a bar is drawn only where stdout is a terminal (rich's own detection, Jupyter included) or where
  ``FORCEVISION_PROGRESS=1`` asks for bars anyway (then a non-terminal gets each bar's final line);
- quiet mode turns every bar off, Lightning's training bar too, and quiets Lightning's start-up
  lines; the final summary is still printed. It is on with the ``quiet: true`` key of an entry config
  (``train``, ``ingest``, ``synth``; :func:`quiet_mode`) or with ``FORCEVISION_QUIET=1`` in the
  environment: either one is enough;
- a caller may refuse a bar (``enabled=False``, e.g. ``ingest show=false``) but never force one past
  quiet mode.

A :class:`Bar` counts what it is advanced by whether or not it is drawn, so the loops are tested the same
way with or without a terminal.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = [
    "logger_level",
    "PROGRESS_ENV",
    "QUIET_ENV",
    "Bar",
    "bars_enabled",
    "is_quiet",
    "progress_bar",
    "quiet_mode",
    "track",
    "training_callbacks",
]

#: ``FORCEVISION_QUIET=1`` (or true/yes/on): quiet mode for every entry point, whatever its config says
QUIET_ENV = "FORCEVISION_QUIET"
#: ``FORCEVISION_PROGRESS=1``: bars even where stdout is not a terminal (quiet mode still wins)
PROGRESS_ENV = "FORCEVISION_PROGRESS"
_TRUE = frozenset({"1", "true", "yes", "on"})
#: Lightning's start-up lines ("GPU available: …") go through this logger; quiet mode raises it to WARNING
_LIGHTNING_LOGGER = "lightning.pytorch"

_quiet_config = False  # set by quiet_mode() from an entry config's ``quiet`` key

T = TypeVar("T")


def _env_flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in _TRUE


def is_quiet() -> bool:
    """Whether quiet mode is on: an entry config's ``quiet: true`` (inside :func:`quiet_mode`) or the env."""
    return _quiet_config or _env_flag(QUIET_ENV)


@contextmanager
def logger_level(name: str | None, level: int) -> Iterator[None]:
    """Within the block, logger ``name`` (None: the root logger) at ``level``; its own level restored after."""
    log = logging.getLogger(name)
    saved = log.level
    log.setLevel(level)
    try:
        yield
    finally:
        log.setLevel(saved)


@contextmanager
def quiet_mode(quiet: bool | None) -> Iterator[None]:
    """Within the block, quiet mode as an entry config's ``quiet`` key says (``None``: as it was)."""
    global _quiet_config
    if quiet is not None and not isinstance(quiet, bool):
        raise ValueError(f"quiet: expected true or false, got {quiet!r}")
    saved = _quiet_config
    lightning_log = logging.getLogger(_LIGHTNING_LOGGER)
    saved_level = lightning_log.level
    if quiet is not None:
        _quiet_config = quiet
    if is_quiet() and lightning_log.getEffectiveLevel() < logging.WARNING:
        lightning_log.setLevel(logging.WARNING)
    try:
        yield
    finally:
        _quiet_config = saved
        lightning_log.setLevel(saved_level)


def bars_enabled(enabled: bool = True, console: Any = None) -> bool:
    """Whether a bar asked for with ``enabled`` is drawn: not in quiet mode, and on a terminal (or asked for
    with ``FORCEVISION_PROGRESS=1``). ``console`` is the rich Console it would draw on (default: stdout)."""
    if not enabled or is_quiet():
        return False
    if _env_flag(PROGRESS_ENV):
        return True
    if console is None:
        from rich.console import Console

        console = Console()
    return bool(console.is_terminal or console.is_jupyter)


class Bar:
    """One progress bar's handle: ``bar(n)`` advances it by ``n`` items and ``bar.restart(total)`` starts
    it over with a new total. It counts whether or not it is drawn (``completed``, ``total``)."""

    def __init__(self, total: int | None, progress: Any = None, task: Any = None) -> None:
        self.total = total
        self.completed = 0
        self._progress, self._task = progress, task

    @property
    def drawn(self) -> bool:
        """Whether this bar is on screen (False when quiet, off or not on a terminal)."""
        return self._progress is not None

    def __call__(self, n: int = 1) -> None:
        """Advance by ``n`` items."""
        self.completed += int(n)
        if self._progress is not None:
            self._progress.advance(self._task, int(n))

    def restart(self, total: int | None) -> Bar:
        """Start over at 0 of ``total``; returns the bar (a reader's ``progress(total) -> tick`` callback)."""
        self.total, self.completed = total, 0
        if self._progress is not None:
            self._progress.reset(self._task, total=total)
        return self

    def finish(self) -> None:
        """Show the bar complete (a reader that stopped early, e.g. frames dropped while decoding)."""
        if self._progress is not None and self.total is not None:
            self._progress.update(self._task, completed=self.total)


def _columns() -> Sequence[Any]:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
    )


@contextmanager
def progress_bar(
    total: int | None, description: str, *, enabled: bool = True, console: Any = None
) -> Iterator[Bar]:
    """A rich bar (description, bar, done/total, elapsed, ETA) for the block, drawn as :func:`bars_enabled`
    says; ``total`` None shows a pulsing bar until :meth:`Bar.restart` gives one. The bar stays on screen
    afterwards as a one-line record of the step."""
    if not bars_enabled(enabled, console):
        yield Bar(total)
        return
    from rich.progress import Progress

    with Progress(*_columns(), console=console, transient=False) as progress:
        task = progress.add_task(description, total=total)
        yield Bar(total, progress, task)


def track(
    items: Iterable[T],
    description: str,
    total: int | None = None,
    *,
    enabled: bool = True,
    console: Any = None,
) -> Iterator[T]:
    """Iterate ``items`` with a bar advanced once per item (``total`` defaults to ``len(items)``)."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with progress_bar(total, description, enabled=enabled, console=console) as bar:
        for item in items:
            yield item
            bar()


def training_callbacks(callbacks: Sequence[Any], enabled: bool = True) -> tuple[list[Any], bool]:
    """A fit's callbacks and its ``enable_progress_bar``, as the bar policy says: where bars are off
    (quiet, no terminal, or ``enabled`` False, i.e. ``trainer.enable_progress_bar=false``), the
    progress-bar callbacks (the config's RichProgressBar) are dropped and Lightning's own bar is off."""
    from lightning.pytorch.callbacks.progress import ProgressBar

    if bars_enabled(enabled):
        return list(callbacks), True
    return [c for c in callbacks if not isinstance(c, ProgressBar)], False
