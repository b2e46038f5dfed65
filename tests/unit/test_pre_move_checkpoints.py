"""Checkpoints written by the flat-layout code (before the package moved into subpackages) still load
and evaluate to the metrics that code gave (tests/fixtures/pre_move/README.md says how they were made)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conftest import compose_train

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "pre_move"


@pytest.mark.parametrize("name", ["pc_tcn", "contact_tcn_ensemble"])
def test_a_pre_move_checkpoint_loads_and_evaluates_to_the_same_metrics(name: str, tmp_path: Path) -> None:
    from forcevision.cli import eval as fv_eval
    from forcevision.inference.checkpoint import load_checkpoint

    expected = json.loads((FIXTURES / f"{name}.metrics.json").read_text())
    ckpt = FIXTURES / f"{name}.ckpt"
    module = load_checkpoint(ckpt)  # weights_only, rebuilt from registry names
    assert module.estimator.temporal is not None
    metrics = fv_eval.run(
        compose_train(
            [f"ckpt_path={ckpt}", *expected["eval_overrides"], f"paths.cache_dir={tmp_path / 'cache'}"],
            tmp_path / "eval",
            config_name="eval",
        )
    )
    for split, want in expected["metrics"].items():
        assert metrics[split]["n"] == want["n"], split
        # the same frames through the same weights: equal up to float rounding of another CPU's kernels
        for key in ("mae", "rmse"):
            assert metrics[split][key] == pytest.approx(want[key], rel=1e-3, abs=1e-4), (split, key)
