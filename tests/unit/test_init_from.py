"""init_from=<ckpt>: a run starts from another run's weights, part by part, matched by registry name."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from forcevision.runner import pipeline
from forcevision.runner.assemble import assemble
from forcevision.runner.init_from import load_initial_weights
from tests.conftest import compose_train

#: a small trainable composition: the robot state → attention fusion → TCN, two members
BASE = [
    "model=state_tcn",
    "debug=fast",
    "trainer.fast_dev_run=false",
    "trainer.max_epochs=2",
    "data.synthetic.frames=160",
    "model.members=2",
    "model/fusion=attention",  # a fusion with weights of its own: trainable while the head is frozen
]


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory) -> Path:
    """best.ckpt of a short run on one draw of the synthetic data (the 'simulation')."""
    root = tmp_path_factory.mktemp("pretrain")
    cfg = compose_train([*BASE, f"paths.cache_dir={root / 'cache'}"], root / "run")
    pipeline.run(cfg)
    return pipeline.run_output_dir(cfg) / "checkpoints" / "best.ckpt"


def _weights(module: torch.nn.Module, prefix: str) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in module.state_dict().items() if k.startswith(prefix)}


def test_a_run_starts_from_the_checkpoints_parts_and_freezes_what_it_is_told(pretrained, tmp_path):
    reference = torch.load(pretrained, map_location="cpu", weights_only=False)["state_dict"]
    overrides = [*BASE, "seed=5", "data.synthetic.seed=3", f"paths.cache_dir={tmp_path / 'cache'}"]
    cfg = compose_train(
        [*overrides, f"init_from={pretrained}", "init_parts=[encoders,temporal]", "init_freeze=[temporal]"],
        tmp_path / "run",
    )
    module = assemble(cfg).module
    estimator = module.estimator
    for key, value in _weights(estimator, "temporal.").items():  # the head is the checkpoint's
        assert torch.equal(value, reference[f"estimator.{key}"]), key
    for key, value in _weights(estimator, "more_members.1.temporal.").items():  # every member's head
        assert torch.equal(value, reference[f"estimator.{key}"]), key
    for key, value in _weights(estimator, "axis_heads.").items():  # the axis heads belong to temporal
        assert torch.equal(value, reference[f"estimator.{key}"]), key
    head = list(estimator.temporal.parameters()) + list(estimator.more_members.parameters())
    assert head and not any(p.requires_grad for p in estimator.temporal.parameters())
    assert not any(p.requires_grad for n, p in estimator.more_members.named_parameters() if ".temporal." in n)
    fusion = list(estimator.fusion.parameters())
    assert fusion and all(p.requires_grad for p in fusion)  # not loaded, not frozen: this run's to train
    assert not any(
        torch.equal(v, reference[f"estimator.{k}"]) for k, v in _weights(estimator, "fusion.").items()
    )
    assert module.provenance["init_from"]["parts"] == ["encoders", "temporal"]
    assert module.provenance["init_from"]["tensors"]["temporal"] > 0


def test_the_run_trains_from_the_checkpoint_and_says_so_in_its_metrics(pretrained, tmp_path):
    cfg = compose_train(
        [*BASE, "data.synthetic.seed=3", f"init_from={pretrained}", f"paths.cache_dir={tmp_path / 'cache'}"],
        tmp_path / "run",
    )
    metrics = pipeline.run(cfg)
    assert metrics["init_from"]["checkpoint"] == str(pretrained) and metrics["test"]["mae"] > 0


def test_another_composition_or_a_bad_part_is_refused_before_training(pretrained, tmp_path):
    other = assemble(
        compose_train(
            ["model=contact_tcn", "debug=fast", f"paths.cache_dir={tmp_path / 'c'}"], tmp_path / "r"
        )
    ).module.estimator
    with pytest.raises(ValueError, match=r"init_from: .* has no encoder slot"):
        load_initial_weights(other, pretrained)
    same = assemble(
        compose_train([*BASE, f"paths.cache_dir={tmp_path / 'c2'}"], tmp_path / "r2")
    ).module.estimator
    with pytest.raises(ValueError, match="init_parts: unknown part 'head'"):
        load_initial_weights(same, pretrained, ["head"])
    with pytest.raises(ValueError, match="init_freeze: 'fusion' is not in init_parts"):
        load_initial_weights(same, pretrained, ["encoders"], ["fusion"])
    everything = compose_train(
        [
            *BASE,
            f"init_from={pretrained}",
            "init_freeze=[encoders,fusion,temporal]",
            f"paths.cache_dir={tmp_path / 'c4'}",
        ],
        tmp_path / "r4",
    )
    with pytest.raises(ValueError, match="init_freeze: .* leaves nothing of this composition to train"):
        assemble(everything)
    with pytest.raises(FileNotFoundError, match="init_from: .* is not a file"):
        load_initial_weights(same, tmp_path / "missing.ckpt")
    wider = assemble(
        compose_train(
            [*BASE, "+model.temporal.proj_dim=32", f"paths.cache_dir={tmp_path / 'c3'}"], tmp_path / "r3"
        )
    ).module.estimator
    with pytest.raises(ValueError, match=r"init_from: 'estimator\.temporal\..*' is .* here but"):
        load_initial_weights(wider, pretrained, ["temporal"])
