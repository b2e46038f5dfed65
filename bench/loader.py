"""Loader throughput vs what the staged temporal-head training step consumes, measured side by side.

(a) windows/s of WindowDataset + DataLoader from raw frames (rgb + 2048 stride-sampled points, 15-frame
windows) of a store (the shared Gao sample ingested, else a generated recording); (b) windows/s from the
feature cache (rgb 4096-d + points 512-d per frame, as staged training serves them); (c) windows/s of the
staged step (ForceLitModule with the RPC-TCN head on cached features: forward + backward + Adam step).
Exits 1 if (b)/(c) < 5:
    python bench/loader.py [--batch 32] [--repeats 5] [--batches 8] [--source DIR]
The sample's folder is ``conf/bench.yaml``'s ``source`` unless ``--source`` names another.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

os.environ.setdefault("FORCEVISION_OFFLINE", "1")
warnings.filterwarnings("ignore")

from forcevision.benchmarks.inputs import RPCTCN, default_source, resolve_source  # noqa: E402
from forcevision.benchmarks.machine import elapsed_s, machine_line, median_of  # noqa: E402
from forcevision.data.datasets import WindowDataset, collate_windows  # noqa: E402
from forcevision.data.frames import PointCloudSpec  # noqa: E402
from forcevision.data.recording import Intrinsics, Recording  # noqa: E402
from forcevision.data.windows import WindowSpec  # noqa: E402

FEATURE_DIMS = {"rgb": 4096, "points": 512}
LOOK = 7  # the paper's centred 15-frame window


def generated_recording(n: int = 300, seed: int = 0) -> Recording:
    """A recording of ``n`` frames of 224×224 RGB and 151×151 depth, made with numpy."""
    rng = np.random.default_rng(seed)
    depth = 700 + rng.integers(0, 300, (n, 151, 151), dtype=np.uint16)
    return Recording(
        name="generated",
        rgb=rng.integers(0, 256, (n, 224, 224, 3), dtype=np.uint8),
        depth=depth.astype(np.uint16),
        force=rng.normal(size=(n, 3)).astype(np.float32),
        t=np.arange(n, dtype=np.int64) * 33_333_333,
        intrinsics=Intrinsics(582.62, 582.69, 313.04, 238.44),
    )


def sample_store(tmp: Path, source: str | Path | None = None) -> tuple[Recording, str]:
    """The ``source`` recording (gao2018 layout) ingested to a store (memory-mapped), else a generated store;
    and a label. ``source`` None: ``conf/bench.yaml``'s (the shared Gao sample)."""
    from forcevision.data.store import open_store, write_store

    sample = resolve_source(source if source is not None else default_source())
    if sample is not None:
        from forcevision.data.ingest import ingest

        out, _ = ingest("gao2018", sample.resolve(), tmp / "store", show=False)
        return open_store(out), f"{sample.name} store ({len(open_store(out))} frames)"
    rec = generated_recording()
    return open_store(write_store(rec, tmp / "store")), f"generated store ({len(rec)} frames)"


def cached_features(n: int, dims: dict[str, int] = FEATURE_DIMS, seed: int = 0) -> dict[str, np.ndarray]:
    """Per-frame float32 features [n, D] per slot, shaped like extract_features' output."""
    rng = np.random.default_rng(seed)
    return {slot: rng.standard_normal((n, d), dtype=np.float32) for slot, d in dims.items()}


def _windows_per_s(loader: DataLoader, batches: int, repeats: int) -> float:
    """Median windows/s over ``repeats`` passes of the first ``batches`` batches of ``loader``."""

    def one_pass() -> float:
        n, start = 0, time.perf_counter()
        for i, batch in enumerate(loader):
            n += len(batch["force"])
            if i + 1 >= batches:
                break
        return n / (time.perf_counter() - start)

    return median_of(one_pass, repeats)


def raw_rate(rec: Recording, batch: int, batches: int, repeats: int) -> float:
    """(a) windows/s from raw frames: rgb + 2048 stride-sampled points per frame, 15-frame windows."""
    targets = [(0, np.arange(LOOK, len(rec) - LOOK))]
    ds = WindowDataset(
        [rec], targets, WindowSpec(LOOK, LOOK), keys=("rgb", "points"), points=PointCloudSpec(n=2048)
    )
    return _windows_per_s(DataLoader(ds, batch_size=batch, shuffle=True), batches, repeats)


def cache_dataset(rec: Recording, features: dict[str, np.ndarray]) -> WindowDataset:
    """Windows of every full target of ``rec`` served from cached features."""
    targets = [(0, np.arange(LOOK, len(rec) - LOOK))]
    return WindowDataset([rec], targets, WindowSpec(LOOK, LOOK), features=[features])


def cache_rate(ds: WindowDataset, batch: int, batches: int, repeats: int) -> float:
    """(b) windows/s from the feature cache (the staged loader: shuffled, no workers, as ForceDataModule)."""
    return _windows_per_s(DataLoader(ds, batch_size=batch, shuffle=True), batches, repeats)


def head_step(model: dict | None = None) -> tuple[Callable[[dict], None], torch.nn.Module]:
    """One staged training step (frozen encoders): training_step, backward, Adam step, zero_grad."""
    from forcevision.lit.module import ForceLitModule

    module = ForceLitModule(model=model or RPCTCN, optim={"name": "adam", "lr": 1e-3, "scheduler": "none"})
    module.estimator.encoders.requires_grad_(False)
    module.train()
    opt = module.configure_optimizers()

    def step(batch: dict) -> None:
        loss = module.training_step(batch, 0)
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    return step, module


def _step_pass(step: Callable[[dict], None], batches: Sequence[dict]) -> float:
    """Windows/s of one pass of ``step`` over ``batches``."""

    def every_batch() -> None:
        for b in batches:
            step(b)

    return sum(len(b["force"]) for b in batches) / elapsed_s(every_batch)


def step_rate(step: Callable[[dict], None], batches: Sequence[dict], repeats: int) -> float:
    """(c) windows/s the step consumes on pre-collated batches (median of ``repeats`` passes, one warm-up)."""
    step(batches[0])
    return median_of(lambda: _step_pass(step, batches), repeats)


def datamodule_loader(ds: WindowDataset, batch: int) -> DataLoader:
    """The staged-training loader ForceDataModule builds over ``ds``'s recordings and features."""
    from forcevision.lit.datamodule import ForceDataModule

    dm = ForceDataModule({"batch_size": batch}, LOOK, LOOK, ("points", "rgb"), recordings=list(ds.recordings))
    dm.splits = {"train": [(0, np.asarray([f for _, f in ds.items]))], "val": [], "test": []}
    dm.use_features(list(ds.features or []))
    return dm.loader("train", shuffle=True)


def cache_vs_step(
    ds: WindowDataset, step: Callable[[dict], None], batch: int, batches: int, rounds: int
) -> dict[str, float]:
    """Median windows/s of (b) the cache loader (ForceDataModule's; one with collate_windows) and (c) the
    step, passes interleaved so all see the same load on a shared machine; the step runs on loader batches."""
    loaders = {
        "default": datamodule_loader(ds, batch),
        "numpy": DataLoader(ds, batch_size=batch, shuffle=True, collate_fn=collate_windows),
    }
    pre = [b for _, b in zip(range(batches), loaders["default"], strict=False)]
    step(pre[0])  # warm-up
    rates: dict[str, list[float]] = {"default": [], "numpy": [], "step": []}
    for _ in range(rounds):
        for name, loader in loaders.items():
            rates[name].append(_windows_per_s(loader, batches, 1))
        rates["step"].append(_step_pass(step, pre))
    return {name: statistics.median(r) for name, r in rates.items()}


def main(argv: Sequence[str] | None = None) -> int:
    """Measure (a), (b), (c); print a markdown table and ratios; return 1 if (b) is < 5× (c)."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batches", type=int, default=8, help="batches per timed pass")
    parser.add_argument(
        "--source", default=None, help="a gao2018 recording folder (default: bench.yaml's source)"
    )
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="fv-bench-loader-") as tmp:
        rec, label = sample_store(Path(tmp), args.source)
        a = raw_rate(rec, args.batch, max(2, args.batches // 2), args.repeats)
        ds = cache_dataset(rec, cached_features(len(rec)))
        step, _ = head_step()
        rates = cache_vs_step(ds, step, args.batch, args.batches, args.repeats)
    b, b_np, c = rates["default"], rates["numpy"], rates["step"]
    print(machine_line())
    print(
        f"data: {label}; batch {args.batch}; torch threads {torch.get_num_threads()}; "
        f"medians of {args.repeats} passes of {args.batches} batches ((b), (c) interleaved)\n"
    )
    print("| what | windows/s |\n| --- | --- |")
    print(f"| (a) raw frames → rgb + 2048 points, 15-frame windows | {a:.0f} |")
    print(f"| (b) feature cache (rgb 4096-d + points 512-d), ForceDataModule loader | {b:.0f} |")
    print(f"| (b') feature cache, DataLoader(collate_fn=collate_windows) | {b_np:.0f} |")
    print(f"| (c) staged RPC-TCN head step (fwd + bwd + Adam) | {c:.0f} |")
    print(
        f"\n(b)/(c) = {b / c:.1f}×  (needs ≥ 5)   (b')/(c) = {b_np / c:.1f}×   "
        f"(a)/(c) = {a / c:.2f}×  (for information)"
    )
    return 0 if b / c >= 5 else 1


if __name__ == "__main__":
    sys.exit(main())
