"""The final summary: the model beside both baselines per split with the ratio to the median, then where
the run's outputs are."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from rich.console import Console

from forcevision.runner.report import (
    RESULT_COLUMNS,
    print_summary,
    results_markdown,
    results_rows,
    write_outputs,
)


def block(mae: float, r: float | None, n: int = 50) -> dict:
    return {"mae": mae, "rmse": mae * 1.5, "percent_of_max": mae * 2, "pearson_r": r, "n": n, "per_bin": []}


METRICS = {
    "val": block(1.0, 0.9, 40),
    "test": block(2.0, 0.8),
    "baselines": {
        "median": {"val": block(4.0, None, 40), "test": block(5.0, None)},
        "nearest_frame": {"val": block(3.0, 0.5, 40), "test": block(2.5, 0.6)},
    },
    "max_abs_force": 25.0,
}


def test_rows_put_the_model_beside_both_baselines_with_the_ratio_to_the_median():
    rows = results_rows(METRICS)
    assert [(r["split"], r["predictor"]) for r in rows] == [
        ("val", "model"),
        ("val", "median"),
        ("val", "nearest_frame"),
        ("test", "model"),
        ("test", "median"),
        ("test", "nearest_frame"),
    ]
    assert all(list(r) == list(RESULT_COLUMNS) for r in rows)
    ratio = {(r["split"], r["predictor"]): r["mae_vs_median"] for r in rows}
    assert ratio[("val", "model")] == pytest.approx(0.25) and ratio[("test", "model")] == pytest.approx(0.4)
    assert ratio[("test", "median")] == pytest.approx(1.0)
    assert ratio[("test", "nearest_frame")] == pytest.approx(0.5)


def test_rows_without_baselines_or_with_a_zero_median_have_no_ratio():
    only_model = results_rows({"test": block(2.0, 0.8)})
    assert [r["predictor"] for r in only_model] == ["model"] and only_model[0]["mae_vs_median"] is None
    zero = results_rows({"test": block(2.0, 0.8), "baselines": {"median": {"test": block(0.0, None)}}})
    assert [r["mae_vs_median"] for r in zero] == [None, None]


def test_printed_table_shows_metrics_baselines_ratio_and_where_outputs_are(tmp_path: Path):
    out = io.StringIO()
    paths = {
        "run dir": tmp_path,
        "metrics": tmp_path / "metrics.json",
        "predictions": tmp_path / "predictions.csv",
        "checkpoint": tmp_path / "checkpoints" / "best.ckpt",
        "figure correlation": tmp_path / "figures" / "correlation.png",
    }
    print_summary(METRICS, paths, console=Console(file=out, width=140))
    text = out.getvalue()
    lines = text.splitlines()

    def row(split: str, label: str) -> list[str]:
        found = [ln for ln in lines if f" {label} " in ln and f" {split} " in ln]
        assert len(found) == 1, (split, label, text)
        return found[0].replace("│", " ").split()

    # split, predictor, MAE, % of max, Pearson r, n, MAE ÷ median (RMSE is in metrics.json and the loggers)
    assert row("test", "model") == ["test", "model", "2.000", "4.00", "0.800", "50", "0.40"]
    assert row("test", "median") == ["test", "median", "5.000", "10.00", "—", "50", "1.00"]
    assert row("test", "nearest_frame")[-1] == "0.50"
    assert row("val", "model")[2] == "1.000" and row("val", "model")[-1] == "0.25"
    assert row("val", "nearest_frame")[-3:] == ["0.500", "40", "0.75"]
    assert "vision-free baselines" in text
    assert "÷ median: MAE over the median baseline's MAE" in text
    for name, path in paths.items():  # the last lines say where each output is, one per line
        assert f"{name}: {path}" in lines, name
    assert lines[-len(paths) :] == [f"{name}: {path}" for name, path in paths.items()]


def test_the_default_console_prints_on_stdout_at_ci_width(capsys):
    """No terminal (CI): rich's 80 columns still hold every number of the table."""
    print_summary(METRICS, {})
    text = capsys.readouterr().out
    assert max(len(ln) for ln in text.splitlines()) <= 80
    for value in ("2.000", "5.000", "2.500", "0.40", "1.00", "0.50", "0.25"):
        assert value in text, value


def test_write_outputs_names_the_run_dir_first(tmp_path: Path, capsys):
    rows = [{"split": "test", "recording": "r", "frame": 1, "t": 0, "reference": "1.0", "prediction": "1.5"}]
    paths = write_outputs(tmp_path, METRICS, rows, checkpoint=tmp_path / "best.ckpt")
    assert list(paths)[:3] == ["run dir", "metrics", "predictions"] and paths["run dir"] == tmp_path
    text = capsys.readouterr().out
    assert f"run dir: {tmp_path}" in text and f"metrics: {tmp_path / 'metrics.json'}" in text
    assert (tmp_path / "metrics.json").is_file() and (tmp_path / "predictions.csv").is_file()


def test_markdown_table_has_a_header_and_one_line_per_row():
    md = results_markdown(results_rows(METRICS)).splitlines()
    assert md[0] == "| split | predictor | MAE (N) | RMSE (N) | % of max | Pearson r | n | ÷ median |"
    assert md[1] == "|---|---|---|---|---|---|---|---|"
    assert md[2:8] == [
        "| val | model | 1.000 | 1.500 | 2.00 | 0.900 | 40 | 0.25 |",
        "| val | median | 4.000 | 6.000 | 8.00 | — | 40 | 1.00 |",
        "| val | nearest_frame | 3.000 | 4.500 | 6.00 | 0.500 | 40 | 0.75 |",
        "| test | model | 2.000 | 3.000 | 4.00 | 0.800 | 50 | 0.40 |",
        "| test | median | 5.000 | 7.500 | 10.00 | — | 50 | 1.00 |",
        "| test | nearest_frame | 2.500 | 3.750 | 5.00 | 0.600 | 50 | 0.50 |",
    ]


def test_the_summary_names_the_machine_the_numbers_came_from(tmp_path: Path):
    from forcevision.utils.cpu import machine_record

    record = machine_record()
    buf = io.StringIO()
    print_summary({**METRICS, "machine": record}, {"run dir": tmp_path}, console=Console(file=buf, width=200))
    text = buf.getvalue()
    assert f"machine: {record['cpu']} ({record['cpu_capability']}), bf16 " in text
    assert f"(auto → {record['precision_auto']})" in text
    assert text.index("machine:") < text.index(f"run dir: {tmp_path}")
