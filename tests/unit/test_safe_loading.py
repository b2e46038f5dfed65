"""Safe loading: a checkpoint carrying a pickle payload is refused by eval, predict, the streaming predictor
and export, and its payload never runs; a normal checkpoint loads and predicts as before; a config
``_target_`` outside the allowlist is refused before anything is instantiated."""

from __future__ import annotations

import os
import shlex
from pathlib import Path

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint

from forcevision.lit.module import ForceLitModule
from forcevision.utils.safety import (
    CHECKPOINT_GLOBALS,
    UnsafeCheckpointError,
    UnsafeConfigError,
    check_targets,
    safe_load,
)
from tests.conftest import compose_train

MODEL = {
    "encoders": {"points": {"name": "pointnet"}, "depth": {"name": "depth_cnn", "out_dim": 32}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 15},
}
REFUSED = r"was refused: it contains objects outside the allowlist"


class _Payload:
    """Unpickled, this runs a shell command that creates ``marker`` (what an attacker's code would do)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(str(self.marker))}",))


def _save_good(path: Path) -> ForceLitModule:
    """A small trained-looking checkpoint: non-trivial statistics, ModelCheckpoint/EarlyStopping state."""
    torch.manual_seed(0)
    module = ForceLitModule(
        model=MODEL,
        targets={"mean": 1.5, "std": 4.0, "max_abs_force": 60.0},
        provenance={"pretrained": {"points": False, "depth": False}},
    )
    module.estimator.standardisers["points"].set_statistics(torch.full((512,), 0.3), torch.full((512,), 2.0))
    callbacks = [ModelCheckpoint(dirpath=path.parent, monitor="val/mae"), EarlyStopping(monitor="val/mae")]
    trainer = L.Trainer(
        logger=False, callbacks=callbacks, enable_progress_bar=False, accelerator="cpu", max_epochs=1
    )
    trainer.strategy.connect(module)
    trainer.save_checkpoint(path)
    return module.eval()


@pytest.fixture(scope="module")
def good_ckpt(tmp_path_factory) -> tuple[Path, ForceLitModule]:
    path = tmp_path_factory.mktemp("good") / "model.ckpt"
    return path, _save_good(path)


def _malicious(good: Path, path: Path, marker: Path) -> Path:
    """``good``'s checkpoint with a payload hidden in its hyper-parameters (a valid-looking Lightning file)."""
    checkpoint = safe_load(good)
    checkpoint["hyper_parameters"]["provenance"]["plugins"] = {"evil": _Payload(marker)}
    torch.save(checkpoint, path)
    return path


@pytest.fixture
def evil(good_ckpt, tmp_path) -> tuple[Path, Path]:
    marker = tmp_path / "payload-ran"
    return _malicious(good_ckpt[0], tmp_path / "evil.ckpt", marker), marker


def test_the_payload_is_live_when_unpickled_unsafely(good_ckpt, tmp_path):
    """The test's payload really runs code on an unsafe load (so its absence below means something)."""
    marker = tmp_path / "control-ran"
    control = _malicious(good_ckpt[0], tmp_path / "control.ckpt", marker)
    torch.load(control, map_location="cpu", weights_only=False)
    assert marker.exists()


def test_safe_load_refuses_the_payload_and_names_the_file(evil):
    ckpt, marker = evil
    with pytest.raises(UnsafeCheckpointError, match=REFUSED) as info:
        safe_load(ckpt)
    assert str(ckpt) in str(info.value) and "posix.system" in str(info.value)
    assert isinstance(info.value, ValueError)  # reported by every CLI as "<tool> failed: <message>"
    assert not marker.exists()


def test_eval_refuses_the_payload(evil, tmp_path):
    from forcevision.cli import eval as fv_eval

    ckpt, marker = evil
    cfg = compose_train([f"ckpt_path={ckpt}"], tmp_path / "eval", config_name="eval")
    with pytest.raises(UnsafeCheckpointError, match=REFUSED):
        fv_eval.run(cfg)
    assert not marker.exists()


def test_predict_cli_refuses_the_payload(evil, tmp_path, capsys):
    from forcevision.cli.predict import main

    ckpt, marker = evil
    source = tmp_path / "source"
    source.mkdir()
    assert main([f"ckpt_path={ckpt}", f"source={source}", f"hydra.run.dir={tmp_path / 'run'}"]) == 1
    assert not marker.exists()
    err = capsys.readouterr().err
    assert "predict failed:" in err and str(ckpt) in err and "outside the allowlist" in err


def test_stream_cli_refuses_the_payload(evil, tmp_path, capsys):
    from forcevision.cli.stream import main

    ckpt, marker = evil
    assert main([f"ckpt_path={ckpt}", f"source={tmp_path}", f"hydra.run.dir={tmp_path / 'run'}"]) == 1
    assert not marker.exists()
    err = capsys.readouterr().err
    assert "stream failed:" in err and str(ckpt) in err and "outside the allowlist" in err


def test_export_refuses_the_payload(evil, tmp_path):
    from forcevision.inference.export import export_checkpoint

    ckpt, marker = evil
    with pytest.raises(UnsafeCheckpointError, match=REFUSED):
        export_checkpoint(ckpt, tmp_path / "export", check=False)
    assert not marker.exists()


def test_a_state_dict_file_with_a_payload_is_refused(tmp_path):
    from forcevision.models.weights import load_state_dict_file

    marker = tmp_path / "payload-ran"
    path = tmp_path / "weights.pth"
    torch.save({"conv.weight": torch.zeros(1), "extra": _Payload(marker)}, path)
    with pytest.raises(UnsafeCheckpointError, match=REFUSED):
        load_state_dict_file(path, encoder="resnet18")
    assert not marker.exists()


def test_a_normal_checkpoint_loads_and_predicts_the_same(good_ckpt):
    from forcevision.inference.checkpoint import load_checkpoint

    path, module = good_ckpt
    assert CHECKPOINT_GLOBALS == ()  # nothing beyond weights_only's tensors and plain containers is needed
    assert "callbacks" in safe_load(path)  # Lightning's callback states are plain too
    restored = load_checkpoint(path)
    assert not restored.training
    assert restored.hparams.model == MODEL and restored.targets.max_abs_force == 60.0
    assert restored.provenance["pretrained"] == {"points": False, "depth": False}
    batch = {"points": torch.randn(2, 15, 256, 3), "depth": torch.rand(2, 15, 1, 24, 24)}
    with torch.no_grad():
        assert torch.equal(module(batch), restored(batch))
    assert torch.equal(restored.estimator.standardisers["points"].std, torch.full((512,), 2.0))


def test_a_missing_checkpoint_is_named():
    from forcevision.inference.checkpoint import load_checkpoint

    with pytest.raises(FileNotFoundError, match=r"ckpt_path: '.*nowhere.ckpt' is not a file"):
        load_checkpoint("/nowhere.ckpt")


# -- Hydra _target_ allowlist -----------------------------------------------------------------------
def test_a_callback_target_outside_the_allowlist_is_refused_before_anything_runs(tmp_path, monkeypatch):
    from forcevision.runner import pipeline

    marker = tmp_path / "payload-ran"
    cfg = compose_train(
        [
            "debug=fast",
            "+callbacks.evil._target_=os.system",
            f"+callbacks.evil.command='touch {marker}'",
            f"paths.cache_dir={tmp_path / 'cache'}",
        ],
        tmp_path / "run",
    )

    def no_assembly(_cfg):
        raise AssertionError("the run was assembled before the config's _target_s were checked")

    monkeypatch.setattr(pipeline, "assemble", no_assembly)
    with pytest.raises(
        UnsafeConfigError, match=r"callbacks\.evil\._target_: 'os\.system' is not allowed"
    ) as info:
        pipeline.run(cfg)
    assert "lightning.pytorch.callbacks.*" in str(info.value) and "forcevision.*" in str(info.value)
    assert not marker.exists()
    assert not (tmp_path / "run").exists()  # nothing written either


@pytest.mark.parametrize(
    ("cfg", "key"),
    [
        # a nested target (Hydra instantiates recursively)
        (
            {"trainer": {"_target_": "lightning.pytorch.Trainer", "profiler": {"_target_": "os.system"}}},
            "trainer.profiler._target_",
        ),
        # an allowed prefix that reaches a function through a re-export is refused too
        (
            {"logger": {"tb": {"_target_": "lightning.pytorch.loggers.tensorboard.os.system"}}},
            "logger.tb._target_",
        ),
        # a function (not a class), and a target inside a list
        (
            {"trainer": {"plugins": [{"_target_": "lightning.fabric.utilities.cloud_io._load"}]}},
            r"trainer.plugins\[0\]._target_",
        ),
        ({"callbacks": {"x": {"_target_": "builtins.eval", "_args_": ["1"]}}}, "callbacks.x._target_"),
    ],
)
def test_nested_and_disguised_targets_are_refused(cfg, key):
    with pytest.raises(UnsafeConfigError, match=rf"^{key}: "):
        check_targets(cfg)


def test_an_interpolated_target_is_checked_resolved(monkeypatch):
    from omegaconf import OmegaConf

    monkeypatch.setenv("FV_TEST_TARGET", "subprocess.run")
    cfg = OmegaConf.create({"callbacks": {"x": {"_target_": "${oc.env:FV_TEST_TARGET}"}}})
    with pytest.raises(UnsafeConfigError, match=r"callbacks\.x\._target_: 'subprocess\.run'"):
        check_targets(cfg)


@pytest.mark.parametrize("logger", ["csv", "tensorboard", "wandb", "none"])
def test_the_shipped_trainer_callbacks_and_loggers_pass(logger, tmp_path):
    check_targets(compose_train([f"logger={logger}"], tmp_path))
    check_targets(compose_train(["experiment=ablation_liver", "callbacks=none"], tmp_path))  # hydra.* skipped
