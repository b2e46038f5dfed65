"""Encoder slots compiled by inductor and as torch int8 (PT2E): PointNet's linear form is the same function,
a stream with both kinds of slot gives the fp32 stream's forces, and bad calibration input is refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from forcevision.benchmarks import goals, stream
from forcevision.benchmarks.inputs import sample_frames
from forcevision.models.encoders.pointnet import PointNetEncoder

#: a small timm image slot beside a small PointNet (the lite stream's composition, tiny)
TINY_RGB_POINTS = {
    "encoders": {
        "rgb": {"name": "timm", "arch": "test_resnet", "pretrained": False, "input_size": 16},
        "points": {"name": "pointnet", "out_dim": 16},
    },
    "fusion": {"name": "concat"},
    "temporal": {"name": "tcn", "window": 3, "channels": [8], "kernels": [3], "causal": True},
}


@settings(max_examples=12, deadline=None)
@given(
    displacement=st.booleans(),
    transforms=st.booleans(),
    points=st.integers(1, 64),
    seed=st.integers(0, 2**16),
)
def test_pointnet_as_linear_layers_is_the_same_function(displacement, transforms, points, seed):
    torch.manual_seed(seed)
    encoder = PointNetEncoder(out_dim=32, displacement=displacement, transforms=transforms)
    for bn in (m for m in encoder.modules() if isinstance(m, torch.nn.BatchNorm1d)):  # non-trivial statistics
        bn.running_mean.uniform_(-1, 1)
        bn.running_var.uniform_(0.5, 2)
    encoder.eval()
    x = torch.randn(2, points, encoder.in_channels) * 0.05
    with torch.no_grad():
        torch.testing.assert_close(encoder.linear_form()(x), encoder(x), rtol=1e-5, atol=1e-5)


def test_the_linear_form_needs_eval_mode_and_leaves_the_encoder_as_it_was():
    encoder = PointNetEncoder(out_dim=8)
    with pytest.raises(ValueError, match="eval mode"):
        encoder.train().linear_form()
    linear = encoder.eval().linear_form()
    with torch.no_grad():
        linear.fc[0].weight.zero_()
    assert encoder.fc[0].weight.abs().sum() > 0  # a copy


def test_a_torch_int8_encoder_refuses_too_few_calibration_inputs():
    from forcevision.inference.torch_slots import torch_int8_encoder

    with pytest.raises(ValueError, match=r"at least 4 calibration inputs.*batch=4"):
        torch_int8_encoder(PointNetEncoder(out_dim=8).eval(), torch.randn(3, 16, 3), batch=4)


def test_compiled_and_torch_int8_slots_stream_the_fp32_streams_forces():
    """The image slot compiled by inductor (fp32) and PointNet as torch int8 (calibrated on the bench's own
    clouds): the forces near the eager fp32 stream's, every slot's preparation recorded apart from the rate,
    and none of it counted as onnxruntime (the kernel limits bind it)."""
    frames, rec = sample_frames(None, 12)
    common = {"warmup": 2, "int8_calibration": 4}
    fp32 = stream.stream_rate(TINY_RGB_POINTS, frames, rec, "32", **common)
    precision = {"rgb": stream.INDUCTOR, "points": stream.INT8_INDUCTOR}
    got = stream.stream_rate(TINY_RGB_POINTS, frames, rec, precision, **common)
    assert got["precision"] == precision and goals.precision_class(got["precision"]) == "int8"
    assert not goals.uses_onnxruntime(got)
    made = got["int8"]["slots"]
    assert made["rgb"]["precision"] == "32" and made["points"]["precision"] == "int8"
    assert (
        made["points"]["calibration_inputs"] == 4
        and 0 <= made["points"]["calibration_relative_difference"] < 0.2
    )
    assert len(got["forces"]) == len(fp32["forces"]) > 0 and np.isfinite(got["forces"]).all()
    # untrained model, target std 1 N: int8 PointNet features within a few % keep forces within 0.1 N
    assert stream.difference_to(fp32, got)["max_abs_diff"] <= 0.1


def test_the_stream_configurations_name_torch_engines_and_resolve_them_as_given():
    kept, _ = stream.resolved_configs("lite_pointnet_causal")
    compiled = kept["torch, lite0 compiled, PointNet int8 (inductor)"]
    assert compiled == ({"rgb": stream.INDUCTOR, "points": stream.INT8_INDUCTOR}, False, ())
    assert goals.precision_class(compiled[0]) == "int8"
    assert goals.precision_class({"rgb": stream.INDUCTOR}) == "fp32"


def test_the_stream_command_runs_pointnet_as_torch_int8_calibrated_on_the_replayed_recording(tmp_path):
    """``stream precision={points: int8-inductor}``: PointNet as a torch int8 runner calibrated on clouds of
    the replayed recording's frames (its intrinsics), the head in torch; forces close to fp32's."""
    from forcevision.inference.backends import SlotBackends
    from forcevision.inference.replay import stream_backend
    from forcevision.inference.stream import StreamingPredictor, recording_frame
    from forcevision.lit.module import ForceLitModule
    from forcevision.synth.generate import generate_recordings
    from tests.conftest import compose_train

    torch.manual_seed(0)
    module = ForceLitModule(
        model={
            "encoders": {"points": {"name": "pointnet", "out_dim": 16}},
            "fusion": {"name": "concat"},
            "temporal": {"name": "tcn", "window": 3, "channels": [8], "kernels": [3]},
        },
        targets={"mean": 1.5, "std": 4.0, "max_abs_force": 60.0},
        provenance={"points": {"n": 64}, "extract_precision": "32"},
    ).eval()
    rec = generate_recordings(n_recordings=1, frames=12, rgb_size=32, depth_size=24)[0]
    base = ["ckpt_path=x", "source=x", "int8_calibration_frames=8"]
    forces = {}
    for precision in ("32", "{points: int8-inductor}"):
        cfg = compose_train([*base, f"precision={precision}"], tmp_path / "stream", "stream")
        backend = stream_backend(module, cfg, rec)
        assert isinstance(backend, SlotBackends) == (precision != "32")
        predictor = StreamingPredictor(backend, intrinsics=rec.intrinsics, depth_scale=rec.depth_scale)
        out = [predictor.push(recording_frame(rec, i)) for i in range(len(rec))]
        forces[precision] = np.array([p.force for p in out if p is not None])
    got, fp32 = forces["{points: int8-inductor}"], forces["32"]
    assert len(got) == len(fp32) > 0 and np.isfinite(got).all()
    assert np.abs(got - fp32).max() <= 0.05 * 4.0  # 5 % of the target std (4 N)
