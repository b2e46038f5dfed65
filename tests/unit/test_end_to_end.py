"""End-to-end clips and staged windows predict the same forces for the same frozen weights."""

from __future__ import annotations

import numpy as np
import torch

from forcevision.data.clips import ClipDataset, collate_clips, consecutive_runs
from forcevision.lit.datamodule import ForceDataModule
from forcevision.train import prepare


def test_consecutive_runs():
    runs = consecutive_runs(np.array([3, 4, 5, 9, 10, 20]))
    assert [r.tolist() for r in runs] == [[3, 4, 5], [9, 10], [20]]


def _predictions(module, loader) -> dict[tuple[int, int], float]:
    out = {}
    module.eval()
    with torch.no_grad():
        for batch in loader:
            pred, info = module._normalised(batch)
            for rec, frame, p in zip(
                info["recording"].tolist(), info["frame"].tolist(), pred.tolist(), strict=True
            ):
                out[(rec, frame)] = p
    return out


def test_staged_and_end_to_end_predict_the_same(compose):
    cfg = compose(
        ["experiment=rpctcn_liver", "debug=fast", "extract.precision=32", "data.synthetic.n_recordings=2"]
    )
    module, staged_dm = prepare(cfg)  # frozen encoders, features cached, standardisers set
    clips_dm = ForceDataModule(
        staged_dm.cfg,
        staged_dm.spec.lookbehind,
        staged_dm.spec.lookahead,
        staged_dm.keys,
        recordings=staged_dm.recordings,
        clip_centres=5,
    )
    clips_dm.setup()
    for split in ("train", "val", "test"):
        staged = _predictions(module, staged_dm.loader(split))
        clipped = _predictions(module, clips_dm.loader(split))
        assert staged.keys() == clipped.keys() and len(staged) > 0
        keys = sorted(staged)
        np.testing.assert_allclose(
            [clipped[k] for k in keys], [staged[k] for k in keys], rtol=1e-4, atol=1e-4
        )


def test_each_frame_of_a_clip_is_encoded_once(compose):
    cfg = compose(["experiment=pc_tcn_liver", "debug=fast"])
    module, dm = prepare(cfg)
    ds = ClipDataset(dm.recordings, dm.splits["train"], 7, 7, centres=8, keys=["points"], points=dm.points)
    batch = collate_clips([ds[0], ds[1]])
    n_frames = batch["points"].shape[0] * batch["points"].shape[1]
    seen = []
    handle = module.estimator.encoders["points"].register_forward_pre_hook(
        lambda m, a: seen.append(a[0].shape[0])
    )
    try:
        with torch.no_grad():
            pred = module.eval()(batch)
    finally:
        handle.remove()
    assert seen == [n_frames]  # one encoder pass over the (padded) clips, not one per window
    longest = max(len(ds.clips[0][1]), len(ds.clips[1][1]))
    assert n_frames == 2 * (longest + 14)
    assert pred.shape == (int(batch["valid"].sum()),) == (len(ds.clips[0][1]) + len(ds.clips[1][1]),)
