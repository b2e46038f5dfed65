"""Staged training encodes every frame exactly once (the reference code encodes each 15 times)."""

from __future__ import annotations

import numpy as np
from torch.nn.modules.module import register_module_forward_pre_hook

from forcevision.models.base import Encoder
from forcevision.runner.assemble import assemble


def test_staged_extraction_encodes_each_frame_once(compose):
    cfg = compose(["experiment=rpctcn_liver", "debug=fast", "data.synthetic.n_recordings=2"])
    calls: dict[str, int] = {}

    def count(module, args):
        if isinstance(module, Encoder):
            calls[module.input_key] = calls.get(module.input_key, 0) + int(args[0].shape[0])

    handle = register_module_forward_pre_hook(count)
    try:
        parts = assemble(cfg)
        module, dm = parts.module, parts.datamodule
    finally:
        handle.remove()

    needed = dm.frames_needed()
    n_frames = sum(len(v) for v in needed.values())
    n_windows = sum(len(i) for s in ("train", "val", "test") for _, i in dm.splits[s])
    assert calls == {"rgb": n_frames, "points": n_frames}
    assert n_frames < 15 * n_windows  # the per-window way would encode 15 × n_windows frames
    for rec, frames in needed.items():  # every needed frame has features, nothing else does
        feats = dm.features[rec]["rgb"]
        assert np.isfinite(feats[frames]).all()
        others = np.setdiff1d(np.arange(len(feats)), frames)
        assert np.isnan(feats[others]).all()
    batch = next(iter(dm.loader("train")))
    assert batch["features"]["rgb"].shape[1:] == (15, 4096)
    assert batch["features"]["points"].shape[1:] == (15, 512)
    assert module.estimator.fusion.out_dim == 4608  # derived, never typed


def _count_encoded(fn):
    calls: dict[str, int] = {}

    def count(module, args):
        if isinstance(module, Encoder):
            calls[module.input_key] = calls.get(module.input_key, 0) + int(args[0].shape[0])

    handle = register_module_forward_pre_hook(count)
    try:
        result = fn()
    finally:
        handle.remove()
    return calls, result


def test_second_staged_run_with_another_head_reuses_the_cache(compose, tmp_path):
    cache = f"paths.cache_dir={tmp_path / 'shared-cache'}"
    first = compose(["experiment=rpctcn_liver", "debug=fast", cache])
    calls, parts1 = _count_encoded(lambda: assemble(first))
    dm1 = parts1.datamodule
    assert calls["rgb"] > 0 and calls["points"] > 0
    second = compose(["experiment=rpctcn_liver", "debug=fast", "model/temporal=lstm", cache])
    calls, parts2 = _count_encoded(lambda: assemble(second))
    module, dm2 = parts2.module, parts2.datamodule
    assert calls == {}  # zero encoder calls: every frame came from the cache
    for slot in ("rgb", "points"):
        np.testing.assert_array_equal(dm1.features[0][slot], dm2.features[0][slot])
    assert module.hparams.model["temporal"]["name"] == "lstm"
    # another encoder config is another key: it must encode again
    third = compose(["experiment=rpctcn_liver", "debug=fast", "model.encoders.rgb.feature=fc7", cache])
    calls, _ = _count_encoded(lambda: assemble(third))
    assert calls.get("rgb", 0) > 0 and "points" not in calls


def test_an_encoder_starts_from_the_same_weights_in_every_composition():
    from forcevision.models.estimator import ForceEstimator

    pc = ForceEstimator({"points": {"name": "pointnet"}}, {"name": "concat"}, {"name": "tcn"}, seed=3)
    both = ForceEstimator(
        {"depth": {"name": "depth_cnn"}, "points": {"name": "pointnet"}},
        {"name": "concat"},
        {"name": "tcn"},
        seed=3,
    )
    for (k, a), (_, b) in zip(
        pc.encoders["points"].state_dict().items(), both.encoders["points"].state_dict().items(), strict=True
    ):
        assert a.equal(b), k
    other = ForceEstimator({"points": {"name": "pointnet"}}, {"name": "concat"}, {"name": "tcn"}, seed=4)
    first = next(iter(pc.encoders["points"].state_dict()))
    assert not other.encoders["points"].state_dict()[first].equal(pc.encoders["points"].state_dict()[first])
