"""Staged training's feature cache: frozen encoders run once per frame, heads train on the result.

The reference code encoded every frame once per window (15×); here each needed frame is encoded
exactly once and windows index into per-recording feature arrays.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from forcevision.data.datasets import FrameDataset
from forcevision.data.deformation import REST_INPUTS, rest_fingerprint
from forcevision.data.frames import PointCloudSpec
from forcevision.data.recording import Recording
from forcevision.data.sharding import Shard, exchange
from forcevision.models.estimator import ForceEstimator
from forcevision.utils.outputs import disk_full_names, sibling_tempfile
from forcevision.utils.precision import canonical_precision, resolve_precision, torch_precision
from forcevision.utils.progress import progress_bar

log = logging.getLogger(__name__)


def uses_rest_depth(input_key: str, points: PointCloudSpec) -> bool:
    """Whether an encoder's input is computed from the recording's rest state (its rest depth, or for
    ``rgb_change`` its rest image): such features are cached per rest state."""
    return input_key in REST_INPUTS or (input_key == "points" and points.displacement)


def resolve_device(device: str) -> torch.device:
    """``auto`` → CUDA when available, else CPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def extract_precision(extract: Mapping[str, Any], fallback: str | None = None) -> str:
    """The precision an ``extract`` config asks for, resolved for its device (``auto`` → bf16 only where
    native): what the cache key and the checkpoint record. A null ``precision`` is ``fallback`` (the
    checkpoint's, for evaluation). ``int8`` passes through: the caller quantises the image encoders
    (forcevision.inference.int8_slots) and hands them to :func:`extract_features` as ``replacements``."""
    value = extract.get("precision") or fallback
    device = resolve_device(str(extract.get("device") or "auto"))
    return resolve_precision(value, device, key="extract.precision")


def _hash_arrays(h: hashlib._Hash, *arrays: np.ndarray) -> None:
    for arr in arrays:
        a = np.ascontiguousarray(arr)
        h.update(str((a.dtype.str, a.shape)).encode())
        if a.size:  # an RGB-only recording's depth is [T, 0, 0]: a zero-size view cannot be cast
            h.update(memoryview(a).cast("B"))


def recording_fingerprint(recording: Recording) -> str:
    """A content hash of a recording (stamps, force, a sample of frames, state, geometry, hand-eye pose) for
    cache keys."""
    h = hashlib.blake2b(digest_size=12)
    h.update(
        json.dumps(
            [
                recording.name,
                len(recording),
                recording.depth_scale,
                list(asdict(recording.intrinsics).values()),
                # repaired depth glitches (data/quality.py): frames the sampled hash below may not see
                *(
                    [f"depth_glitches_repaired:{recording.meta['depth_glitches_repaired']}"]
                    if recording.meta.get("depth_glitches_repaired")
                    else []
                ),
                # indentation features read the hand-eye pose: another calibration, other features
                (recording.meta or {}).get("camera_from_specimen"),
            ],
            default=lambda value: np.asarray(value).tolist(),  # a pose given as numpy arrays
        ).encode()
    )
    step = max(1, len(recording) // 16)
    _hash_arrays(h, recording.t, recording.force, recording.rgb[::step], recording.depth[::step])
    if recording.state is not None:  # state and indentation features read all of it
        _hash_arrays(h, recording.state)
    return h.hexdigest()


def weights_fingerprint(module: torch.nn.Module) -> str:
    """A hash of every parameter and buffer (so a change of weights never reuses stale features)."""
    h = hashlib.blake2b(digest_size=12)
    for name, tensor in sorted(module.state_dict().items()):
        h.update(name.encode())
        t = tensor.detach().cpu().contiguous()
        h.update(str((t.dtype, tuple(t.shape))).encode())
        if t.numel():
            # reshape(-1): a "contiguous" tensor with size-1 dims (e.g. channels_last 1×1 convs) may
            # still carry odd strides there, which the byte view rejects
            h.update(memoryview(t.reshape(-1).view(torch.uint8).numpy()).cast("B"))
    return h.hexdigest()


class FeatureCache:
    """Per-frame features on disk: ``<root>/<encoder key>/<recording fingerprint>.npy`` ([T, D], NaN = absent).

    The encoder key covers the component config, the weights, the input preparation (point-cloud
    spec for ``points``) and the precision, so runs and sweeps that share an encoder share its
    features, and anything that would change them gets a new key.
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)

    @staticmethod
    def encoder_key(
        config: dict,
        encoder: torch.nn.Module,
        points: PointCloudSpec,
        precision: str,
        quantised: str | None = None,
    ) -> str:
        """The cache key of one encoder slot; ``quantised``: the key of the int8 graph that encodes it
        (which covers its calibration frames and options), the precision is then ``int8``."""
        spec = {
            "config": config,
            "weights": weights_fingerprint(encoder),
            "precision": "int8" if quantised else canonical_precision(precision),
            "points": asdict(points) if getattr(encoder, "input_key", "") == "points" else None,
        }
        if quantised:
            spec["int8"] = quantised
        input_spec = getattr(encoder, "input_spec", None)  # preprocessing that travels with the weights
        if input_spec is not None:
            spec["input"] = input_spec
        name = str(config.get("name", "encoder"))
        return (
            f"{name}-{hashlib.blake2b(json.dumps(spec, sort_keys=True).encode(), digest_size=10).hexdigest()}"
        )

    def path(self, key: str, recording: Recording, uses_rest: bool = False) -> Path:
        """Where one recording's features for one encoder key live (inputs read from the rest depth:
        also per rest depth)."""
        rest = rest_fingerprint(recording) if uses_rest else ""
        return self.root / key / f"{recording_fingerprint(recording)}{'-' + rest if rest else ''}.npy"

    def load(self, path: Path, n_frames: int, dim: int) -> np.ndarray | None:
        """The cached array, or None when absent, unreadable or of another shape (then it is recomputed).

        Only complete entries carry this name: ``save`` writes a dot-named temporary sibling and renames it,
        so a write cut short (a kill, a full disk) is never read as an entry.
        """
        if not path.is_file():
            return None
        try:
            arr = np.load(path, allow_pickle=False)
        except Exception:  # noqa: BLE001 - a damaged file (EOFError, ValueError, SyntaxError…) is a cache miss
            return None
        return arr if arr.shape == (n_frames, dim) and arr.dtype == np.float32 else None

    def save(self, path: Path, array: np.ndarray) -> None:
        """Write atomically (temporary name, then rename); a full disk raises DiskFullError naming ``path``
        and leaves the previous entry, if any, as it was."""
        path.parent.mkdir(parents=True, exist_ok=True)
        with disk_full_names(path, "feature cache entry"):
            fd, tmp = sibling_tempfile(path, suffix=".npy")
            try:
                with os.fdopen(fd, "wb") as fh:
                    np.save(fh, array)
                os.replace(tmp, path)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise


@torch.no_grad()
def _encode(
    encoder: torch.nn.Module,
    recordings: Sequence[Recording],
    frames: dict[int, np.ndarray],
    points: PointCloudSpec,
    into: dict[int, np.ndarray],
    dev: torch.device,
    batch_size: int,
    precision: str,
    num_workers: int,
    label: str,
    progress: bool,
) -> None:
    dataset = FrameDataset(recordings, frames, [encoder.input_key], points)
    if len(dataset) == 0:
        return
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers)
    autocast = (
        torch.autocast(device_type=dev.type, dtype=torch.bfloat16)
        if canonical_precision(precision) == "bf16"
        else contextlib.nullcontext()
    )
    with progress_bar(len(dataset), f"{label}: encoding frames", enabled=progress) as bar:
        for batch in loader:
            recs = batch["recording"].numpy()
            fr = batch["frame"].numpy()
            with autocast:
                feats = encoder(batch[encoder.input_key].to(dev)).float().cpu().numpy()
            for r in np.unique(recs):
                sel = recs == r
                into[int(r)][fr[sel]] = feats[sel]
            bar(len(recs))


def extract_features(
    estimator: ForceEstimator,
    recordings: Sequence[Recording],
    frames: dict[int, np.ndarray],
    points: PointCloudSpec,
    batch_size: int = 8,
    device: str = "auto",
    precision: str = "32",
    num_workers: int = 0,
    progress: bool = True,
    cache: FeatureCache | None = None,
    shard: Shard | None = None,
    replacements: Mapping[str, Any] | None = None,
) -> list[dict[str, np.ndarray]]:
    """Features of the given frames for every encoder slot, as ``[T, D]`` float32 arrays per recording.

    Each frame is encoded at most once; with a ``cache``, frames already on disk are not encoded at
    all. Frames not asked for stay NaN, so an indexing mistake cannot silently read another frame's
    features. Encoders run in eval mode under ``torch.no_grad``; ``precision="bf16"`` uses autocast, and
    ``"auto"`` is bf16 where the device computes it natively, else fp32 (the cache key holds the resolved one).
    With a ``shard`` of several ranks and a ``cache`` shared by them, this rank encodes only its share of
    the missing frames and reads the others' from the cache (forcevision/data/sharding.py).
    ``replacements`` maps slots to runners that encode them instead of the slot's encoder, on the CPU
    (int8 graphs: forcevision.inference.int8_slots.quantize_slots); their ``cache_token`` keys the cache.
    """
    dev = resolve_device(device)
    precision = torch_precision(precision, dev, key="extract.precision")  # the cache keys the resolved one
    out: list[dict[str, np.ndarray]] = [{} for _ in recordings]
    for slot, enc in estimator.encoder_slots().items():
        dim = int(enc.out_dim)
        full: dict[int, np.ndarray] = {}
        paths: dict[int, Path] = {}
        runner = (replacements or {}).get(slot)
        token = str(runner.cache_token) if runner is not None else None
        key = (
            cache.encoder_key(estimator.encoder_configs[slot], enc, points, precision, token) if cache else ""
        )
        for rec in frames:
            cached = None
            if cache is not None:
                paths[rec] = cache.path(key, recordings[rec], uses_rest_depth(enc.input_key, points))
                cached = cache.load(paths[rec], len(recordings[rec]), dim)
            full[rec] = (
                cached if cached is not None else np.full((len(recordings[rec]), dim), np.nan, np.float32)
            )
        missing = {rec: idx[np.isnan(full[rec][idx, 0])] for rec, idx in frames.items()}
        sharing = shard is not None and shard.world > 1 and cache is not None
        todo = {rec: shard.share(idx) for rec, idx in missing.items()} if sharing else missing
        if sharing and any(len(idx) for idx in missing.values()):
            log.info(
                "feature cache [%s]: rank %d of %d encodes %d of %d missing frames",
                slot,
                shard.rank,
                shard.world,
                sum(len(i) for i in todo.values()),
                sum(len(i) for i in missing.values()),
            )
        if runner is not None:  # an int8 graph in onnxruntime: CPU in, CPU out
            cpu = torch.device("cpu")
            _encode(
                runner, recordings, todo, points, full, cpu, batch_size, "32", num_workers, slot, progress
            )
        else:
            was_training, was_device = enc.training, next(enc.parameters(), torch.empty(0)).device
            try:
                enc.to(dev).eval()
                _encode(
                    enc,
                    recordings,
                    todo,
                    points,
                    full,
                    dev,
                    batch_size,
                    precision,
                    num_workers,
                    slot,
                    progress,
                )
            finally:
                enc.to(was_device).train(was_training)
        if sharing:  # the other ranks' shares, through the shared cache
            complete = exchange(shard, {paths[rec]: (full[rec], missing[rec]) for rec in frames}, cache.save)
            full = {rec: complete[paths[rec]] for rec in frames}
        for rec, idx in frames.items():
            if cache is not None and len(missing[rec]) and not sharing:
                cache.save(paths[rec], full[rec])
            arr = np.full((len(recordings[rec]), dim), np.nan, np.float32)
            arr[idx] = full[rec][idx]
            for r in range(len(recordings)):
                out[r].setdefault(slot, np.full((len(recordings[r]), dim), np.nan, np.float32))
            out[rec][slot] = arr
    return out


def feature_statistics(
    features: Sequence[dict[str, np.ndarray]], frames: dict[int, np.ndarray]
) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """Per-slot mean and std over the given (training) frames, for the estimator's standardisers."""
    slots = features[0].keys() if features else []
    stats = {}
    for slot in slots:
        stacked = np.concatenate([features[r][slot][idx] for r, idx in frames.items()])
        stats[slot] = (torch.from_numpy(stacked.mean(0)), torch.from_numpy(stacked.std(0)))
    return stats
