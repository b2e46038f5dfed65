"""The paper's protocol as a config, with its learning-rate decay really reaching the optimizer."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader

from forcevision.lit.module import ForceLitModule

TINY = {
    "encoders": {"depth": {"name": "depth_cnn", "out_dim": 4, "width": 4}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "single_frame", "hidden": [4]},
}


def test_paper_protocol_config(compose):
    cfg = compose(["experiment=rpctcn_liver", "protocol=paper"])
    assert cfg.optim.lr == 1e-5 and cfg.optim.scheduler == "step" and cfg.optim.step_size == 1000
    assert cfg.data.split.method == "random" and list(cfg.data.split.fractions) == [0.8, 0.05, 0.15]
    assert cfg.trainer.max_epochs == 10000 and cfg.data.batch_size == 5 and cfg.loss == "mse"
    assert cfg.callbacks.early_stopping is None and cfg.callbacks.model_checkpoint is not None
    default = compose(["experiment=rpctcn_liver"])
    assert default.data.split.method == "blocked" and default.callbacks.early_stopping.monitor == "val/mae"


def _fit_one_batch_epochs(optim: dict, epochs: int) -> L.Trainer:
    """Fit a tiny model for ``epochs`` epochs of a single batch each (the 'short epoch' stand-in)."""
    module = ForceLitModule(model=TINY, optim=optim, targets={"max_abs_force": 10.0})
    loader = DataLoader([{"depth": torch.rand(2, 1, 1, 8, 8), "force": torch.zeros(2)}], batch_size=None)
    trainer = L.Trainer(
        max_epochs=epochs,
        limit_val_batches=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator="cpu",
    )
    trainer.fit(module, train_dataloaders=loader)
    return trainer


def test_lr_after_2000_one_batch_epochs_is_1e_7_in_the_optimizer(compose):
    """2000 real Lightning epochs with the paper protocol's optimizer and schedule."""
    cfg = compose(["experiment=rpctcn_liver", "protocol=paper"])
    trainer = _fit_one_batch_epochs(dict(cfg.optim), 2000)
    assert trainer.current_epoch == 2000
    assert trainer.optimizers[0].param_groups[0]["lr"] == pytest.approx(1e-7, rel=1e-9)


def test_step_decay_reaches_the_optimizer_through_lightning(compose):
    """The same wiring on a scaled stand-in: step every 2 epochs, 4 epochs → lr × 0.01."""
    cfg = compose(["experiment=rpctcn_liver", "protocol=paper", "optim.step_size=2"])
    trainer = _fit_one_batch_epochs(dict(cfg.optim), 4)
    assert trainer.optimizers[0].param_groups[0]["lr"] == pytest.approx(1e-7, rel=1e-9)
