"""A checkpoint alone rebuilds the model: component configs, statistics and weights come back."""

from __future__ import annotations

import lightning as L
import torch

from forcevision.lit.module import ForceLitModule

MODEL = {
    "encoders": {"points": {"name": "pointnet"}, "depth": {"name": "depth_cnn", "out_dim": 32}},
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 15},
}


def test_checkpoint_round_trip_gives_identical_predictions(tmp_path):
    torch.manual_seed(0)
    module = ForceLitModule(
        model=MODEL,
        targets={"mean": 1.5, "std": 4.0, "max_abs_force": 60.0},
        provenance={"plugins": {"x": "plugin folder /tmp"}, "pretrained": {"points": False, "depth": False}},
    )
    module.estimator.standardisers["points"].set_statistics(torch.full((512,), 0.3), torch.full((512,), 2.0))
    trainer = L.Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
    )
    trainer.strategy.connect(module)
    path = tmp_path / "model.ckpt"
    trainer.save_checkpoint(path)

    restored = ForceLitModule.load_from_checkpoint(path, map_location="cpu")
    assert restored.hparams.model == MODEL
    assert restored.provenance["plugins"] == {"x": "plugin folder /tmp"}
    assert restored.targets.max_abs_force == 60.0 and restored.targets.std == 4.0
    batch = {"points": torch.randn(2, 15, 256, 3), "depth": torch.rand(2, 15, 1, 24, 24)}
    module.eval(), restored.eval()
    with torch.no_grad():
        assert torch.allclose(module(batch), restored(batch))
    assert float(restored.target_mean) == 1.5
    assert torch.allclose(restored.estimator.standardisers["points"].std, torch.full((512,), 2.0))


def test_unknown_statistics_or_provenance_keys_are_named():
    import pytest

    with pytest.raises(ValueError, match="unknown key targets.maximum"):
        ForceLitModule(model=MODEL, targets={"maximum": 3.0})
    with pytest.raises(ValueError, match="unknown key provenance.point"):
        ForceLitModule(model=MODEL, provenance={"point": {}})
