"""The recording store: round trip, byte-identical rewrites, atomic replacement, and open errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from forcevision.data import store as store_mod
from forcevision.data.loading import load_recordings
from forcevision.data.recording import Intrinsics, Recording
from forcevision.data.store import StoreError, is_store, open_store, write_store


def make_rec(n: int = 6, state: bool = True, seed: int = 0) -> Recording:
    rng = np.random.default_rng(seed)
    return Recording(
        name="r1",
        rgb=rng.integers(0, 256, (n, 8, 10, 3), dtype=np.uint8),
        depth=rng.integers(0, 2000, (n, 5, 7), dtype=np.uint16),
        force=rng.normal(size=(n, 3)).astype(np.float32),
        t=np.arange(n, dtype=np.int64) * 33_000_000,
        intrinsics=Intrinsics(500.0, 501.0, 3.5, 2.5),
        depth_scale=0.0005,
        force_axis=1,
        state=rng.normal(size=(n, 4)).astype(np.float32) if state else None,
        meta={"source": "/x", "format": "test", "view": "top", "specimen": "liver", "sync": {"method": "x"}},
    )


def files_of(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_round_trip(tmp_path: Path) -> None:
    rec = make_rec()
    out = write_store(rec, tmp_path / "s")
    assert is_store(out)
    assert {p.name for p in out.iterdir()} == {
        "rgb.npy",
        "depth.npy",
        "force.npy",
        "t.npy",
        "state.npy",
        "meta.json",
    }
    got = open_store(out)
    for key in ("rgb", "depth", "force", "t", "state"):
        a = getattr(got, key)
        assert isinstance(a, np.memmap) and not a.flags.writeable
        np.testing.assert_array_equal(a, getattr(rec, key))
        assert a.dtype == getattr(rec, key).dtype
    assert got.name == rec.name and got.intrinsics == rec.intrinsics
    assert got.depth_scale == rec.depth_scale and got.force_axis == 1
    assert got.meta == rec.meta
    doc = json.loads((out / "meta.json").read_text())
    assert doc["schema_version"] == 1 and doc["view"] == "top" and doc["specimen"] == "liver"
    assert doc["intrinsics"] == {"fx": 500.0, "fy": 501.0, "cx": 3.5, "cy": 2.5}
    loaded = open_store(out, mmap=False)
    assert not isinstance(loaded.rgb, np.memmap)


def test_rewrite_is_byte_identical_and_replaces(tmp_path: Path) -> None:
    out = tmp_path / "s"
    write_store(make_rec(state=False), out)
    first = files_of(out)
    write_store(open_store(out), out)  # from its own memory maps, onto itself
    assert files_of(out) == first
    write_store(make_rec(n=3, seed=1), out)
    assert len(open_store(out)) == 3 and (out / "state.npy").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["s"]


def test_failed_write_leaves_previous_store(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "s"
    write_store(make_rec(), out)
    before = files_of(out)
    calls = {"n": 0}
    real_save = np.save

    def failing_save(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full (simulated)")
        return real_save(*args, **kwargs)

    monkeypatch.setattr(store_mod.np, "save", failing_save)
    with pytest.raises(OSError, match="simulated"):
        write_store(make_rec(seed=5), out)
    assert files_of(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["s"]
    with pytest.raises(OSError, match="simulated"):
        calls["n"] = 0
        write_store(make_rec(), tmp_path / "fresh")
    assert [p.name for p in tmp_path.iterdir()] == ["s"]


def test_refuses_to_replace_non_store(tmp_path: Path) -> None:
    folder = tmp_path / "data"
    folder.mkdir()
    (folder / "precious.txt").write_text("x")
    with pytest.raises(StoreError, match="not a recording store"):
        write_store(make_rec(), folder)
    assert (folder / "precious.txt").exists()


def test_open_errors(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="not a folder"):
        open_store(tmp_path / "nope")
    out = write_store(make_rec(), tmp_path / "s")
    (out / "depth.npy").unlink()
    with pytest.raises(StoreError, match=r"s: missing file depth.npy"):
        open_store(out)
    out = write_store(make_rec(), tmp_path / "s")
    data = (out / "rgb.npy").read_bytes()
    (out / "rgb.npy").write_bytes(data[: len(data) // 2])
    with pytest.raises(StoreError, match="corrupt file rgb.npy"):
        open_store(out)
    out = write_store(make_rec(), tmp_path / "s")
    np.save(out / "force.npy", np.zeros((6, 3), dtype=np.float64))
    with pytest.raises(StoreError, match="force.npy must be float32"):
        open_store(out)
    out = write_store(make_rec(), tmp_path / "s")
    np.save(out / "t.npy", np.zeros(4, dtype=np.int64))
    with pytest.raises(StoreError, match="inconsistent"):
        open_store(out)
    out = write_store(make_rec(), tmp_path / "s")
    doc = json.loads((out / "meta.json").read_text())
    doc["schema_version"] = 2
    (out / "meta.json").write_text(json.dumps(doc))
    with pytest.raises(StoreError, match="schema_version 2"):
        open_store(out)
    (out / "meta.json").write_text("{not json")
    assert not is_store(out)
    with pytest.raises(StoreError, match="corrupt file meta.json"):
        open_store(out)
    (out / "meta.json").unlink()
    with pytest.raises(StoreError, match="missing file meta.json"):
        open_store(out)


def test_load_recordings_auto_finds_stores(tmp_path: Path) -> None:
    write_store(make_rec(), tmp_path / "a")
    write_store(make_rec(n=4, seed=2), tmp_path / "b")
    recs = load_recordings({"root": str(tmp_path), "format": "auto"})
    assert [len(r) for r in recs] == [6, 4]
    one = load_recordings({"root": str(tmp_path / "a"), "format": "store"})
    assert len(one) == 1 and isinstance(one[0].rgb, np.memmap)
    with pytest.raises(ValueError, match="no recording in a known layout"):
        load_recordings({"root": str(tmp_path / "a"), "format": "gao2018"})
