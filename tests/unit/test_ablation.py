"""The ablation table: grouping by model, mean and std over seeds, baselines as rows."""

from __future__ import annotations

import pytest

from forcevision.ablation import summarise, to_markdown


def _rec(model: str, seed: int, mae: float) -> dict:
    block = {"mae": mae, "percent_of_max": mae, "pearson_r": 0.5}
    return {
        "model": model,
        "seed": seed,
        "metrics": block,
        "baselines": {"median": {"mae": 9.0, "percent_of_max": 9.0, "pearson_r": None}},
    }


def test_summarise_orders_models_like_table_1_and_averages_seeds():
    records = [
        _rec("rpctcn", 0, 1.0),
        _rec("rpctcn", 1, 3.0),
        _rec("single_frame_rgb", 0, 5.0),
        _rec("mine", 0, 2.0),
    ]
    rows = summarise(records)
    assert [r["model"] for r in rows] == ["single_frame_rgb", "rpctcn", "mine", "baseline: median"]
    rpc = rows[1]
    assert rpc["runs"] == 2 and rpc["mae"] == pytest.approx(2.0) and rpc["mae_std"] == pytest.approx(2**0.5)
    assert rows[3]["runs"] == 4 and rows[3]["mae"] == 9.0 and rows[3]["pearson_r"] is None
    md = to_markdown(rows)
    assert "| rpctcn | 2 | 2.000 ± 1.414 | 2.00 ± 1.41 | 0.500 |" in md
    assert "| baseline: median | 4 | 9.000 ± 0.000 | 9.00 ± 0.00 | — |" in md


def test_two_split_protocols_in_one_sweep_get_their_own_rows():
    records = [
        {**_rec("rpctcn", 0, 1.0), "split_method": "blocked"},
        {**_rec("rpctcn", 0, 0.5), "split_method": "random"},
    ]
    names = [r["model"] for r in summarise(records)]
    assert names == [
        "rpctcn [blocked split]",
        "baseline: median [blocked split]",
        "rpctcn [random split]",
        "baseline: median [random split]",
    ]


def test_other_sweep_axes_get_their_own_rows_and_constant_overrides_do_not():
    def rec(model: str, elastic: str, mae: float) -> dict:
        overrides = [f"model={model}", f"data.synthetic.elastic={elastic}", "seed=0", "trainer.max_epochs=3"]
        return {**_rec(model, 0, mae), "overrides": overrides}

    records = [
        rec("state_tcn", "false", 1.0),
        rec("single_frame_state", "false", 2.0),
        rec("state_tcn", "true", 3.0),
        rec("single_frame_state", "true", 3.0),
    ]
    rows = {r["model"]: r for r in summarise(records)}
    assert list(rows) == [
        "single_frame_state [data.synthetic.elastic=false]",
        "state_tcn [data.synthetic.elastic=false]",
        "baseline: median [data.synthetic.elastic=false]",
        "single_frame_state [data.synthetic.elastic=true]",
        "state_tcn [data.synthetic.elastic=true]",
        "baseline: median [data.synthetic.elastic=true]",
    ]
    assert rows["state_tcn [data.synthetic.elastic=true]"]["mae"] == 3.0
    assert rows["baseline: median [data.synthetic.elastic=false]"]["runs"] == 2


def test_a_split_protocol_axis_is_named_once():
    records = [
        {**_rec("rpctcn", 0, 1.0), "split_method": m, "overrides": ["model=rpctcn", f"data.split.method={m}"]}
        for m in ("blocked", "random")
    ]
    assert [r["model"] for r in summarise(records)][::2] == [
        "rpctcn [data.split.method=blocked]",
        "rpctcn [data.split.method=random]",
    ]
