"""The recording store: one folder of memory-mappable .npy arrays plus meta.json per recording."""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from forcevision.data.recording import Intrinsics, Recording
from forcevision.utils.outputs import disk_full_names, json_safe

SCHEMA_VERSION = 1
META_FILE = "meta.json"
#: array name → (dtype, ndim); frame i of every array belongs to the same instant
ARRAYS: dict[str, tuple[type, int]] = {
    "rgb": (np.uint8, 4),
    "depth": (np.uint16, 3),
    "force": (np.float32, 2),
    "t": (np.int64, 1),
}
OPTIONAL_ARRAYS: dict[str, tuple[type, int]] = {"state": (np.float32, 2)}
#: keys of Recording.meta that are also promoted to the top level of meta.json
PROMOTED_META = ("view", "specimen", "source", "sync")


class StoreError(ValueError):
    """A store folder is missing, incomplete, corrupt or of another schema; the message names the file."""


def _meta_document(rec: Recording) -> dict[str, Any]:
    meta = dict(rec.meta)
    doc: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "name": rec.name,
        "n_frames": len(rec),
        "intrinsics": {
            "fx": float(rec.intrinsics.fx),
            "fy": float(rec.intrinsics.fy),
            "cx": float(rec.intrinsics.cx),
            "cy": float(rec.intrinsics.cy),
        },
        "depth_scale": float(rec.depth_scale),
        "force_axis": int(rec.force_axis),
    }
    for key in PROMOTED_META:
        doc[key] = meta.get(key)
    doc["arrays"] = {
        key: {"dtype": np.dtype(dt).name, "shape": list(getattr(rec, key).shape)}
        for key, (dt, _) in {**ARRAYS, **OPTIONAL_ARRAYS}.items()
        if getattr(rec, key) is not None
    }
    doc["meta"] = meta
    return json_safe(doc)


def _check_shapes(rec: Recording) -> None:
    for key, (_, ndim) in {**ARRAYS, **OPTIONAL_ARRAYS}.items():
        arr = getattr(rec, key)
        if arr is None:
            continue
        if arr.ndim != ndim:
            raise ValueError(f"recording '{rec.name}': {key} must have {ndim} dims, got shape {arr.shape}")
    if rec.rgb.shape[-1] != 3:
        raise ValueError(f"recording '{rec.name}': rgb must be [T,H,W,3], got {rec.rgb.shape}")
    if rec.force.shape[-1] != 3:
        raise ValueError(f"recording '{rec.name}': force must be [T,3], got {rec.force.shape}")
    if rec.state is not None and len(rec.state) != len(rec):
        raise ValueError(f"recording '{rec.name}': state has {len(rec.state)} frames, force has {len(rec)}")


def is_store(folder: str | os.PathLike[str]) -> bool:
    """True if ``folder`` holds a meta.json with a schema_version (a store, possibly of another version)."""
    path = Path(folder) / META_FILE
    if not path.is_file():
        return False
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and "schema_version" in doc


def _replaceable(folder: Path) -> bool:
    return folder.is_dir() and (is_store(folder) or not any(folder.iterdir()))


def write_store(recording: Recording, out_dir: str | os.PathLike[str]) -> Path:
    """Write ``recording`` as a store at ``out_dir`` atomically (temp sibling + rename); byte-reproducible.

    An existing store (or empty folder) at ``out_dir`` is replaced only once the new one is complete;
    any other existing path is refused, so a typo cannot delete a folder of data.
    """
    out = Path(out_dir)
    _check_shapes(recording)
    if out.exists() and not _replaceable(out):
        raise StoreError(f"{out} exists and is not a recording store; refusing to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    with disk_full_names(out, "recording store"):
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
        try:
            tmp.chmod(0o755)  # mkdtemp makes 0700; a store is an ordinary data folder
            for key, (dtype, _) in {**ARRAYS, **OPTIONAL_ARRAYS}.items():
                arr = getattr(recording, key)
                if arr is None:
                    continue
                np.save(tmp / f"{key}.npy", np.ascontiguousarray(np.asarray(arr).astype(dtype, copy=False)))
            text = json.dumps(_meta_document(recording), indent=2, allow_nan=False) + "\n"
            (tmp / META_FILE).write_text(text, encoding="utf-8")
            if out.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
                os.rename(out, old / "store")
                try:
                    os.rename(tmp, out)
                except BaseException:
                    os.rename(old / "store", out)
                    raise
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.rename(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return out


def _load_array(folder: Path, key: str, dtype: type, ndim: int, mmap: bool) -> np.ndarray:
    path = folder / f"{key}.npy"
    if not path.is_file():
        raise StoreError(f"store {folder}: missing file {path.name}")
    try:
        arr = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - a damaged .npy header surfaces as ValueError, EOFError,
        # SyntaxError, tokenize.TokenError…; only the load is inside, so each one means a corrupt file
        raise StoreError(f"store {folder}: corrupt file {path.name} ({exc})") from None
    if arr.dtype != np.dtype(dtype) or arr.ndim != ndim:
        raise StoreError(
            f"store {folder}: {path.name} must be {np.dtype(dtype).name} with {ndim} dims, "
            f"got {arr.dtype} {arr.shape}"
        )
    return arr


def read_meta(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """The parsed meta.json of a store, checked for schema_version; errors name the folder and file."""
    folder = Path(folder)
    if not folder.is_dir():
        raise StoreError(f"store {folder}: not a folder")
    path = folder / META_FILE
    if not path.is_file():
        raise StoreError(f"store {folder}: missing file {META_FILE}")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise StoreError(f"store {folder}: corrupt file {META_FILE} ({exc})") from None
    if not isinstance(doc, dict):
        raise StoreError(f"store {folder}: {META_FILE} must hold a JSON object")
    version = doc.get("schema_version")
    if version != SCHEMA_VERSION:
        raise StoreError(
            f"store {folder}: {META_FILE} has schema_version {version!r}; this version reads {SCHEMA_VERSION}"
        )
    for key in ("name", "intrinsics", "depth_scale", "force_axis"):
        if key not in doc:
            raise StoreError(f"store {folder}: {META_FILE} has no key '{key}'")
    return doc


def _check_loaded_shapes(folder: Path, doc: dict[str, Any], arrays: dict[str, np.ndarray | None]) -> None:
    """Each array has the shape meta.json records for it (a damaged .npy header can describe a smaller
    array that still loads), and rgb and force end in 3 channels."""
    recorded = doc.get("arrays") if isinstance(doc.get("arrays"), dict) else {}
    for key, arr in arrays.items():
        entry = recorded.get(key)
        want = entry.get("shape") if isinstance(entry, dict) else None
        if arr is not None and want is not None and list(arr.shape) != want:
            raise StoreError(
                f"store {folder}: {key}.npy has shape {list(arr.shape)}, inconsistent with {META_FILE} ({want})"
            )
    for key in ("rgb", "force"):
        if arrays[key].shape[-1] != 3:
            raise StoreError(
                f"store {folder}: {key}.npy must have 3 channels last, got shape {arrays[key].shape}"
            )


def open_store(folder: str | os.PathLike[str], mmap: bool = True) -> Recording:
    """Open a store as a Recording; with ``mmap`` the arrays are read-only memory maps (no copy)."""
    folder = Path(folder)
    doc = read_meta(folder)
    arrays = {key: _load_array(folder, key, dt, nd, mmap) for key, (dt, nd) in ARRAYS.items()}
    state = None
    if (folder / "state.npy").exists():
        state = _load_array(folder, "state", *OPTIONAL_ARRAYS["state"], mmap)
    _check_loaded_shapes(folder, doc, {**arrays, "state": state})
    try:
        k = doc["intrinsics"]
        intr = Intrinsics(float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]))
        rec = Recording(
            name=str(doc["name"]),
            intrinsics=intr,
            depth_scale=float(doc["depth_scale"]),
            force_axis=int(doc["force_axis"]),
            state=state,
            meta=dict(doc.get("meta") or {}),
            **arrays,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise StoreError(f"store {folder}: inconsistent {META_FILE} or arrays ({exc})") from None
    geometry = (rec.depth_scale, intr.fx, intr.fy, intr.cx, intr.cy)
    if rec.force_axis not in (0, 1, 2) or rec.depth_scale <= 0 or not all(map(math.isfinite, geometry)):
        raise StoreError(
            f"store {folder}: {META_FILE} needs force_axis 0, 1 or 2, depth_scale > 0 and finite intrinsics; "
            f"got force_axis {rec.force_axis}, depth_scale {rec.depth_scale}, intrinsics {k}"
        )
    if state is not None and len(state) != len(rec):
        raise StoreError(f"store {folder}: state.npy has {len(state)} frames, force.npy has {len(rec)}")
    return rec
