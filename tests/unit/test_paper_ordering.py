"""The paper's-ordering check of an ablation sweep: the two-slot model is chosen on val, the claims on test."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from forcevision.cli.ablation import main
from forcevision.evaluation.paper_ordering import check_ordering, ordering_markdown, roles_from_config

ROLES = {
    "single": "single",
    "image": "image_tcn",
    "depth": "depth_tcn",
    "both": ["both_concat", "both_attention"],
}


def _rows(**mae: float) -> list[dict]:
    rows = [{"model": m, "mae": v, "mae_std": 0.1, "pearson_r": 0.9} for m, v in mae.items()]
    return rows + [{"model": "baseline: median", "mae": 12.0, "mae_std": 0.0, "pearson_r": None}]


def test_the_two_slot_model_is_chosen_on_val_not_on_test():
    roles = roles_from_config(ROLES)
    # on test both_concat is better, but val prefers both_attention: the check must use both_attention
    test = _rows(single=9.0, image_tcn=6.5, depth_tcn=7.5, both_concat=5.0, both_attention=6.8)
    val = _rows(single=9.0, image_tcn=6.0, depth_tcn=7.0, both_concat=4.0, both_attention=3.0)
    result = check_ordering(roles, test, val)
    assert result["parts"]["both"] == "both_attention"
    assert result["chosen_on_val"] == {"both_concat": 4.0, "both_attention": 3.0}
    assert result["checks"] == {
        "single_frame_worst": True,
        "both_slots_best": False,  # 6.8 > min(6.5, 7.5)
        "temporal_below_median": True,
    }
    assert result["holds"] is False
    md = ordering_markdown(result)
    assert "**both_attention**" in md and "✗ both slots ≤ min(image slot, depth slot)" in md
    assert "✓ single frame worst" in md and "does not hold" in md


@pytest.mark.parametrize(
    ("single", "depth", "failed"),
    [
        (9.0, 7.5, None),  # every claim holds
        (7.0, 7.5, "single_frame_worst"),  # the single frame beats the depth slot's TCN
        (13.0, 12.5, "temporal_below_median"),  # a temporal model is above the 12 N median
    ],
)
def test_each_claim_fails_on_its_own(single, depth, failed):
    test = _rows(single=single, image_tcn=6.5, depth_tcn=depth, both_concat=5.0, both_attention=6.0)
    result = check_ordering(roles_from_config(ROLES), test, test)
    assert result["parts"]["both"] == "both_concat"
    assert [k for k, ok in result["checks"].items() if not ok] == ([] if failed is None else [failed])
    assert result["holds"] is (failed is None)


def test_bad_roles_and_missing_models_are_clear_errors():
    assert roles_from_config(None) is None
    assert roles_from_config({**ROLES, "both": "both_concat"}).both == ("both_concat",)
    with pytest.raises(ValueError, match=r"ordering: unknown key\(s\) \['rgb'\]"):
        roles_from_config({**ROLES, "rgb": "x"})
    with pytest.raises(ValueError, match=r"missing key\(s\) \['depth'\]"):
        roles_from_config({k: v for k, v in ROLES.items() if k != "depth"})
    rows = _rows(single=9.0, image_tcn=6.5, both_concat=5.0, both_attention=6.0)
    with pytest.raises(ValueError, match=r"no test results for \['depth_tcn'\]"):
        check_ordering(roles_from_config(ROLES), rows, rows)


def _job(sweep: Path, name: str, model: str, test_mae: float, val_mae: float) -> None:
    job = sweep / name
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "hydra.yaml").write_text(f"hydra:\n  runtime:\n    choices:\n      model: {model}\n")
    median = {"test": {"mae": 12.0}, "val": {"mae": 40.0}}
    metrics = {"test": {"mae": test_mae}, "val": {"mae": val_mae}, "baselines": {"median": median}}
    (job / "metrics.json").write_text(json.dumps(metrics))


def test_rebuilding_a_sweep_adds_the_check_its_multirun_config_names(tmp_path):
    sweep = tmp_path / "sweep"
    for i, (model, test_mae, val_mae) in enumerate(
        [
            ("single", 9.0, 9.0),
            ("image_tcn", 6.5, 6.0),
            ("depth_tcn", 7.5, 7.0),
            ("both_concat", 6.9, 5.0),
            ("both_attention", 5.1, 4.0),
        ]
    ):
        _job(sweep, str(i), model, test_mae, val_mae)
    OmegaConf.save(
        OmegaConf.create({"hydra": {"callbacks": {"results_table": {"ordering": ROLES}}}}),
        sweep / "multirun.yaml",
    )
    assert main([f"sweep_dir={sweep}", f"hydra.run.dir={tmp_path / 'run'}"]) == 0
    assert "- the ordering holds" in (sweep / "results.md").read_text()
    saved = json.loads((sweep / "ordering.json").read_text())
    assert saved["parts"]["both"] == "both_attention" and saved["holds"] is True
    # a sweep over a subset of the models says the check was skipped, and why, instead of failing
    for job in ("3", "4"):
        (sweep / job / "metrics.json").unlink()
    assert main([f"sweep_dir={sweep}", f"hydra.run.dir={tmp_path / 'run'}"]) == 0
    assert (
        "not checked: paper ordering: the sweep has no test results for ['both_concat', 'both_attention']"
        in (sweep / "results.md").read_text()
    )
    assert not (sweep / "ordering.json").exists()
