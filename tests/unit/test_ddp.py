"""trainer=ddp: multi-process training through Lightning, its synced metrics, once-only evaluation and the
feature cache built by every rank (each its share). docs/scale-out.md quotes what these tests measure."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from forcevision.config.components import to_container
from forcevision.data.features import FeatureCache, extract_features
from forcevision.data.frames import PointCloudSpec
from forcevision.data.sharding import TIMEOUT_ENV, Shard, ShardTimeoutError, timeout_s
from forcevision.lit.ddp import EpochShuffleShare, rank_of, unrepeated_share
from forcevision.lit.sampling import EpochShuffle
from forcevision.models.base import Encoder
from forcevision.models.estimator import ForceEstimator
from forcevision.synth.generate import generate_recordings

REPO = Path(__file__).resolve().parents[2]
DDP = ["trainer=ddp", "trainer.devices=2", "trainer.accelerator=cpu"]
#: tiny data on which a BatchNorm-free head (lstm) trains for real: 32 training windows (a multiple of the
#: global batch of 4), 5 val and 9 test windows (odd: a padding sampler would repeat one on 2 ranks)
TINY = [
    "model=pc_tcn",
    "model/temporal=lstm",
    "debug=fast",
    "data.synthetic.frames=60",
    "data.split.method=random",
    "trainer.fast_dev_run=false",
    "trainer.max_epochs=3",
]


# -- the config ---------------------------------------------------------------------------------------
def test_trainer_ddp_composes_over_the_default_trainer(compose):
    from hydra.utils import instantiate
    from lightning.pytorch.strategies import DDPStrategy

    cfg = compose(["debug=fast", *DDP])
    assert cfg.trainer.strategy == "ddp" and cfg.trainer.num_nodes == 1 and cfg.trainer.devices == 2
    assert cfg.trainer.max_epochs == 40 and cfg.trainer.precision == "32-true"  # from trainer/default.yaml
    trainer = instantiate(cfg.trainer, logger=False, callbacks=[], enable_progress_bar=False)
    assert isinstance(trainer.strategy, DDPStrategy) and trainer.world_size == 2
    assert rank_of(trainer) == Shard(rank=0, world=2)  # Lightning's own ranks; nothing is started here
    assert rank_of(instantiate(compose(["debug=fast"]).trainer, logger=False)) is None  # one process


# -- samplers -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [32, 35])
def test_rank_shares_of_the_training_order_make_the_one_process_batches(n):
    per_rank_batch, world = 2, 2
    for epoch in (0, 1):
        one = EpochShuffle(n, seed=7)
        one.set_epoch(epoch)
        order = list(one)
        shares = [EpochShuffleShare(n, seed=7, rank=r, world=world) for r in range(world)]
        for share in shares:
            share.set_epoch(epoch)
        draws = [list(s) for s in shares]
        assert len({len(d) for d in draws}) == 1 and len(draws[0]) == len(shares[0])  # same steps per rank
        steps = len(draws[0]) // per_rank_batch
        for k in range(steps):  # step k across the ranks = the one-process batch k of world × per-rank size
            together = [i for d in draws for i in d[k * per_rank_batch : (k + 1) * per_rank_batch]]
            batch = order[k * world * per_rank_batch : (k + 1) * world * per_rank_batch]
            if len(batch) == world * per_rank_batch:
                assert sorted(together) == sorted(batch)
        assert set().union(*map(set, draws)) == set(range(n))  # every window; n=35 pads one repeat
        assert sum(map(len, draws)) - n == (-n) % world


def test_validation_shares_hold_each_window_once(compose):
    from types import SimpleNamespace

    assert sorted(i for r in range(2) for i in unrepeated_share(5, r, 2)) == list(range(5))
    from forcevision.lit.datamodule import ForceDataModule

    cfg = compose(
        ["model=pc_tcn", "debug=fast", "data.synthetic.frames=60", "data.split.method=random"]
    )
    dm = ForceDataModule(to_container(cfg.data), 7, 7, ["points"])
    dm.setup()
    n_val = sum(len(i) for _, i in dm.splits["val"])
    seen = []
    for rank in range(2):
        dm.trainer = SimpleNamespace(global_rank=rank, world_size=2)
        seen += [int(i) for i in dm.val_dataloader().sampler]
        assert len(dm.train_dataloader().sampler) == -(-sum(len(i) for _, i in dm.splits["train"]) // 2)
    assert n_val == 5 and sorted(seen) == list(range(n_val))  # 3 + 2 windows, none repeated


# -- torchmetrics across two real processes (gloo) -----------------------------------------------------
def _sync_worker(rank: int, world: int, port: int, out: str) -> None:
    import torch.distributed as dist
    from torchmetrics import MeanMetric

    from forcevision.evaluation.metrics import ForceMetrics, summarise

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    gen = torch.Generator().manual_seed(0)
    ref, pred = torch.randn(5, generator=gen) * 30, torch.randn(5, generator=gen) * 30
    mine = torch.arange(5)[rank::world]  # 3 and 2 windows: uneven, as an unrepeated validation share
    metrics, loss = ForceMetrics(max_abs_force=60.0), MeanMetric()
    metrics.update(pred[mine], ref[mine])
    loss.update(((pred[mine] - ref[mine]) ** 2).mean(), len(mine))
    result = {"summary": summarise(metrics), "loss": float(loss.compute())}
    Path(out, f"{rank}.json").write_text(json.dumps(result))
    dist.destroy_process_group()


def test_force_metrics_sync_across_two_gloo_processes(tmp_path):
    import socket

    from forcevision.evaluation.metrics import evaluate_arrays

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # fork: the workers inherit the imports (spawn re-imports torch per worker: ~30 s here)
    torch.multiprocessing.start_processes(
        _sync_worker, args=(2, port, str(tmp_path)), nprocs=2, join=True, start_method="fork"
    )
    gen = torch.Generator().manual_seed(0)
    ref, pred = torch.randn(5, generator=gen) * 30, torch.randn(5, generator=gen) * 30
    whole = evaluate_arrays(ref.numpy(), pred.numpy(), max_abs_force=60.0)
    for rank in range(2):  # every rank gets the metrics over all five windows, not over its own share
        got = json.loads((tmp_path / f"{rank}.json").read_text())
        for key in ("mae", "rmse", "percent_of_max", "pearson_r"):
            assert got["summary"][key] == pytest.approx(whole[key], rel=1e-5), key
        assert got["summary"]["n"] == 5
        assert [b["n"] for b in got["summary"]["per_bin"]] == [b["n"] for b in whole["per_bin"]]
        assert got["loss"] == pytest.approx(float(((pred - ref) ** 2).mean()), rel=1e-5)


# -- the feature cache, built by two ranks --------------------------------------------------------------
def _estimator(compose) -> tuple[ForceEstimator, PointCloudSpec]:
    cfg = compose(["model=pc_tcn", "debug=fast"])
    return ForceEstimator(**to_container(cfg.model), seed=0), PointCloudSpec.from_config(
        to_container(cfg.data.points)
    )


def _counting(estimator: ForceEstimator) -> list[int]:
    counted = [0]

    def count(module, args):
        if isinstance(module, Encoder):
            counted[0] += int(args[0].shape[0])

    for encoder in estimator.encoders.values():
        encoder.register_forward_pre_hook(count)
    return counted


def test_two_ranks_encode_disjoint_shares_and_both_read_the_whole_cache(compose, tmp_path):
    recordings = generate_recordings(n_recordings=2, frames=24, rgb_size=32, depth_size=24)
    frames = {0: np.arange(2, 20), 1: np.arange(0, 24, 2)}  # 18 + 12 frames
    cache = FeatureCache(tmp_path / "cache")
    results, counts, errors = {}, {}, []

    def rank(r: int) -> None:
        try:
            estimator, points = built[r]
            counted = _counting(estimator)
            results[r] = extract_features(
                estimator,
                recordings,
                frames,
                points,
                progress=False,
                cache=cache,
                shard=Shard(r, 2, timeout_s=60),
            )
            counts[r] = counted[0]
        except BaseException as exc:  # noqa: BLE001 - re-raised by the test below
            errors.append(exc)

    built = {r: _estimator(compose) for r in (0, 1)}  # composing (Hydra's global state) stays on this thread
    threads = [threading.Thread(target=rank, args=(r,)) for r in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors, errors
    assert counts == {0: 9 + 6, 1: 9 + 6}  # each rank encoded its half of each recording's frames, once
    estimator, points = built[0]
    alone = extract_features(estimator, recordings, frames, points, progress=False)  # one process, no cache
    for r in (0, 1):  # both ranks hold every frame's features, equal to one process's
        for rec, idx in frames.items():
            np.testing.assert_allclose(
                results[r][rec]["points"][idx], alone[rec]["points"][idx], rtol=1e-5, atol=1e-6
            )
    entries = sorted(p.name for p in (tmp_path / "cache").rglob("*.npy"))
    assert len(entries) == 2 and not any(".part-" in e for e in entries)  # complete entries, parts removed
    recount = _counting(estimator)  # a later run (any world) reads the complete cache: nothing to encode
    extract_features(estimator, recordings, frames, points, progress=False, cache=cache, shard=Shard(0, 2))
    assert recount[0] == 0


def test_a_rank_left_alone_times_out_with_a_clear_error(compose, tmp_path):
    recordings = generate_recordings(n_recordings=1, frames=16, rgb_size=32, depth_size=24)
    estimator, points = _estimator(compose)
    cache = FeatureCache(tmp_path / "node-local-cache")
    for r, waits_for in ((0, "part files of ranks 1..1"), (1, "rank 0 to merge")):
        with pytest.raises(ShardTimeoutError, match=waits_for) as info:
            extract_features(
                estimator,
                recordings,
                {0: np.arange(16)},
                points,
                progress=False,
                cache=cache,
                shard=Shard(r, 2, timeout_s=0.5, poll_s=0.05),
            )
        assert "paths.cache_dir" in str(info.value) and "node-local-cache" in str(info.value)
        assert "FORCEVISION_SHARD_TIMEOUT_S" in str(info.value)


def test_the_wait_is_set_by_an_environment_variable(monkeypatch):
    monkeypatch.delenv(TIMEOUT_ENV, raising=False)
    assert timeout_s() == 600.0
    monkeypatch.setenv(TIMEOUT_ENV, "1800")
    assert timeout_s() == 1800.0
    for bad in ("soon", "0", "-5"):
        monkeypatch.setenv(TIMEOUT_ENV, bad)
        with pytest.raises(ValueError, match=f"{TIMEOUT_ENV}: expected a positive number of seconds"):
            timeout_s()


# -- evaluation scores each window once --------------------------------------------------------------------
def test_evaluation_scores_every_test_window_exactly_once(compose):
    from forcevision.runner.assemble import assemble
    from forcevision.runner.evaluate import _check_scored_once, evaluate, evaluation_trainer

    cfg = compose([*TINY[:5], "trainer.fast_dev_run=false"])  # the slow test's data: 5 val, 9 test windows
    parts = assemble(cfg)
    dm = parts.datamodule
    results, rows = evaluate(
        evaluation_trainer("cpu"), parts.module, dm, parts.targets.max_abs_force, parts.targets.bin_width
    )
    for split in ("val", "test"):
        targets = {(r, int(f)) for r, idx in dm.splits[split] for f in idx}
        scored = [(row["recording"], int(row["frame"])) for row in rows if row["split"] == split]
        assert (
            len(scored) == len(set(scored)) == len(targets) == results[split]["n"]
        )  # 5 and 9: odd on 2 ranks
    chunks = parts.module.eval_predictions["test"]
    padded = [*chunks, {k: v[:1] for k, v in chunks[0].items()}]  # what a 2-rank DistributedSampler adds
    with pytest.raises(RuntimeError, match="9 target frames but 10 predictions of 9 distinct"):
        _check_scored_once("test", padded, dm.splits["test"])


# -- two processes from the command line -------------------------------------------------------------------


def _train(overrides: list[str], run_dir: Path, cache: Path) -> subprocess.CompletedProcess:
    cmd = [
        sys.executable,
        "-m",
        "forcevision",
        *overrides,
        f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={cache}",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCEVISION_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=run_dir.parent, env=env, timeout=600)
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-4000:])
    return proc


def _predictions(run_dir: Path) -> dict[tuple[str, str, int], float]:
    with open(run_dir / "predictions.csv") as fh:
        rows = list(csv.DictReader(fh))
    keys = [(r["split"], r["recording"], int(r["frame"])) for r in rows]
    assert len(keys) == len(set(keys))  # no window scored twice
    return {k: float(r["prediction"]) for k, r in zip(keys, rows, strict=True)}


def _logged(run_dir: Path) -> dict[str, list[float]]:
    with open(run_dir / "logs" / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    keys = ("train/loss", "train/mae", "val/loss", "val/mae")
    return {k: [float(r[k]) for r in rows if r.get(k)] for k in keys}


@pytest.mark.slow  # two CLI runs, ~80-110 s on this 2-core machine (the 2-process one re-imports per rank)
def test_two_process_ddp_on_cpu_matches_one_process(tmp_path):
    ddp = _train([*TINY, *DDP, "data.batch_size=2"], tmp_path / "ddp", tmp_path / "cache-ddp")
    _train([*TINY, "data.batch_size=4"], tmp_path / "one", tmp_path / "cache-one")
    out = ddp.stdout + ddp.stderr
    for rank in (0, 1):  # each rank encoded its half of the 60 frames into the shared cache
        assert f"rank {rank} of 2 encodes 30 of 60 missing frames" in out
    assert not list((tmp_path / "cache-ddp").rglob("*.part-*"))
    m_ddp, m_one = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("ddp", "one"))
    assert m_ddp["split"] == m_one["split"] and m_ddp["split"]["train"] == 32
    for split, n in (("val", 5), ("test", 9)):
        assert m_ddp[split]["n"] == m_one[split]["n"] == n  # each window scored once, none repeated
        for key in ("mae", "rmse", "pearson_r"):  # measured: |Δ| ≤ 3e-5; one rank's share: 0.07-0.18 N off
            assert m_ddp[split][key] == pytest.approx(m_one[split][key], abs=1e-4), (split, key)
    p_ddp, p_one = _predictions(tmp_path / "ddp"), _predictions(tmp_path / "one")
    assert p_ddp.keys() == p_one.keys() and len(p_ddp) == 5 + 9
    assert max(abs(p_ddp[k] - p_one[k]) for k in p_one) < 1e-3  # measured: 1.1e-4 N
    l_ddp, l_one = _logged(tmp_path / "ddp"), _logged(tmp_path / "one")
    for key in l_one:  # what the loggers saw each epoch, synced over both ranks (measured: ≤ 1.4e-4)
        assert len(l_ddp[key]) == len(l_one[key]) == 3
        np.testing.assert_allclose(l_ddp[key], l_one[key], rtol=1e-3, err_msg=key)
