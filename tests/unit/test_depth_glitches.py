"""Depth glitches (issue 9): whole-frame depth jumps are found without labels, repaired, and keyed apart."""

from __future__ import annotations

import numpy as np
import pytest

from forcevision.data.features import recording_fingerprint
from forcevision.data.quality import depth_glitches, handle_depth_glitches
from forcevision.synth.generate import generate_recordings


@pytest.fixture(scope="module")
def pressed():
    """A synthetic recording with presses (indentation moves part of the image, never all of it)."""
    return generate_recordings(n_recordings=1, frames=120, rgb_size=32, depth_size=48)[0]


def glitched(rec, frames, factor=1.048):
    depth = rec.depth.astype(np.float64)
    depth[frames] *= factor  # the real sample's glitches: the whole frame ~4.8 % farther
    out = rec.__class__(**{**rec.__dict__, "depth": depth.astype(np.uint16), "meta": dict(rec.meta)})
    return out


def test_presses_are_not_glitches_and_injected_glitches_are_found_exactly(pressed):
    assert not depth_glitches(pressed.depth, pressed.depth_scale).any()
    frames = [10, 11, 40, 77]
    mask = depth_glitches(glitched(pressed, frames).depth, pressed.depth_scale)
    assert np.flatnonzero(mask).tolist() == frames


def test_repair_takes_the_nearest_good_frame_and_keep_only_counts(pressed):
    bad = glitched(pressed, [10, 11, 40])
    kept, count = handle_depth_glitches(bad, "keep")
    assert count == 3 and kept is bad
    repaired, count = handle_depth_glitches(bad, "repair")
    assert count == 3 and repaired.meta["depth_glitches_repaired"] == 3
    np.testing.assert_array_equal(repaired.depth[10], bad.depth[9])
    np.testing.assert_array_equal(repaired.depth[11], bad.depth[12])
    np.testing.assert_array_equal(repaired.depth[40], bad.depth[39])
    np.testing.assert_array_equal(repaired.depth[50], bad.depth[50])
    np.testing.assert_array_equal(repaired.force, bad.force)  # labels are never read or changed
    assert bad.depth[10].mean() != repaired.depth[10].mean()  # the source is left as it was
    assert recording_fingerprint(repaired) != recording_fingerprint(bad)  # no stale cached features


def test_bad_options_name_the_key(pressed):
    with pytest.raises(ValueError, match="data.depth_glitches.action"):
        handle_depth_glitches(pressed, "fix")
    with pytest.raises(ValueError, match="threshold_mm"):
        depth_glitches(pressed.depth, pressed.depth_scale, threshold_mm=0)


def test_the_data_module_counts_and_repairs_as_configured(pressed):
    from forcevision.lit.datamodule import ForceDataModule

    bad = glitched(pressed, [30, 31])
    cfg = {"batch_size": 4, "depth_glitches": {"action": "repair"}}
    dm = ForceDataModule(cfg, 7, 7, ["points"])
    repaired = dm._handle_depth_glitches([bad])
    assert dm.depth_glitches == {bad.name: 2}
    np.testing.assert_array_equal(repaired[0].depth[30], bad.depth[29])
    with pytest.raises(ValueError, match="data.depth_glitches.thresh"):
        ForceDataModule({"depth_glitches": {"thresh": 3}}, 7, 7, ["points"])._handle_depth_glitches([bad])
