"""Checkpoints that appear only complete: a kill or a full disk mid-save leaves the previous one intact.

Lightning's own save (``TorchCheckpointIO`` → fsspec) writes the file in the system temp folder and then
moves it over the checkpoint. When that folder is on another file system (a tmpfs /tmp, a scratch disk)
the move is a copy that first truncates the old checkpoint, so a full disk or a kill during the copy
destroys ``best.ckpt`` / ``last.ckpt``. Here every save goes to a dot-named sibling (``.last.ckpt.partial``,
same folder, hence same file system), is flushed to disk, and only then renamed over the old file.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from weakref import proxy

import lightning as L
from lightning.pytorch.callbacks import ModelCheckpoint

from forcevision.utils.outputs import disk_full_names

__all__ = ["PARTIAL_SUFFIX", "AtomicModelCheckpoint", "partial_path"]

#: suffix of a checkpoint being written; ``ckpt_path=last|best`` and ``*.ckpt`` globs never match it
PARTIAL_SUFFIX = ".partial"


def partial_path(filepath: str | os.PathLike[str]) -> Path:
    """Where a checkpoint is written before it is renamed into place (``<dir>/.<name>.partial``)."""
    path = Path(filepath)
    return path.with_name(f".{path.name}{PARTIAL_SUFFIX}")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _fsync(path: Path) -> None:
    """Flush a written file to the device, so a full disk shows up here (some file systems report it only
    at flush time) and not after the rename."""
    if path.is_file():
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _move_into_place(tmp: Path, path: Path) -> None:
    if tmp.is_dir():  # a sharded (distributed) checkpoint is a folder: swap the folders
        old = path.with_name(f".{path.name}.old")
        _remove(old)
        if path.exists():
            os.replace(path, old)
        os.replace(tmp, path)
        _remove(old)
    else:
        os.replace(tmp, path)


class AtomicModelCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` whose files are replaced atomically (same options; see the module docstring).

    A full disk raises :class:`forcevision.utils.outputs.DiskFullError` naming the checkpoint; the previous file of
    that name is left as it was and no partial file remains. Remote paths (``s3://…``) keep Lightning's save.
    """

    def _save_checkpoint(self, trainer: L.Trainer, filepath: str) -> None:
        if "://" in str(filepath):
            super()._save_checkpoint(trainer, filepath)
            return
        tmp = partial_path(filepath)
        if trainer.is_global_zero:
            _remove(tmp)  # left by a killed run
        trainer.strategy.barrier("AtomicModelCheckpoint.clean")
        with disk_full_names(filepath, "checkpoint"):
            try:
                trainer.save_checkpoint(tmp, self.save_weights_only)
                if trainer.is_global_zero:
                    _fsync(tmp)
                    _move_into_place(tmp, Path(filepath))
            except BaseException:
                if trainer.is_global_zero:
                    _remove(tmp)
                raise
        trainer.strategy.barrier("AtomicModelCheckpoint.replace")
        # the rest of ModelCheckpoint._save_checkpoint, once the file is in place (loggers may read it)
        self._last_global_step_saved = trainer.global_step
        self._last_checkpoint_saved = filepath
        if trainer.is_global_zero:
            for logger in trainer.loggers:
                logger.after_save_checkpoint(proxy(self))
