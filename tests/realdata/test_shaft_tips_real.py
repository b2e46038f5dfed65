"""Real data: the vision-only shaft-tip locator (data/shaft_tips.py) and the local measures around its tips
(data/local_deformation.py) on frames 200–399 of the shared liver sample, where both da Vinci instruments
converge over the liver and four presses happen.

Measured on all 700 frames (scripts/real_presses.py, rest from the training frames): a tip located in
every frame, per tool in 679 and 662, detected in the frame itself in 590 and 545 (the others coasted). On
this slice: both located in 96 % of the frames, 77 % of the tips detected in their own frame, mean
confidence 0.89, median drift 3.4 px from each tool's usual place; asserted with a margin (75 %, 60 %,
0.7, 8 px).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from forcevision.data.formats.gao2018 import read_gao2018
from forcevision.data.local_deformation import LOCAL_FEATURES, frame_view, local_measures
from forcevision.data.quality import handle_depth_glitches
from forcevision.data.shaft_tips import locate_shaft_tips
from tests.conftest import LIVER_SAMPLE, requires_shared

pytestmark = [requires_shared, pytest.mark.realdata]

FIRST, LAST = 200, 400
PEAK = 372 - FIRST  # the sample's strongest press (65.8 N)


@pytest.fixture(scope="module")
def clip():
    rec = read_gao2018(LIVER_SAMPLE)
    part = slice(FIRST, LAST)
    rec = dataclasses.replace(
        rec, rgb=rec.rgb[part], depth=np.asarray(rec.depth)[part], force=rec.force[part], t=rec.t[part]
    )
    return handle_depth_glitches(rec, action="repair")[0]


@pytest.fixture(scope="module")
def tips(clip):
    return locate_shaft_tips(clip, n_tools=2)


def test_both_instruments_are_located_in_most_frames(tips):
    assert tips.located.all(axis=1).mean() > 0.75
    assert tips.measured.mean() > 0.6
    assert tips.confidence[tips.measured].mean() > 0.7


def test_each_track_keeps_to_one_instrument(tips):
    """The instruments converge from the top and the top right; each track's tip stays near its own place."""
    where = np.nanmedian(tips.pixels, axis=0)  # [2, (u, v)]
    assert np.all((where[:, 0] > 70) & (where[:, 0] < 125) & (where[:, 1] > 30) & (where[:, 1] < 65)), where
    assert np.hypot(*(where[0] - where[1])) > 10.0
    headings = np.degrees(np.arctan2(tips.direction[..., 1], tips.direction[..., 0]))
    assert abs(np.nanmedian(headings[:, 0]) - np.nanmedian(headings[:, 1])) > 45.0
    drift = np.hypot(*(tips.pixels - where[None]).transpose(2, 0, 1))
    assert np.nanmedian(drift) < 8.0


def test_the_tissue_around_the_tips_is_read_at_the_strongest_press(clip, tips):
    scale = np.float32(clip.depth_scale)
    depth = clip.depth[PEAK].astype(np.float32) * scale
    view = frame_view(depth, tips.rest, tips.rest, 0.5 * (clip.intrinsics.fx + clip.intrinsics.fy))
    for tool in np.flatnonzero(tips.located[PEAK]):
        values = dict(zip(LOCAL_FEATURES, local_measures(view, tips.pixels[PEAK, tool]), strict=True))
        assert values["tissue_share"] > 0.3
        assert np.isfinite(values["annulus_mm"]) and np.isfinite(values["volume_cm3"])
        assert 0.8 < view.mm_per_px(tips.pixels[PEAK, tool]) < 1.6  # ~0.73 m away at f ≈ 583 px
