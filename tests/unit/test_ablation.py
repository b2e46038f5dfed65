"""The ablation table (grouping by model, mean and std over seeds, baselines as rows) and its CLI."""

from __future__ import annotations

import json

import pytest

from forcevision.cli.ablation import main
from forcevision.runner.ablation import summarise, to_markdown
from forcevision.runner.ablation_sweep import common_margin, head_margin, job_overrides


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


def test_interval_coverage_is_averaged_over_seeds_beside_the_error():
    def rec(model: str, seed: int, coverage: float | None) -> dict:
        band = None if coverage is None else {"nominal": 0.9, "coverage": coverage, "width": 10.0 + seed}
        return {**_rec(model, seed, 1.0), "intervals": band}

    rows = {
        r["model"]: r
        for r in summarise([rec("rpctcn", 0, 0.88), rec("rpctcn", 1, 0.92), rec("mine", 0, None)])
    }
    assert rows["rpctcn"]["interval_coverage"] == pytest.approx(0.90)
    assert rows["rpctcn"]["interval_coverage_std"] == pytest.approx(0.04 / 2**0.5)
    assert (
        rows["rpctcn"]["interval_width"] == pytest.approx(10.5) and rows["rpctcn"]["interval_nominal"] == 0.9
    )
    assert rows["mine"]["interval_coverage"] is None and rows["baseline: median"]["interval_coverage"] is None
    md = to_markdown(list(rows.values()))
    assert "| interval coverage (90% nominal) | interval width (N) |" in md
    assert "| rpctcn | 2 | 1.000 ± 0.000 | 1.00 ± 0.00 | 0.500 | 0.900 ± 0.028 | 10.5 |" in md
    assert "| mine | 1 | 1.000 ± 0.000 | 1.00 ± 0.00 | 0.500 | — | — |" in md
    # a sweep without intervals keeps the plain table
    assert "interval" not in to_markdown(summarise([_rec("rpctcn", 0, 1.0)]))


# -- the CLI: one data.margin for every job, and rebuilding a finished sweep's tables ---------------------


def test_head_margin_is_the_window_reach_on_either_side():
    assert head_margin({"name": "tcn", "window": 15}) == 7
    assert head_margin({"name": "single_frame"}) == 0
    assert head_margin({"name": "lstm", "window": 9, "causal": True}) == 8  # 8 past frames, none ahead


def test_common_margin_is_the_largest_reach_over_the_jobs_it_runs():
    assert common_margin("ablation_liver", ["seed=0"]) == 7  # single-frame RGB … RPC-TCN (15 frames)
    assert common_margin("ablation_liver", ["model=single_frame_rgb", "seed=0"]) == 0
    causal = [
        "model=rgb_tcn,single_frame_rgb",
        "model/temporal=lstm",
        "+model.temporal.causal=true",
        "seed=0",
    ]
    assert common_margin("ablation_liver", causal) == 14  # a causal 15-frame window reaches 14 frames back


def test_job_overrides_follow_the_basic_sweeper():
    jobs = job_overrides("ablation_liver", ["seed=0,1", "debug=fast"])
    assert len(jobs) == 8  # the experiment's 4 models × the 2 seeds given (they replace its 0,1,2)
    assert all("debug=fast" in job and "experiment=ablation_liver" in job for job in jobs)
    assert {j for job in jobs for j in job if j.startswith("model=")} == {
        "model=single_frame_rgb",
        "model=rgb_tcn",
        "model=pc_tcn",
        "model=rpctcn",
    }


def test_dry_run_passes_the_margin_to_every_job(tmp_path, capsys):
    run = f"hydra.run.dir={tmp_path / 'sweep'}"
    assert main(["sweep=ablation_liver", "dry_run=true", run, "--", "seed=0", "logger=none"]) == 0
    out = capsys.readouterr().out
    assert "data.margin=7 for every job" in out
    assert f"++data.margin=7 hydra.sweep.dir={tmp_path / 'sweep'} " in out and out.rstrip().endswith(
        "logger=none"
    )
    assert main(["sweep=ablation_liver", "dry_run=true", run, "--", "seed=0", "data.margin=3"]) == 0
    assert "++data.margin" not in capsys.readouterr().out  # the training overrides set it themselves


def test_rebuild_a_finished_sweep_and_clear_errors(tmp_path, capsys):
    job = tmp_path / "sweep" / "0"
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "hydra.yaml").write_text("hydra:\n  runtime:\n    choices:\n      model: rpctcn\n")
    block = {"mae": 1.5, "percent_of_max": 3.0, "pearson_r": 0.9}
    intervals = {"coverage": 0.9, "test": {"coverage": 0.875, "mean_width": 12.25}}
    metrics = {"test": block, "baselines": {"median": {"test": block}}, "intervals": intervals}
    (job / "metrics.json").write_text(json.dumps(metrics))
    run = f"hydra.run.dir={tmp_path / 'run'}"
    assert main([f"sweep_dir={tmp_path / 'sweep'}", run]) == 0
    table = (tmp_path / "sweep" / "results.md").read_text()
    assert "| rpctcn | 1 | 1.500 ± 0.000 | 3.00 ± 0.00 | 0.900 | 0.875 ± 0.000 | 12.2 |" in table
    assert "results markdown:" in capsys.readouterr().out
    assert main([run]) == 1
    assert "sweep: give sweep=<experiment>" in capsys.readouterr().err
    assert main([f"sweep_dir={tmp_path / 'sweep'}", "split=val", run]) == 1
    assert "sweep_dir: no finished job with 'val' metrics" in capsys.readouterr().err
