"""A full disk while writing (issue 12, scope 8): a clear error, the previous file intact, no partial file.

ENOSPC is simulated with patched writes that put part of the bytes on disk and then fail, as a disk that
fills up mid-write does (a small tmpfs would need root). Covered: the atomic text writes of the run
outputs (``outputs.atomic_write_text``), feature-cache entries, recording stores and Lightning checkpoints
(``forcevision.lit.checkpointing.AtomicModelCheckpoint``, the default ``callbacks.model_checkpoint``).
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, TensorDataset

from forcevision.data.features import FeatureCache
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.store import open_store, write_store
from forcevision.lit.checkpointing import AtomicModelCheckpoint, partial_path
from forcevision.utils.outputs import DiskFullError, atomic_write_text, sibling_tempfile


def enospc() -> OSError:
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


class FillingFile:
    """A file object on a disk with ``room`` bytes left: the write that crosses it writes what fits and
    raises ENOSPC (so a partial file really is on disk when the error comes)."""

    def __init__(self, fh, room: int) -> None:
        self._fh, self._room = fh, room

    def write(self, data):
        n = len(data) if isinstance(data, str) else memoryview(data).nbytes
        if n > self._room:
            fit = (
                data[: self._room]
                if isinstance(data, str)
                else bytes(memoryview(data).cast("B"))[: self._room]
            )
            self._fh.write(fit)
            self._fh.flush()
            self._room = 0
            raise enospc()
        self._room -= n
        return self._fh.write(data)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._fh.close()

    def __getattr__(self, name):
        return getattr(self._fh, name)


def disk_with_room(monkeypatch: pytest.MonkeyPatch, room: int) -> None:
    """Files opened with ``os.fdopen`` (the atomic writers' temporary files) fill up after ``room`` bytes."""
    real = os.fdopen
    monkeypatch.setattr(os, "fdopen", lambda *a, **k: FillingFile(real(*a, **k), room))


def assert_disk_full(exc: pytest.ExceptionInfo, path: Path) -> None:
    assert exc.value.errno == errno.ENOSPC and isinstance(exc.value, OSError)
    assert str(path) in str(exc.value) and "No space left on device" in str(exc.value), str(exc.value)


# -- atomic text writes -----------------------------------------------------------------------------------
def test_atomic_write_text_on_a_full_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = atomic_write_text(tmp_path / "metrics.json", '{"mae": 1.0}\n')
    with monkeypatch.context() as m:
        disk_with_room(m, 5)
        with pytest.raises(DiskFullError) as exc:
            atomic_write_text(path, '{"mae": 2.0, "rmse": 3.0}\n' * 100)
    assert_disk_full(exc, path)
    assert path.read_text() == '{"mae": 1.0}\n', "the previous file changed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"], "a partial file was left"


def test_no_room_for_the_temporary_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Creating the temporary sibling itself fails (no free blocks or inodes)."""
    import tempfile

    def full(*args, **kwargs):
        raise enospc()

    monkeypatch.setattr(tempfile, "mkstemp", full)
    with pytest.raises(DiskFullError) as exc:
        atomic_write_text(tmp_path / "predictions.csv", "x\n")
    assert_disk_full(exc, tmp_path / "predictions.csv")
    assert not any(tmp_path.iterdir())


def test_other_os_errors_pass_through(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(os, "replace", denied)
    with pytest.raises(PermissionError) as exc:
        atomic_write_text(tmp_path / "a.txt", "x")
    assert not isinstance(exc.value, DiskFullError)
    assert not any(tmp_path.iterdir())


# -- the feature cache -------------------------------------------------------------------------------------
def cache_entry(tmp_path: Path) -> tuple[FeatureCache, Path, np.ndarray]:
    cache = FeatureCache(tmp_path / "cache")
    path = cache.root / "vgg16-0123" / "abcdef.npy"
    old = np.arange(40, dtype=np.float32).reshape(10, 4)
    cache.save(path, old)
    return cache, path, old


def test_feature_cache_on_a_full_disk_keeps_the_previous_entry(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache, path, old = cache_entry(tmp_path)
    with monkeypatch.context() as m:
        disk_with_room(m, 150)  # the .npy header fits, the data does not
        with pytest.raises(DiskFullError, match="feature cache entry") as exc:
            cache.save(path, np.ones((10, 4), np.float32))
    assert_disk_full(exc, path)
    np.testing.assert_array_equal(cache.load(path, 10, 4), old)
    assert [p.name for p in path.parent.iterdir()] == [path.name], "a partial file was left"


def test_a_write_cut_short_is_never_read_as_an_entry(tmp_path: Path) -> None:
    """A writer killed mid-write leaves its dot-named temporary sibling: ignored, and the entry (absent or
    previous) is what load returns; a re-run writes the entry completely."""
    cache = FeatureCache(tmp_path / "cache")
    path = cache.root / "vgg16-0123" / "abcdef.npy"
    path.parent.mkdir(parents=True)
    full = tmp_path / "full.npy"
    np.save(full, np.ones((10, 4), np.float32))
    fd, tmp = sibling_tempfile(path, suffix=".npy")  # exactly what save() writes before its rename
    with os.fdopen(fd, "wb") as fh:
        fh.write(full.read_bytes()[:100])  # … and then the process was killed
    assert Path(tmp).name.startswith(".") and Path(tmp).name != path.name
    assert cache.load(path, 10, 4) is None
    new = np.full((10, 4), 3.0, np.float32)
    cache.save(path, new)  # the re-run
    np.testing.assert_array_equal(cache.load(path, 10, 4), new)


@pytest.mark.parametrize("content", [b"", b"\x93NUMPY", "header"])
def test_a_damaged_entry_is_a_cache_miss(tmp_path: Path, content) -> None:
    """An entry truncated outside forcevision (a copy, a crash of the file system) is recomputed, not fatal."""
    cache, path, _ = cache_entry(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[:140] if content == "header" else content)
    assert cache.load(path, 10, 4) is None


# -- recording stores --------------------------------------------------------------------------------------
def test_store_on_a_full_disk_keeps_the_previous_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rec = Recording(
        name="r",
        rgb=np.zeros((5, 4, 4, 3), np.uint8),
        depth=np.zeros((5, 4, 4), np.uint16),
        force=np.zeros((5, 3), np.float32),
        t=np.arange(5, dtype=np.int64),
        intrinsics=Intrinsics(1.0, 1.0, 0.0, 0.0),
    )
    out = write_store(rec, tmp_path / "stores" / "r")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = np.save

    def filling_save(file, arr, *args, **kwargs):
        real(file, arr, *args, **kwargs)
        Path(file).write_bytes(Path(file).read_bytes()[:64])  # what fitted
        raise enospc()

    with monkeypatch.context() as m:
        m.setattr(np, "save", filling_save)
        with pytest.raises(DiskFullError, match="recording store") as exc:
            write_store(rec, out)
    assert_disk_full(exc, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert len(open_store(out)) == 5
    assert [p.name for p in out.parent.iterdir()] == ["r"], "a partial store was left"


# -- checkpoints -------------------------------------------------------------------------------------------
class Tiny(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(4, 1)

    def training_step(self, batch, _):
        x, y = batch
        return torch.nn.functional.mse_loss(self.layer(x), y)

    def validation_step(self, batch, _):
        x, y = batch
        self.log("val/mae", (self.layer(x) - y).abs().mean())

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def loader() -> DataLoader:
    g = torch.Generator().manual_seed(0)
    return DataLoader(
        TensorDataset(torch.randn(8, 4, generator=g), torch.randn(8, 1, generator=g)), batch_size=4
    )


def fit(
    tmp_path: Path, epochs: int, callback: L.Callback | None = None
) -> tuple[L.Trainer, AtomicModelCheckpoint]:
    cb = callback or AtomicModelCheckpoint(
        dirpath=tmp_path / "checkpoints", filename="best", monitor="val/mae", save_top_k=1, save_last=True
    )
    trainer = L.Trainer(
        max_epochs=epochs,
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[cb],
        default_root_dir=tmp_path,
    )
    trainer.fit(Tiny(), loader(), loader())
    return trainer, cb


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def assert_loadable(path: Path, epoch: int) -> None:
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    assert ckpt["epoch"] == epoch and "state_dict" in ckpt


def test_checkpoint_writes_are_atomic(tmp_path: Path) -> None:
    _, cb = fit(tmp_path, 2)
    folder = tmp_path / "checkpoints"
    assert sorted(snapshot(folder)) == ["best.ckpt", "last.ckpt"], "a partial checkpoint was left"
    assert cb.last_model_path == str(folder / "last.ckpt") and Path(cb.best_model_path).parent == folder
    assert_loadable(folder / "last.ckpt", 1)


def test_full_disk_during_training_keeps_the_previous_checkpoints(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The disk fills up while epoch 2's checkpoint is written: fit stops with a clear error; epoch 1's
    best.ckpt and last.ckpt are intact and loadable (what a resumed run reads)."""
    from fsspec.implementations.local import LocalFileOpener

    folder = tmp_path / "checkpoints"
    real = LocalFileOpener.write
    calls = {"n": 0}

    def write(self, data, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] <= 2:  # epoch 1: best.ckpt and last.ckpt
            return real(self, data, *args, **kwargs)
        real(self, bytes(data)[: len(data) // 3])
        raise enospc()

    monkeypatch.setattr(LocalFileOpener, "write", write)
    epoch1: dict[str, bytes] = {}

    class Keep(L.Callback):
        def on_train_epoch_start(self, trainer, module):
            if trainer.current_epoch == 1:
                epoch1.update(snapshot(folder))

    cb = AtomicModelCheckpoint(
        dirpath=folder, filename="best", monitor="val/mae", save_top_k=1, save_last=True
    )
    trainer = L.Trainer(
        max_epochs=3,
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[cb, Keep()],
        default_root_dir=tmp_path,
    )
    with pytest.raises(DiskFullError, match="checkpoint") as exc:
        trainer.fit(Tiny(), loader(), loader())
    assert exc.value.errno == errno.ENOSPC and str(folder) in str(exc.value)
    assert sorted(epoch1) == ["best.ckpt", "last.ckpt"]
    assert snapshot(folder) == epoch1, "a checkpoint changed or a partial file was left"
    for name in epoch1:
        assert_loadable(folder / name, 0)


def test_full_disk_while_moving_from_the_temp_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Lightning writes the checkpoint in the system temp folder and moves it into place; across file
    systems that move is a copy over the destination. With the copy cut short by a full disk, the old
    checkpoint must survive (the plain ModelCheckpoint truncates it)."""
    import fsspec.implementations.local as local

    trainer, cb = fit(tmp_path, 1)
    last = Path(cb.last_model_path)
    before = snapshot(last.parent)

    def move_across_devices(src, dst, *args, **kwargs):
        with open(src, "rb") as s, open(dst, "wb") as d:
            d.write(s.read()[:200])
        raise enospc()

    monkeypatch.setattr(local.shutil, "move", move_across_devices)
    with pytest.raises(DiskFullError) as exc:
        cb._save_checkpoint(trainer, str(last))
    assert_disk_full(exc, last)
    assert snapshot(last.parent) == before
    assert not partial_path(last).exists()
    assert_loadable(last, 0)


def test_a_partial_checkpoint_left_by_a_kill_is_ignored_and_replaced(tmp_path: Path) -> None:
    trainer, cb = fit(tmp_path, 1)
    last = Path(cb.last_model_path)
    stale = partial_path(last)
    stale.write_bytes(last.read_bytes()[:100])  # a save killed mid-write
    assert not cb._find_last_checkpoints(trainer) - {str(last)}, "ckpt_path=last could pick the partial file"
    cb._save_checkpoint(trainer, str(last))
    assert not stale.exists()
    assert_loadable(last, trainer.current_epoch)  # the new save, complete


def test_default_callbacks_config_uses_the_atomic_checkpoint(tmp_path: Path) -> None:
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from forcevision.utils.paths import config_dir

    node = OmegaConf.load(config_dir() / "callbacks" / "default.yaml").model_checkpoint
    node.dirpath = str(tmp_path)
    cb = instantiate(node)
    assert isinstance(cb, AtomicModelCheckpoint) and cb.monitor == "val/mae"
