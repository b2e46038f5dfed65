"""Strict configs: a mistyped key (command line or YAML) fails with its full key and a suggestion, and an
impossible composition fails before any data is generated, read or encoded, saying what to change."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from forcevision.config.errors import CompositionError, ConfigKeyError
from forcevision.config.overrides import check_overrides
from tests.conftest import tiny_recording


@pytest.fixture
def no_data(monkeypatch):
    """Fail the test if anything generates, loads or splits data."""

    def refuse(*args, **kwargs):
        raise AssertionError("data was generated or loaded")

    import forcevision.data.store
    import forcevision.lit.datamodule
    import forcevision.synth.generate

    monkeypatch.setattr(forcevision.synth.generate, "generate_recordings", refuse)
    monkeypatch.setattr(forcevision.data.store, "open_store", refuse)
    monkeypatch.setattr(forcevision.lit.datamodule.ForceDataModule, "setup", refuse)
    monkeypatch.setattr(forcevision.lit.datamodule, "load_recordings", refuse)


# -- the command line -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("override", "message"),
    [
        (
            "model.temporal.windw=9",
            "model.temporal.windw: unknown key for temporal head 'tcn'; did you mean model.temporal.window?",
        ),
        ("trainer.max_epoch=3", "trainer.max_epoch: unknown key; did you mean trainer.max_epochs"),
        (
            "data.splt.method=random",
            "data.splt: unknown key (in data.splt.method=random); did you mean data.split?",
        ),
        ("model.encoders.rgb.featur=fc7", "did you mean model.encoders.rgb.feature?"),
        (
            "data.synthetic.framse=10",
            "data.synthetic.framse: unknown key; did you mean data.synthetic.frames?",
        ),
        ("experimnt=rpctcn_liver", "experimnt: unknown key; did you mean experiment?"),
        ("callbacks.early_stoping.patience=3", "did you mean callbacks.early_stopping?"),
    ],
)
def test_command_line_typo_names_the_full_key_and_a_suggestion(override, message):
    with pytest.raises(ConfigKeyError) as err:
        check_overrides("train", ["experiment=rpctcn_liver", override])
    assert message in str(err.value)


def test_a_valid_key_the_yaml_does_not_set_is_added_with_plus():
    with pytest.raises(ConfigKeyError, match=r"add it with \+model.temporal.causal=true"):
        check_overrides("train", ["model.temporal.causal=true"])
    check_overrides("train", ["+model.temporal.causal=true", "++data.margin=7"])


def test_valid_command_lines_pass():
    check_overrides("train", ["experiment=rpctcn_liver", "debug=fast", "trainer.max_epochs=3", "seed=2"])
    check_overrides("train", ["-m", "model=rgb_tcn,pc_tcn", "seed=0,1", "hydra.run.dir=/tmp/x"])
    check_overrides("train", ["--help"])
    check_overrides("train", ["model/temporal=tcnn"])  # not a key: Hydra lists the options itself


def test_train_entry_fails_before_composing(monkeypatch, capsys, no_data):
    from forcevision.cli import train

    monkeypatch.setattr(sys, "argv", ["forcevision", "experiment=rpctcn_liver", "model.temporal.windw=9"])
    assert train.main() == 1  # the exit code of the app (run_app), as every other app's
    err = capsys.readouterr().err
    assert "train failed: model.temporal.windw: unknown key" in err
    assert "did you mean model.temporal.window?" in err


def test_hydra_apps_report_a_typo_with_suggestions(monkeypatch, capsys, tmp_path):
    import forcevision.cli.synth as synth

    monkeypatch.setattr(synth, "generate_recordings", lambda **kw: pytest.fail("generated"))
    assert synth.main([f"out={tmp_path}", "framse=10"]) == 1
    assert "synth failed: framse: unknown key; did you mean frames?" in capsys.readouterr().err


# -- typos in YAML files --------------------------------------------------------------------------------
def _experiment(tmp_path, body: str) -> list[str]:
    """Overrides selecting a one-off experiment file ``typo`` (not in conf/, so no smoke test runs it)."""
    folder = tmp_path / "extra" / "experiment"
    folder.mkdir(parents=True)
    (folder / "typo.yaml").write_text(
        "# @package _global_\ndefaults:\n  - override /data: synthetic_liver\n  - override /model: rpctcn\n"
        + body
    )
    return [f"hydra.searchpath=[file://{tmp_path / 'extra'}]", "experiment=typo", "debug=fast"]


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("trainer:\n  max_epoch: 3\n", "trainer.max_epoch: unknown key; did you mean trainer.max_epochs"),
        ("data:\n  splt: {method: random}\n", "data.splt: unknown key; did you mean data.split?"),
        (
            "data:\n  split: {methd: random}\n",
            "data.split.methd: unknown key; did you mean data.split.method?",
        ),
        ("model:\n  temporal: {windw: 9}\n", "model.temporal.windw: unknown key for temporal head 'tcn'"),
        ("seeed: 3\n", "seeed: unknown key; did you mean seed?"),
        ("callbacks:\n  early_stoping: {patience: 3}\n", "did you mean callbacks.early_stopping?"),
        ("callbacks:\n  early_stopping: {patiance: 3}\n", "did you mean callbacks.early_stopping.patience?"),
    ],
)
def test_yaml_typo_fails_before_any_data(body, message, tmp_path, compose, no_data):
    from forcevision.runner.assemble import assemble

    cfg = compose(_experiment(tmp_path, body))
    with pytest.raises(ConfigKeyError) as err:
        assemble(cfg)
    assert message in str(err.value)


def test_optional_keys_and_added_components_are_accepted(compose, monkeypatch):
    from forcevision.runner.composition import check_composition

    check_composition(compose(["experiment=rpctcn_liver", "+data.margin=7", "+optim.momentum=0.8"]))
    check_composition(compose(["experiment=rpctcn_liver", "+trainer.gradient_clip_val=1.0"]))
    check_composition(compose(["model=rpctcn_lite_causal", "protocol=paper", "debug=fast"]))


# -- impossible compositions ----------------------------------------------------------------------------
def _store(tmp_path, rec):
    from forcevision.data.store import write_store

    write_store(rec, tmp_path / "stores" / rec.name)
    return str(tmp_path / "stores")


def test_point_cloud_encoder_over_data_without_depth(tmp_path, compose, no_data):
    from forcevision.runner.assemble import assemble

    rec = tiny_recording(80, name="no-depth")
    rec.depth = np.zeros((80, 0, 0), np.uint16)  # an RGB-only recording
    cfg = compose(["model=pc_tcn", "debug=fast", f"data.root={_store(tmp_path, rec)}"])
    with pytest.raises(CompositionError) as err:
        assemble(cfg)
    text = str(err.value)
    assert "model.encoders.points: the 'pointnet' encoder reads points (computed from depth frames)" in text
    assert "recording 'no-depth'" in text and "has no depth frames" in text
    # the best composition for RGB alone, not a weaker one (issue 27)
    assert "The best composition for what the data holds is experiment=change_tcn_lite_liver" in text


def test_state_encoder_over_data_without_robot_state(tmp_path, compose, no_data):
    from forcevision.runner.assemble import assemble

    cfg = compose(
        [
            "model=state_tcn",
            "debug=fast",
            f"data.root={_store(tmp_path, tiny_recording(80, 'cam'))}",
        ]
    )
    with pytest.raises(
        CompositionError, match=r"model.encoders.state: .* recording 'cam' .* has no robot state"
    ) as err:
        assemble(cfg)
    # RGB-D without kinematics: the best vision-only composition, not the paper's rpctcn
    assert "is experiment=change_dh_tcn_lite_liver model=change_dh_attention_tcn_lite" in str(err.value)


def test_indentation_over_data_without_a_calibration_names_the_best_composition(tmp_path, compose, no_data):
    """Kinematics but no hand-eye calibration: the contact models cannot place the tips; refused before
    anything is read, with the best composition for RGB-D."""
    from forcevision.runner.assemble import assemble

    rec = tiny_recording(80, "uncalibrated")
    rec.state = np.zeros((80, 3), np.float32)
    rec.meta["state_fields"] = ["x0", "y0", "z0"]
    cfg = compose(["experiment=contact_tcn_liver", "debug=fast", f"data.root={_store(tmp_path, rec)}"])
    with pytest.raises(CompositionError, match="has none \\(meta.camera_from_specimen") as err:
        assemble(cfg)
    assert "is experiment=change_dh_tcn_lite_liver model=change_dh_attention_tcn_lite" in str(err.value)


def test_the_best_composition_follows_what_the_recordings_hold():
    from forcevision.runner.composition import RecordingSummary, best_composition

    def summary(*modalities: str, calibrated: bool = False) -> RecordingSummary:
        return RecordingSummary("r", 100, frozenset(modalities), "data.root=x", calibrated=calibrated)

    full = summary("rgb", "depth", "state", calibrated=True)
    assert best_composition([full]) == "experiment=contact_tcn_ensemble_liver"
    rgbd = "experiment=change_dh_tcn_lite_liver model=change_dh_attention_tcn_lite"
    assert best_composition([summary("rgb", "depth", "state")]) == rgbd  # kinematics, no calibration
    assert best_composition([full, summary("rgb", "depth")]) == rgbd  # what every recording holds
    assert best_composition([summary("rgb")]) == "experiment=change_tcn_lite_liver"


def test_window_longer_than_every_recording(compose, no_data):
    from forcevision.runner.assemble import assemble

    cfg = compose(["model=pc_tcn", "debug=fast", "data.synthetic.frames=12"])
    with pytest.raises(CompositionError) as err:
        assemble(cfg)
    text = str(err.value)
    assert "model.temporal: the head's window is 15 frames (7 before the target, 7 after)" in text
    assert "'synth-liver-0-0', data.synthetic, has 12 frames" in text
    assert "model.temporal.window=" in text and "data.synthetic.frames=" in text


def test_window_longer_than_a_split_block(compose, no_data):
    from forcevision.runner.assemble import assemble

    cfg = compose(["model=pc_tcn", "debug=fast", "data.synthetic.frames=30"])
    with pytest.raises(CompositionError) as err:
        assemble(cfg)
    text = str(err.value)
    assert "recording 'synth-liver-0-0' (data.synthetic, 30 frames) has 16 targets" in text
    assert "too few for data.split.method=blocked (gap 14 between blocks)" in text
    assert "a smaller data.split.gap" in text
    # the same recordings split for a single-frame head
    from forcevision.runner.composition import check_composition

    check_composition(
        compose(
            [
                "model=pc_tcn",
                "debug=fast",
                "data.synthetic.frames=30",
                "model/temporal=single_frame",
            ]
        )
    )


def test_causal_stream_of_a_centred_head_fails_before_any_frame(tmp_path, capsys, monkeypatch):
    import lightning as L

    from forcevision.cli.stream import main
    from forcevision.inference.stream import StreamingPredictor
    from forcevision.lit.module import ForceLitModule

    rec = tiny_recording(24, name="live")
    module = ForceLitModule(
        model={
            "encoders": {"rgb": {"name": "depth_cnn", "out_dim": 4, "width": 4}},
            "fusion": {"name": "concat"},
            "temporal": {"name": "tcn", "window": 15, "proj_dim": 8, "channels": [4, 4], "kernels": [7, 3]},
        },
        targets={"mean": 0.0, "std": 1.0, "max_abs_force": 1.0},
    )
    trainer = L.Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
    )
    trainer.strategy.connect(module)
    trainer.save_checkpoint(tmp_path / "centred.ckpt")
    monkeypatch.setattr(StreamingPredictor, "push", lambda self, frame: pytest.fail("a frame was processed"))
    run_dir = tmp_path / "run"
    args = [
        f"ckpt_path={tmp_path / 'centred.ckpt'}",
        f"source={_store(tmp_path, rec)}",
        "lookahead=0",
        f"hydra.run.dir={run_dir}",
    ]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "lookahead: the checkpoint's head needs 7 future frame(s)" in err
    assert "a causal head, e.g. model/temporal=tcn_causal" in err
    assert not (run_dir / "stream.csv").exists()


def test_unknown_component_name_is_a_config_key_error(compose, no_data):
    from forcevision.config.keys import UnknownComponentNameError
    from forcevision.registry import UnknownComponentError
    from forcevision.runner.assemble import assemble

    with pytest.raises(UnknownComponentNameError) as err:
        assemble(compose(["experiment=rpctcn_liver", "model.temporal.name=tcnn"]))
    assert isinstance(err.value, ConfigKeyError) and isinstance(err.value, UnknownComponentError)
    assert "model.temporal.name: unknown temporal head 'tcnn'. Did you mean 'tcn'?" in str(err.value)


def test_a_group_file_without_its_package_header_is_named():
    """An experiment YAML missing '# @package _global_' puts its keys under 'experiment:'; the error says so
    (not the circular 'did you mean experiment?')."""
    from forcevision.config.keys import ConfigKeyError, _check_node

    schema = {"seed": 0, "trainer": {"max_epochs": 1}}
    with pytest.raises(ConfigKeyError, match="needs '# @package _global_' as its first line"):
        _check_node(
            "", {"seed": 0, "experiment": {"trainer": {"max_epochs": 2}}}, schema, groups=["experiment"]
        )
