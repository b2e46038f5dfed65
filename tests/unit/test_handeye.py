"""Hand-eye calibration from the recording (data/handeye.py) and the depth-only tool-tip locator it reads
(data/tool_tip.py): the estimate against the synthetic truth, the refusals, Kabsch and RANSAC."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from forcevision.data.features import recording_fingerprint
from forcevision.data.handeye import (
    HandEyeError,
    attach_estimated_calibration,
    calibration_error,
    estimate_calibration,
    kabsch,
    ransac_rigid,
    rotation_error_deg,
)
from forcevision.data.tool_tip import locate_tool_tips, locator_error_mm, rest_depth_far
from forcevision.synth.generate import generate_recordings


@pytest.fixture(scope="module")
def recordings():
    """Two short benchmark recordings: probe seen from above, grasper from a tilted view."""
    return generate_recordings(preset="liver", n_recordings=2, frames=150, seed=0, progress=lambda n: None)


@pytest.fixture(scope="module")
def tracks(recordings):
    return [locate_tool_tips(rec) for rec in recordings]


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("index", [0, 1])
def test_estimate_matches_the_true_calibration(recordings, tracks, index):
    rec = recordings[index]
    est = estimate_calibration(rec, track=tracks[index])
    err = calibration_error(est, rec.meta["camera_from_specimen"])
    assert err["rotation_deg"] <= 1.0
    assert err["translation_mm"] <= 2.0
    assert est.residual_rms_mm < 1.5
    assert est.inliers >= 0.6 * est.frames_located
    assert est.kinematic_point == "bottom"  # the synthetic state holds the bottom of the tip sphere
    assert np.isclose(np.linalg.det(est.rotation), 1.0)


def test_the_tip_radius_does_not_bias_the_translation(recordings, tracks):
    """Registering the bottom point as if it were the centre shifts the translation by about a radius."""
    rec = recordings[0]
    right = calibration_error(estimate_calibration(rec, track=tracks[0]), rec.meta["camera_from_specimen"])
    wrong = calibration_error(
        estimate_calibration(rec, track=tracks[0], kinematic_point="centre"), rec.meta["camera_from_specimen"]
    )
    assert wrong["translation_mm"] > right["translation_mm"] + 0.5 * 1000 * tracks[0].radius


@pytest.mark.parametrize("index", [0, 1])
def test_locator_error_is_bounded(recordings, tracks, index):
    rec, track = recordings[index], tracks[index]
    err = locator_error_mm(rec, track)
    assert err["located"] >= 0.9 * len(rec)
    assert err["median_mm"] < 1.5
    assert err["p90_mm"] < 5.0
    assert track.confidence[track.visible].min() > 0
    assert np.isnan(track.points[~track.visible]).all()


def test_locator_needs_no_kinematics(recordings, tracks):
    rec = dataclasses.replace(recordings[0], state=None, meta={})
    track = locate_tool_tips(rec, tip_radius=tracks[0].radius)
    assert track.frames_located >= 0.9 * len(rec)
    np.testing.assert_allclose(track.centres, tracks[0].centres, equal_nan=True)


def test_locator_refuses_a_recording_without_depth(recordings):
    rec = recordings[0]
    rgb_only = dataclasses.replace(rec, depth=np.zeros((len(rec), 0, 0), np.uint16))
    with pytest.raises(ValueError, match="synth-liver-0-0.*depth"):
        locate_tool_tips(rgb_only)
    with pytest.raises(ValueError, match="tip_radius"):
        locate_tool_tips(rec, tip_radius=6.0)  # millimetres, not metres


def test_attach_writes_the_calibration_as_to_meta_does(recordings, tracks):
    rec = dataclasses.replace(recordings[0], meta=dict(recordings[0].meta))
    attach_estimated_calibration(rec, track=tracks[0])
    pose = rec.meta["camera_from_specimen"]
    assert set(pose) == {"origin", "axes", "camera_from_robot"}
    mat = np.asarray(pose["camera_from_robot"])
    np.testing.assert_allclose(np.asarray(pose["axes"]), mat[:3, :3].T)
    np.testing.assert_allclose(np.asarray(pose["origin"]), mat[:3, 3])
    assert rec.meta["calibration_source"] == "estimate"
    summary = rec.meta["calibration_estimate"]
    assert {"residual_mm", "inliers", "frames_located", "frames_used"} <= set(summary)
    true_pose = recordings[0].meta["camera_from_specimen"]
    assert np.abs(np.asarray(pose["origin"]) - np.asarray(true_pose["origin"])).max() < 0.002
    with pytest.raises(ValueError, match="unknown option.*tip_raduis"):
        attach_estimated_calibration(rec, tip_raduis=0.006)


def test_refuses_a_recording_without_a_visible_tool(recordings):
    rec = recordings[0]
    rest = np.round(rest_depth_far(rec.depth)).astype(np.uint16)
    no_tool = dataclasses.replace(rec, depth=np.broadcast_to(rest, rec.depth.shape).copy())
    with pytest.raises(HandEyeError, match=r"synth-liver-0-0.*located in 0 of 150.*not visible enough"):
        estimate_calibration(no_tool)


def test_refuses_scrambled_kinematics(recordings, tracks):
    rec = recordings[0]
    scrambled = dataclasses.replace(rec, state=rec.state[np.random.default_rng(0).permutation(len(rec))])
    with pytest.raises(HandEyeError, match="synth-liver-0-0.*rigid motion explains only"):
        estimate_calibration(scrambled, track=tracks[0])


def test_refuses_degenerate_tip_positions(recordings, tracks):
    rec = recordings[0]
    still = rec.state.copy()
    still[:, :3] = still[0, :3]
    with pytest.raises(HandEyeError, match="synth-liver-0-0.*one point"):
        estimate_calibration(dataclasses.replace(rec, state=still), track=tracks[0])
    line = rec.state.copy()
    line[:, :3] = still[0, :3] + np.linspace(0, 0.05, len(rec))[:, None] * np.array([0.6, 0.8, 0.0])
    with pytest.raises(HandEyeError, match="nearly a line"):
        estimate_calibration(dataclasses.replace(rec, state=line), track=tracks[0])


def test_refuses_a_residual_above_the_limit_and_no_state(recordings, tracks):
    rec = recordings[0]
    with pytest.raises(HandEyeError, match="synth-liver-0-0.*residual.*max_residual_mm"):
        estimate_calibration(rec, track=tracks[0], max_residual_mm=0.05)
    with pytest.raises(HandEyeError, match="synth-liver-0-0.*no robot state"):
        estimate_calibration(dataclasses.replace(rec, state=None), track=tracks[0])


@pytest.mark.parametrize("seed", range(5))
def test_kabsch_recovers_a_random_rigid_motion(seed):
    rng = np.random.default_rng(seed)
    rot, t = _random_rotation(rng), rng.normal(0, 0.5, 3)
    src = rng.normal(0, 0.05, (40, 3))
    got_rot, got_t = kabsch(src, src @ rot.T + t)
    np.testing.assert_allclose(got_rot, rot, atol=1e-9)
    np.testing.assert_allclose(got_t, t, atol=1e-9)
    assert rotation_error_deg(got_rot, rot) < 1e-5


@pytest.mark.parametrize("seed", range(5))
def test_ransac_recovers_a_rigid_motion_among_outliers(seed):
    rng = np.random.default_rng(seed)
    rot, t = _random_rotation(rng), rng.normal(0, 0.5, 3)
    src = rng.uniform(-0.03, 0.03, (120, 3))
    dst = src @ rot.T + t + rng.normal(0, 0.0003, src.shape)
    bad = rng.random(len(src)) < 0.35
    dst[bad] += rng.uniform(-0.05, 0.05, (int(bad.sum()), 3))
    got_rot, got_t, inl = ransac_rigid(src, dst, threshold=0.002, iterations=300, seed=seed)
    assert rotation_error_deg(got_rot, rot) < 0.5
    assert np.linalg.norm(got_t - t) < 0.001
    far = np.linalg.norm(dst - (src @ rot.T + t), axis=1) > 0.003
    assert not inl[far].any() and inl[~bad].mean() > 0.95


def test_kabsch_and_ransac_on_bad_input():
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        kabsch(np.zeros((2, 3)), np.zeros((2, 3)))
    line = np.linspace(0, 1, 20)[:, None] * np.array([1.0, 2.0, 3.0])
    _, _, inl = ransac_rigid(line, line, threshold=0.001)
    assert not inl.any()  # no triangle tall enough: no model, rather than an arbitrary rotation
    reflected = np.random.default_rng(0).normal(size=(10, 3))
    rot, _ = kabsch(reflected, reflected * np.array([1.0, 1.0, -1.0]))
    assert np.isclose(np.linalg.det(rot), 1.0)


def test_the_feature_cache_keys_the_calibration_and_the_state(recordings, tracks):
    """An estimated calibration must not reuse the indentation features cached for the true one."""
    rec = recordings[0]
    estimated = attach_estimated_calibration(dataclasses.replace(rec, meta=dict(rec.meta)), track=tracks[0])
    assert recording_fingerprint(estimated) != recording_fingerprint(rec)
    moved = dataclasses.replace(rec, state=rec.state + np.float32(0.001))
    assert recording_fingerprint(moved) != recording_fingerprint(rec)
