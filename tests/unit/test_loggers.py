"""Loggers: CSV stays the default (local files); logger=wandb (offline, never synced) and logger=tensorboard
receive the training scalars and, at the end of a run, the figures and the results table (the model beside
both baselines) with its numbers. Each test runs one short fit and reads back the logger's own files."""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from forcevision.runner.report import RESULT_COLUMNS, log_results

FIGURES = ("force_over_time", "correlation", "per_bin_error", "mae_against_epoch")


@pytest.fixture
def fit(compose, tmp_path, monkeypatch):
    """``fit(logger)`` → (run dir, metrics) of one real epoch on tiny data with that logger."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    for key in ("WANDB_DIR", "WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR", "WANDB_ARTIFACT_DIR"):
        monkeypatch.setenv(key, str(tmp_path / "wandb-home"))
    from forcevision.cli.train import run

    def _fit(logger: str) -> tuple[Path, dict[str, Any]]:
        cfg = compose(
            [
                "model=state_tcn",  # no image encoder: the fit is the cheap part
                "debug=fast",
                "trainer.fast_dev_run=false",  # fast_dev_run swaps the loggers for a dummy
                "trainer.max_epochs=1",
                f"logger={logger}",
            ]
        )
        return Path(cfg.paths.output_dir), run(cfg)

    return _fit


def expected_results(metrics: dict[str, Any]) -> dict[str, float]:
    """The numbers the loggers must hold: the model's and both baselines' test and val MAE."""
    out = {}
    for split in ("val", "test"):
        out[f"results/{split}/model/mae"] = metrics[split]["mae"]
        for name in ("median", "nearest_frame"):
            out[f"results/{split}/{name}/mae"] = metrics["baselines"][name][split]["mae"]
    return out


def wandb_records(path: Path) -> Iterator[Any]:
    """The protobuf records of a ``.wandb`` run file (a LevelDB-style log: a 7-byte header, then 32 KiB
    blocks of records with a 7-byte header of checksum, length and kind; full/first/middle/last)."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    assert data[:4] == b":W&B", path
    pos, block, pending = 7, 32768, b""
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:  # a block's tail too short for a header is padding
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        chunk, pos = data[pos + 7 : pos + 7 + length], pos + 7 + length
        if kind == 2:
            pending = chunk
        elif kind == 3:
            pending += chunk
        elif kind in (1, 4):
            record = pb.Record()
            record.ParseFromString(pending + chunk if kind == 4 else chunk)
            pending = b""
            yield record


def _key(item: Any) -> str:
    return item.key or "/".join(item.nested_key)


def test_wandb_offline_run_holds_the_scalars_figures_and_results_table(fit):
    out, metrics = fit("wandb")
    runs = list((out / "wandb").glob("*run-*"))
    # offline: the only run folder is an offline one (nothing synced)
    assert [r.name.split("-")[0] for r in runs] == ["offline"], runs
    history: dict[str, list[str]] = {}
    summary: dict[str, str] = {}
    for record in wandb_records(next(runs[0].glob("run-*.wandb"))):
        kind = record.WhichOneof("record_type")
        if kind == "history":
            for item in record.history.item:
                history.setdefault(_key(item), []).append(item.value_json)
        elif kind == "summary":
            summary.update({_key(item): item.value_json for item in record.summary.update})
    assert {"train/loss", "val/mae"} <= set(history)  # the training scalars
    for key, value in expected_results(metrics).items():  # the results, model beside both baselines
        assert json.loads(summary[key]) == pytest.approx(value, rel=1e-6), key
    files = runs[0] / "files"
    for name in FIGURES:
        assert json.loads(history[f"{name}/_type"][0]) == "images/separated", name
        assert list((files / "media" / "images").glob(f"{name}_*.png")), name
    [table] = (files / "media" / "table").glob("results_*.table.json")
    content = json.loads(table.read_text())
    assert content["columns"] == list(RESULT_COLUMNS)
    rows = {(r[0], r[1]): dict(zip(RESULT_COLUMNS, r, strict=True)) for r in content["data"]}
    assert set(rows) == {(s, p) for s in ("val", "test") for p in ("model", "median", "nearest_frame")}
    assert rows[("test", "model")]["mae"] == pytest.approx(metrics["test"]["mae"])
    median = metrics["baselines"]["median"]["test"]["mae"]
    assert rows[("test", "model")]["mae_vs_median"] == pytest.approx(metrics["test"]["mae"] / median)


def test_tensorboard_events_hold_the_scalars_figures_and_results_table(fit):
    pytest.importorskip("tensorboard", reason="logger=tensorboard needs the tensorboard package")
    from tensorboard.backend.event_processing import event_accumulator as ea

    out, metrics = fit("tensorboard")
    events = ea.EventAccumulator(
        str(out / "tensorboard"), size_guidance={ea.SCALARS: 0, ea.IMAGES: 0, ea.TENSORS: 0}
    )
    events.Reload()
    tags = events.Tags()
    assert {"train/loss", "val/mae"} <= set(tags["scalars"]) and "hp_metric" not in tags["scalars"]
    for key, value in expected_results(metrics).items():
        assert events.Scalars(key)[-1].value == pytest.approx(value, rel=1e-5), key
    assert set(FIGURES) <= set(tags["images"])
    image = events.Images("correlation")[-1]
    assert image.encoded_image_string[:8] == b"\x89PNG\r\n\x1a\n" and image.width > 100
    [text] = events.Tensors("results/text_summary")
    table = text.tensor_proto.string_val[0].decode()
    assert table.startswith("| split | predictor | MAE (N) |")
    median = metrics["baselines"]["median"]["test"]["mae"]
    assert f"| test | model | {metrics['test']['mae']:.3f} |" in table
    assert f"| test | median | {median:.3f} |" in table and "| test | nearest_frame |" in table


def test_the_csv_default_keeps_to_its_per_epoch_file(compose, tmp_path):
    """CSV (the default) gets no figures nor table: its metrics.csv keeps the per-epoch columns."""
    from hydra.utils import instantiate

    cfg = compose([])
    assert list(cfg.logger) == ["csv"]
    csv = instantiate(cfg.logger.csv)
    csv.log_metrics({"val/mae": 1.0}, step=0)
    csv.save()
    before = sorted(Path(csv.log_dir).rglob("*"))
    metrics = {"test": {"mae": 2.0, "rmse": 2.0, "percent_of_max": 1.0, "pearson_r": 0.5, "n": 3},
               "baselines": {"median": {"test": {"mae": 4.0, "rmse": 4.0, "percent_of_max": 2.0,
                                                 "pearson_r": None, "n": 3}}}}  # fmt: skip
    log_results([csv], metrics, {})
    csv.save()
    assert sorted(Path(csv.log_dir).rglob("*")) == before
    assert (Path(csv.log_dir) / "metrics.csv").read_text().splitlines()[0] == "step,val/mae"
