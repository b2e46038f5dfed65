"""End-to-end clips and staged windows predict the same forces for the same frozen weights."""
# assemble() alone (no fit): trainer.fast_dev_run=false keeps the whole tiny splits, which fast_dev_run would cut
# to the first batch (pipeline.quick_check_targets)

from __future__ import annotations

import numpy as np
import torch

from forcevision.data.clips import ClipDataset, collate_clips, consecutive_runs
from forcevision.lit.datamodule import ForceDataModule
from forcevision.runner.assemble import assemble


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
        [
            "experiment=rpctcn_liver",
            "debug=fast",
            "trainer.fast_dev_run=false",
            "data.synthetic.n_recordings=2",
        ]
    )
    parts = assemble(cfg)  # frozen encoders, features cached, standardisers set
    module, staged_dm = parts.module, parts.datamodule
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
    cfg = compose(["model=pc_tcn", "debug=fast", "trainer.fast_dev_run=false"])
    parts = assemble(cfg)
    module, dm = parts.module, parts.datamodule
    ds = ClipDataset(dm.recordings, dm.splits["train"], dm.spec, centres=8, keys=["points"], points=dm.points)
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
    real = len(ds.clips[0][1]) + 14 + len(ds.clips[1][1]) + 14
    assert seen == [real]  # one encoder pass over the real frames of the clips, not one per window
    assert int(batch["frame_valid"].sum()) == real
    longest = max(len(ds.clips[0][1]), len(ds.clips[1][1]))
    assert n_frames == 2 * (longest + 14)
    assert pred.shape == (int(batch["valid"].sum()),) == (len(ds.clips[0][1]) + len(ds.clips[1][1]),)


def test_padding_frames_never_enter_batchnorm_statistics(compose):
    """A batch of clips of unequal length updates BN running stats exactly as its real frames alone do."""
    cfg = compose(
        [
            "experiment=explore/deformation_tcn_liver",
            "debug=fast",
            "trainer.fast_dev_run=false",
            "data.synthetic.frames=96",
        ]
    )
    parts = assemble(cfg)
    module, dm = parts.module, parts.datamodule
    assert cfg.train_mode == "end_to_end"
    ds = ClipDataset(
        dm.recordings, dm.splits["train"], dm.spec, centres=8, keys=["deformation"], points=dm.points
    )
    lengths = [len(c[1]) for c in ds.clips]
    short = next(i for i, n in enumerate(lengths) if n < max(lengths))
    long_ = lengths.index(max(lengths))
    batch = collate_clips([ds[long_], ds[short]])
    assert not bool(batch["frame_valid"].all())  # the short clip is padded
    est = module.estimator
    bns = [m for m in est.modules() if isinstance(m, torch.nn.BatchNorm1d | torch.nn.BatchNorm2d)]
    assert bns

    def fresh_stats():
        for m in bns:
            m.reset_running_stats()
            m.momentum = None  # cumulative average: the stats are exactly those of this one batch
        est.train()

    fresh_stats()
    est.forward_clip(batch)
    padded = [m.running_mean.clone() for m in bns]
    fresh_stats()
    # encoder BN: all real frames in one pass; head BN: all real windows in one pass
    real = batch["frame_valid"].reshape(-1)
    x = batch["deformation"].reshape(-1, *batch["deformation"].shape[2:])[real]
    feats = est.encoders["deformation"](x)
    full = feats.new_zeros(real.shape[0], feats.shape[-1])
    full[real] = feats
    fused = est.fusion(
        {"deformation": est.standardisers["deformation"](full.reshape(2, -1, feats.shape[-1]))}
    )
    w = est.temporal.receptive_field
    windows = fused.unfold(1, w, 1).permute(0, 1, 3, 2)[batch["valid"]]
    est.temporal(windows)
    for a, m in zip(padded, bns, strict=True):
        torch.testing.assert_close(a, m.running_mean, rtol=1e-5, atol=1e-6)


def test_end_to_end_standardisers_come_from_training_frames(compose):
    cfg = compose(["experiment=explore/deformation_tcn_liver", "debug=fast", "trainer.fast_dev_run=false"])
    module = assemble(cfg).module
    std = module.estimator.standardisers["deformation"]
    assert not torch.allclose(std.mean, torch.zeros_like(std.mean))  # not left at identity
    assert not torch.allclose(std.std, torch.ones_like(std.std))
