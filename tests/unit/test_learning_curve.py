"""scripts/learning_curve.py: a sweep over data.split.train_presses read back as a table and a figure."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
import yaml

from tests.conftest import REPO


def _script():
    spec = importlib.util.spec_from_file_location("learning_curve", REPO / "scripts" / "learning_curve.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _job(sweep: Path, index: int, presses: int | None, seed: int, mae: float, train: int) -> None:
    job = sweep / str(index)
    (job / ".hydra").mkdir(parents=True)
    overrides = ["experiment=x", f"seed={seed}"] + (
        [] if presses is None else [f"data.split.train_presses={presses}"]
    )
    (job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (job / "config.yaml").write_text(yaml.safe_dump({"seed": seed}))
    metrics = {
        "test": {"mae": mae, "pearson_r": 0.5},
        "baselines": {"median": {"test": {"mae": 6.0}}},
        "split": {"method": "blocked", "train": train, "val": 10, "test": 20},
    }
    (job / "metrics.json").write_text(json.dumps(metrics))


def test_the_curve_groups_runs_by_presses_and_draws_them(tmp_path):
    lc = _script()
    sweep = tmp_path / "sweep"
    for i, (presses, seed, mae) in enumerate([(1, 0, 5.0), (1, 1, 6.0), (3, 0, 3.0), (None, 0, 2.0)]):
        _job(sweep, i, presses, seed, mae, train=100 * (presses or 5))
    rows = lc.curve(sweep)
    assert [r["presses"] for r in rows] == [1, 3, "all"]
    assert rows[0]["runs"] == 2 and rows[0]["mean"] == pytest.approx(5.5) and rows[0]["train_frames"] == 100
    assert rows[0]["median_baseline"] == pytest.approx(6.0)
    text = lc.table(rows)
    assert "| 1 | 2 | 100 | 5.500 ± 0.707 | 6.000 | 0.92 | 0.50 |" in text
    figure = tmp_path / "figures" / "curve.png"
    lc.figure(rows, figure, "test")
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(figure.parent.glob("*.tmp*"))  # written whole, then renamed
    with pytest.raises(SystemExit, match="no finished job"):
        lc.curve(tmp_path / "empty")
