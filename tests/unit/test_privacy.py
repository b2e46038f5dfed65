"""Privacy: a main training job attempts no network connection; wandb only when chosen, offline by default;
no frames or videos go to a logger (loggers get only the force plots)."""

from __future__ import annotations

import re
import socket
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "forcevision"


@pytest.fixture
def network_disabled(monkeypatch) -> list[tuple[str, tuple]]:
    """Every connection or name look-up raises; the attempts are recorded in the returned list."""
    attempts: list[tuple[str, tuple]] = []

    def refuse(name: str, method: bool):
        def _refuse(*args, **kwargs):
            attempts.append((name, args[1:] if method else args))
            raise OSError(f"network disabled by the test: {name}{args[1:] if method else args}")

        return _refuse

    monkeypatch.setattr(socket.socket, "connect", refuse("socket.connect", True))
    monkeypatch.setattr(socket.socket, "connect_ex", refuse("socket.connect_ex", True))
    monkeypatch.setattr(socket, "create_connection", refuse("socket.create_connection", False))
    monkeypatch.setattr(socket, "getaddrinfo", refuse("socket.getaddrinfo", False))
    return attempts


def test_the_switch_records_a_download_attempt(network_disabled):
    import urllib.request

    with pytest.raises(OSError):
        urllib.request.urlopen("https://download.pytorch.org/models/", timeout=1)
    assert network_disabled and network_disabled[0][0] == "socket.create_connection"


def test_a_main_training_job_runs_with_the_network_disabled(compose, network_disabled, monkeypatch):
    from forcevision.cli.train import run
    from forcevision.inference.checkpoint import load_checkpoint

    monkeypatch.delenv("FORCEVISION_OFFLINE", raising=False)  # the defaults, not the tests' offline switch
    cfg = compose(
        [
            "model=pc_tcn",  # PointNet → TCN: no encoder with downloadable weights
            "debug=fast",
            "trainer.fast_dev_run=false",  # a real epoch: ModelCheckpoint writes, the pipeline reloads it
            "trainer.max_epochs=1",
        ]
    )
    assert list(cfg.logger) == ["csv"]  # the default logger writes local files only
    metrics = run(cfg)
    assert network_disabled == []
    assert metrics["test"]["mae"] is not None
    out = Path(cfg.paths.output_dir)
    assert (out / "metrics.json").is_file() and (out / "logs" / "metrics.csv").is_file()
    load_checkpoint(
        out / "checkpoints" / "best.ckpt"
    )  # a real checkpoint needs nothing outside the allowlist
    assert network_disabled == []


def test_wandb_only_when_chosen_and_offline_by_default(compose):
    assert "wandb" not in compose([]).logger
    logger = compose(["logger=wandb"]).logger
    assert list(logger) == ["wandb"]
    assert logger.wandb._target_ == "lightning.pytorch.loggers.WandbLogger"
    assert logger.wandb.offline is True and logger.wandb.log_model is False  # no sync, no checkpoint upload


#: logger calls that would upload images, videos or tables of frames
_MEDIA_CALLS = re.compile(
    r"\.(log_image|log_video|log_table|add_image|add_images|add_video|add_figure|add_mesh)\(|wandb\.(Image|Video)"
)


def test_loggers_receive_only_force_plots_no_frames_or_videos():
    """The one place that sends media to a logger is runner/report.py write_figures: matplotlib plots of forces and
    errors (no frame, no video). A new call site that sends frames or videos needs an explicit opt-in flag."""
    sites = {
        f"{path.relative_to(PACKAGE.parent)}:{n}: {m.group(0)}"
        for path in PACKAGE.rglob("*.py")
        for n, line in enumerate(path.read_text().splitlines(), 1)
        for m in _MEDIA_CALLS.finditer(line)
    }
    assert {s.split(": ", 1)[1] for s in sites} == {".add_figure(", ".log_image(", ".log_table("}, sorted(
        sites
    )
    assert all(s.startswith("forcevision/runner/report.py:") for s in sites), sorted(sites)
    text = (PACKAGE / "runner" / "report.py").read_text()
    figures = text[text.index("def write_figures") : text.index("def write_outputs")]
    assert "plots." in figures and "rgb" not in figures and "video" not in figures


def test_a_checkpoint_of_a_pretrained_encoder_reloads_without_network_or_its_weights_file(
    tmp_path, network_disabled, monkeypatch
):
    """Its state dict brings every weight: rebuilding it fetches nothing (a torchvision encoder with
    pretrained: auto would download ImageNet weights otherwise) and reads no weights_path file."""
    import lightning as L
    import torch

    from forcevision.inference.checkpoint import load_checkpoint
    from forcevision.lit.module import ForceLitModule

    weights = tmp_path / "pointnet.pt"
    torch.save(ForceLitModule(model={"encoders": {"points": {"name": "pointnet", "out_dim": 8}},
                                     "fusion": {"name": "concat"},
                                     "temporal": {"name": "single_frame"}}).estimator.encoders["points"].state_dict(),
               weights)  # fmt: skip
    model = {
        "encoders": {
            "rgb": {"name": "resnet18", "pretrained": "auto"},  # torchvision: a download when not cached
            "points": {"name": "pointnet", "out_dim": 8, "weights_path": str(weights)},
        },
        "fusion": {"name": "concat"},
        "temporal": {"name": "single_frame"},
    }
    module = ForceLitModule(model=model)  # FORCEVISION_OFFLINE=1 here (conftest): random resnet weights
    trainer = L.Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
    )
    trainer.strategy.connect(module)
    trainer.save_checkpoint(tmp_path / "model.ckpt")
    weights.unlink()  # the training machine's file is not on this one
    monkeypatch.delenv("FORCEVISION_OFFLINE", raising=False)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty-torch-home"))  # nothing cached
    loaded = load_checkpoint(tmp_path / "model.ckpt")
    assert network_disabled == []
    for key, value in module.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[key], value, rtol=0, atol=0)
