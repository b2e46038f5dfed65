"""Evaluation from a checkpoint alone: same numbers as the training run, and data.split=all."""

from __future__ import annotations

import csv
import json

import pytest

from tests.conftest import compose_train

TRAIN = [
    "model=pc_tcn",
    "debug=fast",
    "trainer.fast_dev_run=false",
    "trainer.max_epochs=2",
    "logger=none",
]
#: the data of the training run above (debug=fast), as eval's overrides
SAME_DATA = [
    "data.synthetic.n_recordings=1",
    "data.synthetic.frames=64",
    "++data.synthetic.rgb_size=64",
    "++data.synthetic.depth_size=48",
]


def test_eval_from_checkpoint_reproduces_test_metrics_and_evaluates_all(tmp_path):
    from forcevision.cli import eval as fv_eval
    from forcevision.cli.train import run

    cache = f"paths.cache_dir={tmp_path / 'cache'}"
    trained = run(compose_train([*TRAIN, cache], tmp_path / "train"))
    ckpt = tmp_path / "train" / "checkpoints" / "best.ckpt"
    assert ckpt.is_file()

    same = fv_eval.run(
        compose_train(
            [
                f"ckpt_path={ckpt}",
                *SAME_DATA,
                cache,
            ],
            tmp_path / "eval_same",
            config_name="eval",
        )
    )
    assert same["test"]["mae"] == pytest.approx(trained["test"]["mae"], rel=1e-4)
    assert same["test"]["n"] == trained["test"]["n"]
    assert same["baselines"]["median"]["test"]["mae"] == pytest.approx(
        trained["baselines"]["median"]["test"]["mae"]
    )

    every = fv_eval.run(
        compose_train(
            [
                f"ckpt_path={ckpt}",
                "data.split=all",
                "data.synthetic.seed=5",
                "data.synthetic.frames=64",
                "data.synthetic.n_recordings=2",
                "++data.synthetic.rgb_size=64",
                "++data.synthetic.depth_size=48",
                cache,
            ],
            tmp_path / "eval_all",
            config_name="eval",
        )
    )
    assert set(every) >= {"all", "baselines", "pretrained", "checkpoint"} and "test" not in every
    assert every["all"]["n"] == 2 * (64 - 14)  # every window of pc_tcn's 15 frames (7 before, 7 after)
    with open(tmp_path / "eval_all" / "predictions.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == every["all"]["n"] and {r["split"] for r in rows} == {"all"}
    assert json.loads((tmp_path / "eval_all" / "metrics.json").read_text())["all"]["n"] == every["all"]["n"]


def test_eval_names_a_missing_checkpoint(tmp_path):
    from forcevision.cli import eval as fv_eval

    cfg = compose_train([f"ckpt_path={tmp_path / 'nope.ckpt'}"], tmp_path / "e", config_name="eval")
    with pytest.raises(FileNotFoundError, match="ckpt_path: .*nope.ckpt' is not a file"):
        fv_eval.run(cfg)


def test_training_run_writes_figures_and_learning_curves(tmp_path):
    from forcevision.cli.train import run

    run(compose_train([*TRAIN, f"paths.cache_dir={tmp_path / 'cache'}"], tmp_path / "train"))
    figures = tmp_path / "train" / "figures"
    for name in ("force_over_time", "correlation", "per_bin_error", "mae_against_epoch"):
        png = figures / f"{name}.png"
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    lines = (tmp_path / "train" / "curves.csv").read_text().splitlines()
    assert lines[0] == "epoch,train_mae,val_mae" and len(lines) == 1 + 2  # two epochs; test is opt-in
    assert all(float(x) >= 0 for x in lines[1].split(",")[1:])


def test_test_learning_curve_is_opt_in_and_leaves_training_unchanged(tmp_path):
    """Scoring the test split each epoch draws DataLoader seeds; it must not shift the training's RNG.

    The first run also starts from a cold feature cache and the second from a warm one: the same model.
    """
    from forcevision.cli.train import run

    over = [*TRAIN, f"paths.cache_dir={tmp_path / 'cache'}"]
    without = run(compose_train(over, tmp_path / "without"))
    with_test = run(
        compose_train([*over, "callbacks.learning_curves.score_splits=[test]"], tmp_path / "with")
    )
    lines = (tmp_path / "with" / "curves.csv").read_text().splitlines()
    assert lines[0] == "epoch,train_mae,val_mae,test_mae" and len(lines) == 1 + 2
    assert all(float(x) >= 0 for x in lines[1].split(",")[1:])
    assert with_test["val"]["mae"] == without["val"]["mae"] and with_test["test"] == without["test"]


def test_checkpoint_carries_the_extraction_precision_and_eval_reuses_it(tmp_path):
    """bf16 features in training → bf16 features in evaluation (with eval's default precision: null)."""
    import torch

    from forcevision.cli import eval as fv_eval
    from forcevision.cli.train import run

    cache = f"paths.cache_dir={tmp_path / 'cache'}"
    trained = run(compose_train([*TRAIN, "extract.precision=bf16", cache], tmp_path / "train"))
    ckpt = tmp_path / "train" / "checkpoints" / "best.ckpt"
    assert (
        torch.load(ckpt, weights_only=False)["hyper_parameters"]["provenance"]["extract_precision"] == "bf16"
    )
    assert trained["extract_precision"] == "bf16"
    same = fv_eval.run(
        compose_train(
            [
                f"ckpt_path={ckpt}",
                *SAME_DATA,
                "extract.cache=false",
            ],
            tmp_path / "eval_same",
            config_name="eval",
        )
    )
    assert same["extract_precision"] == "bf16"
    assert same["test"]["mae"] == pytest.approx(trained["test"]["mae"], rel=1e-4)


def test_default_extraction_precision_is_full(tmp_path):
    assert str(compose_train([], tmp_path).extract.precision) == "32"
    assert compose_train(["ckpt_path=x"], tmp_path, config_name="eval").extract.precision is None


def test_percent_of_max_uses_the_checkpoints_training_max_on_any_data(tmp_path):
    """The same checkpoint on two datasets with different largest forces: one divisor, the training one."""
    import torch

    from forcevision.cli import eval as fv_eval
    from forcevision.cli.train import run

    trained = run(compose_train([*TRAIN, f"paths.cache_dir={tmp_path / 'cache'}"], tmp_path / "train"))
    ckpt = tmp_path / "train" / "checkpoints" / "best.ckpt"
    train_max = torch.load(ckpt, weights_only=False)["hyper_parameters"]["targets"]["max_abs_force"]
    assert trained["max_abs_force"] == pytest.approx(train_max)
    seen = []
    for seed, frames in ((11, 64), (12, 96)):
        data = [*SAME_DATA[1:], f"data.synthetic.frames={frames}", f"++data.synthetic.seed={seed}"]
        out = fv_eval.run(
            compose_train(
                [f"ckpt_path={ckpt}", *data, "data.split=all"], tmp_path / f"eval{seed}", config_name="eval"
            )
        )
        with open(tmp_path / f"eval{seed}" / "predictions.csv") as fh:
            rows = list(csv.DictReader(fh))
        data_max = max(abs(float(r["reference"])) for r in rows)
        seen.append(data_max)
        assert out["max_abs_force"] == pytest.approx(train_max)
        assert out["all"]["percent_of_max"] == pytest.approx(100 * out["all"]["mae"] / train_max, rel=1e-6)
    assert seen[0] != pytest.approx(seen[1], rel=1e-3)  # the two datasets really differ in their maxima
