"""ForceLitModule(loss_weighting=...): per-sample weights, every loss, hand-computed weighted means."""

from __future__ import annotations

import lightning as L
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from forcevision.evaluation.metrics import inverse_bin_weights
from forcevision.lit.module import LOSS_WEIGHTINGS, LOSSES, ForceLitModule, sample_weights

TINY = {
    "encoders": {"depth": {"name": "depth_cnn", "out_dim": 4, "width": 4}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "single_frame", "hidden": [4]},
}
FORCE = torch.tensor([-65.0, -50.0, -30.0, -22.0, -12.0, -3.0, 0.0, 4.0, 25.0])
BIN_WEIGHTS = [0.5, 2.0, 4.0, 8.0]  # bins [0,20) [20,40) [40,60) [60,∞)


def _batch() -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    return {"depth": torch.rand(len(FORCE), 1, 1, 8, 8, generator=gen), "force": FORCE.clone()}


def _module(loss: str, weighting: str, bin_weights=None, **kwargs) -> ForceLitModule:
    torch.manual_seed(0)
    # a small target_std makes normalised errors exceed huber's delta of 1 for some samples
    module = ForceLitModule(
        model=TINY,
        loss=loss,
        targets={"mean": -20.0, "std": 5.0, "max_abs_force": 65.0, "bin_weights": bin_weights},
        loss_weighting=weighting,
        **kwargs,
    )
    return module.eval()  # deterministic forward for the comparison


def _per_sample(loss: str, d: np.ndarray) -> np.ndarray:
    if loss == "mse":
        return d**2
    if loss == "l1":
        return np.abs(d)
    assert loss == "huber"  # delta 1
    return np.where(np.abs(d) < 1.0, 0.5 * d**2, np.abs(d) - 0.5)


def _hand_weights(weighting: str) -> np.ndarray:
    f = np.abs(FORCE.numpy().astype(np.float64))
    if weighting == "magnitude":
        return 1.0 + f / 20.0
    if weighting == "inverse_bin":
        return np.array(BIN_WEIGHTS)[np.minimum(np.floor(f / 20.0).astype(int), len(BIN_WEIGHTS) - 1)]
    return np.ones_like(f)


@pytest.mark.parametrize("loss", list(LOSSES))
@pytest.mark.parametrize("weighting", LOSS_WEIGHTINGS)
def test_weighted_loss_is_the_hand_computed_weighted_mean(loss: str, weighting: str) -> None:
    module = _module(loss, weighting, bin_weights=BIN_WEIGHTS if weighting == "inverse_bin" else None)
    batch = _batch()
    with torch.no_grad():
        got, pred, info = module._normalised_loss(batch, weighted=True)
        plain, _, _ = module._normalised_loss(batch)  # validation/test path: unweighted
    pred_n = (pred.double().numpy() + 20.0) / 5.0
    target_n = (FORCE.double().numpy() + 20.0) / 5.0
    per = _per_sample(loss, pred_n - target_n)
    if loss == "huber":
        assert (np.abs(pred_n - target_n) > 1).any() and (np.abs(pred_n - target_n) < 1).any()
    w = _hand_weights(weighting)
    assert float(got) == pytest.approx((w * per).sum() / w.sum(), rel=1e-5)
    assert float(plain) == pytest.approx(per.mean(), rel=1e-5)
    if weighting != "none":  # the weights really change the loss here
        assert abs(float(got) - float(plain)) > 1e-3 * float(plain)


def test_sample_weights_open_ended_last_bin_and_magnitude() -> None:
    f = torch.tensor([-500.0, 0.0, 19.99, 20.0, -45.0])
    assert sample_weights(f, "inverse_bin", bin_width=20.0, bin_weights=BIN_WEIGHTS).tolist() == [
        8.0,
        0.5,
        0.5,
        2.0,
        4.0,
    ]
    assert sample_weights(f, "magnitude", scale=10.0).tolist() == pytest.approx([51.0, 1.0, 2.999, 3.0, 5.5])
    assert sample_weights(f, "none").tolist() == [1.0] * 5
    with pytest.raises(ValueError, match="loss_weighting"):
        sample_weights(f, "square")


def test_the_same_error_costs_more_on_a_large_press(monkeypatch) -> None:
    """One unit of error on the −65 N press against the same on the −3 N frame: ratio w(65) / w(3)."""
    module = _module("l1", "magnitude", loss_weight_scale=5.0)
    target_n = (FORCE - module.target_mean) / module.target_std
    losses = {}
    for i in (0, 5):
        pred_n = target_n.clone()
        pred_n[i] += 1.0
        monkeypatch.setattr(module, "_normalised", lambda batch, p=pred_n: (p, {"force": FORCE}))
        losses[i] = float(module._normalised_loss({}, weighted=True)[0])
        assert float(module._normalised_loss({})[0]) == pytest.approx(1.0 / len(FORCE))  # unweighted
    w = 1.0 + FORCE.abs() / 5.0
    assert losses[0] == pytest.approx(float(w[0] / w.sum()))
    assert losses[0] / losses[5] == pytest.approx(14.0 / 1.6)


def test_unknown_weighting_and_missing_bin_weights_are_errors() -> None:
    with pytest.raises(ValueError, match=r"loss_weighting.*'sqrt'.*none, magnitude, inverse_bin"):
        ForceLitModule(model=TINY, loss_weighting="sqrt")
    with pytest.raises(ValueError, match="needs targets.bin_weights.*inverse_bin_weights"):
        ForceLitModule(model=TINY, loss_weighting="inverse_bin")
    with pytest.raises(ValueError, match="bin_weights must be positive"):
        ForceLitModule(model=TINY, loss_weighting="inverse_bin", targets={"bin_weights": [1.0, -1.0]})
    with pytest.raises(ValueError, match="loss_weight_scale"):
        ForceLitModule(model=TINY, loss_weighting="magnitude", loss_weight_scale=0.0)


def test_weighting_is_a_hyperparameter_that_a_checkpoint_restores(tmp_path) -> None:
    train_forces = np.r_[np.full(50, -4.0), np.full(5, -45.0), [-64.0]]
    weights = inverse_bin_weights(train_forces, bin_width=20.0)
    module = ForceLitModule(
        model=TINY,
        loss="huber",
        loss_weighting="inverse_bin",
        targets={"max_abs_force": 65.0, "bin_weights": np.array(weights)},  # stored as plain floats
        loss_weight_scale=15.0,
    )
    stored = module.hparams.targets["bin_weights"]
    assert stored == weights and all(type(w) is float for w in stored)
    trainer = L.Trainer(
        max_epochs=1,
        limit_val_batches=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator="cpu",
    )
    loader = DataLoader([_batch()], batch_size=None)
    trainer.fit(module, train_dataloaders=loader)  # a real weighted training step
    assert torch.isfinite(trainer.callback_metrics["train/loss"])
    path = tmp_path / "model.ckpt"
    trainer.save_checkpoint(path)
    restored = ForceLitModule.load_from_checkpoint(path, map_location="cpu")
    assert restored.hparams.loss_weighting == "inverse_bin"
    assert restored.hparams.loss_weight_scale == 15.0
    assert restored.bin_weights.tolist() == pytest.approx(weights)
    old_style = ForceLitModule(model=TINY)
    assert old_style.hparams.loss_weighting == "none" and old_style.targets.bin_weights is None
