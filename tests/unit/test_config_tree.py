"""The config tree states each default once: the synthetic generator's options have one home."""

from __future__ import annotations

from omegaconf import OmegaConf

from tests.conftest import compose_train


def test_synth_cli_and_training_data_share_the_generator_defaults(tmp_path):
    synth = OmegaConf.to_container(compose_train(["out=x"], tmp_path, config_name="synth"), resolve=False)
    data = OmegaConf.to_container(compose_train([], tmp_path).data.synthetic, resolve=True)
    options = {k: v for k, v in synth.items() if k not in ("out", "quiet", "hydra", "layout", "ros_version", "baseline")}
    assert options == data and data["frames"] == 400 and data["preset"] == "liver"
    phantom = compose_train(["data=synthetic_phantom"], tmp_path).data.synthetic
    assert phantom.preset == "phantom" and phantom.frames == data["frames"]
