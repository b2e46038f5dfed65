"""Stereo endoscopes: depth from a calibrated pair (forcevision.data.stereo_depth), the stereo calibration
file, the format=stereo reader and ingest, and the synthetic stereo rig (forcevision.synth.stereo)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from forcevision.data.formats.stereo import StereoFormatError, read_stereo
from forcevision.data.formats.stereo_calibration import (
    StereoCalibrationError,
    read_stereo_calibration,
    write_stereo_calibration,
)
from forcevision.data.ingest import INGEST_FORMATS, OPTIONS, ingest
from forcevision.data.stereo_depth import DEFAULT_PARAMS, StereoCalibration, StereoRig, stereo_depth
from forcevision.data.store import open_store
from forcevision.synth.generate import generate_recordings
from forcevision.synth.stereo import generate_stereo_recordings, write_stereo_layout
from forcevision.utils.paths import config_dir

#: median |stereo − true depth| over the tissue's valid pixels, mm: measured 1.6–2.5 mm on the four views at
#: the 40 mm baseline (bench/stereo.py); twice that leaves room for other CPUs' rounding
TISSUE_ERROR_MM = 5.0


@pytest.fixture(scope="module")
def pairs():
    """One short synthetic stereo recording per viewpoint (liver, 224² RGB, default 40 mm baseline)."""
    return generate_stereo_recordings(preset="liver", n_recordings=4, frames=12, progress=lambda n: None)


def test_sgbm_depth_on_the_synthetic_pair_is_within_a_few_mm_over_the_tissue(pairs) -> None:
    for pair in pairs:
        rec = pair.recording
        rig = StereoRig(pair.calibration)
        errors, shares = [], []
        for i in (0, 6, 11):
            depth, valid = rig.depth(rec.rgb[i], pair.right[i])
            tissue = pair.tissue[i]
            seen = valid & tissue
            errors.append(np.median(np.abs(depth[seen] - pair.true_depth[i][seen])) * 1000)
            shares.append(seen.sum() / tissue.sum())
        view = rec.meta["view"]
        assert np.median(errors) < TISSUE_ERROR_MM, (view, errors)
        assert np.median(shares) > 0.6, (view, shares)  # the left border has no full search range


def test_the_stereo_hook_leaves_the_recordings_unchanged(pairs) -> None:
    plain = generate_recordings(preset="liver", n_recordings=2, frames=12, progress=lambda n: None)
    for a, pair in zip(plain, pairs, strict=False):
        b = pair.recording
        for key in ("rgb", "depth", "force", "t", "state"):
            assert np.array_equal(getattr(a, key), getattr(b, key)), key
        assert a.meta == b.meta


def texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    """A random texture, slightly blurred (matchable at sub-pixel precision), RGB uint8."""
    rng = np.random.default_rng(seed)
    grey = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 1.0)
    return np.repeat(np.clip(grey, 0, 255).astype(np.uint8)[..., None], 3, axis=-1)


def plane_rig(turned: bool = True) -> StereoCalibration:
    """A 160×120 rig, the right camera 5 cm to the right; ``turned``: also turned by ~6° and 1 mm ahead (a
    rig that needs rectifying), else an ideal side-by-side pair."""
    k = np.array([[200.0, 0.0, 82.0], [0.0, 201.0, 58.0], [0.0, 0.0, 1.0]])
    rot = cv2.Rodrigues(np.deg2rad([0.4, 6.0, 0.2]))[0] if turned else np.eye(3)
    t = np.array([-0.05, 0.0, 0.001 if turned else 0.0])
    return StereoCalibration(k, np.zeros(5), k.copy(), np.zeros(5), rot, t, (160, 120))


def plane_pair(calib: StereoCalibration, z: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """A textured plane z = ``z`` (left camera frame) seen by both cameras (the plane-induced homography)."""
    left = texture(120, 160)
    n = np.array([[0.0, 0.0, 1.0]])
    h = calib.K2 @ (calib.R + calib.T.reshape(3, 1) @ n / z) @ np.linalg.inv(calib.K1)
    right = cv2.warpPerspective(left, h, calib.image_size, flags=cv2.INTER_LINEAR)
    return left, right


def test_a_turned_right_camera_is_rectified_and_the_depth_registered_to_the_left_camera() -> None:
    calib = plane_rig()
    rig = StereoRig(calib, num_disparities=48)
    r1, p1 = rig.rectified["R1"], rig.rectified["P1"]
    assert np.degrees(np.arccos((np.trace(r1) - 1) / 2)) > 2  # the rectified frame is turned from the left's
    # the exact disparity of the plane z = 0.5 (left frame) in the rectified images → the left camera's depth
    u, v = np.meshgrid(np.arange(160.0), np.arange(120.0))
    rays = np.stack([(u - p1[0, 2]) / p1[0, 0], (v - p1[1, 2]) / p1[1, 1], np.ones_like(u)], -1)
    rect_z = 0.5 / (rays @ r1)[..., 2]  # rectified depth varies across the image: the plane is tilted there
    assert np.ptp(rect_z) > 0.02
    depth, ok = rig.to_left((rig.focal * rig.baseline / rect_z).astype(np.float32), np.ones((120, 160), bool))
    assert ok.mean() > 0.9 and np.abs(depth[ok] - 0.5).max() < 1e-3
    # the whole pipeline: SGBM's sub-pixel error (pixel locking, ≲ 0.25 px) is ≲ 1 % of the depth here
    left, right = plane_pair(calib, 0.5)
    depth, valid = stereo_depth(left, right, calib, num_disparities=48)
    assert valid.mean() > 0.4
    assert np.median(np.abs(depth[valid] - 0.5)) < 0.006
    assert np.all(depth[~valid] == 0)


def test_invalid_pixels_are_marked_zero_depth() -> None:
    calib = plane_rig(turned=False)
    left, right = plane_pair(calib, 0.5)
    _, valid = stereo_depth(left, left, calib, num_disparities=48)  # identical eyes: disparity 0, no depth
    assert not valid.any()
    period = np.sign(np.sin(2 * np.pi * np.arange(160) / 6))[None, :, None]
    stripes = (128 + 100 * period).astype(np.uint8)  # repeats within the search range: ambiguous
    ambiguous_l, ambiguous_r = left.copy(), right.copy()
    ambiguous_l[30:90, 60:140] = stripes[:, 60:140]
    ambiguous_r[30:90, 40:120] = stripes[:, 40:120]  # the same plane, 20 px of disparity
    rig = StereoRig(calib, num_disparities=48)
    depth, valid = rig.depth(ambiguous_l, ambiguous_r)
    assert valid[35:85, 70:130].mean() < 0.1
    # the plane's disparity is ~20 px: the first 20 columns are out of the right eye's view, those after are
    # matched although SGBM searches no full range there (both images are padded)
    assert not valid[:, :20].any() and valid[5:-5, 26:48].mean() > 0.8
    lenient, strict = (
        StereoRig(calib, num_disparities=48, uniqueness_ratio=u).depth(left, right)[1] for u in (0, 30)
    )
    assert strict.sum() < lenient.sum()
    assert np.all(depth[~valid] == 0)
    occluded = right.copy()
    occluded[30:90, 40:100] = texture(60, 60, seed=7)  # the right eye sees something else there
    share = {
        check: StereoRig(calib, num_disparities=48, lr_check=check)
        .depth(left, occluded)[1][35:85, 85:120]
        .mean()
        for check in ("full", "off")
    }
    assert share["full"] < 0.2 and share["full"] < share["off"], share


def write_fs(path: Path, **entries) -> Path:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
    for key, value in entries.items():
        fs.write(key, value)
    fs.release()
    return path


def test_a_bad_calibration_file_names_the_file_and_the_key(tmp_path: Path) -> None:
    k = np.array([[200.0, 0, 80], [0, 200.0, 60], [0, 0, 1]])
    full = {"K1": k, "D1": np.zeros((1, 5)), "K2": k, "D2": np.zeros((1, 5)), "R": np.eye(3)}
    path = write_fs(tmp_path / "stereo.yaml", **full, image_width=160, image_height=120)
    with pytest.raises(StereoCalibrationError, match=r"stereo\.yaml: missing key 'T'"):
        read_stereo_calibration(path)
    path = write_fs(tmp_path / "no_k1.yaml", **{k: v for k, v in full.items() if k != "K1"})
    with pytest.raises(StereoCalibrationError, match=r"no_k1\.yaml: missing key 'K1'"):
        read_stereo_calibration(path)
    path = write_fs(tmp_path / "bad_r.yaml", **{**full, "R": 2 * np.eye(3)}, T=np.array([-0.05, 0.0, 0.0]))
    with pytest.raises(StereoCalibrationError, match=r"bad_r\.yaml: 'R' is not a rotation"):
        read_stereo_calibration(path)
    path = write_fs(tmp_path / "no_size.yaml", **full, T=np.array([-0.05, 0.0, 0.0]))
    with pytest.raises(StereoCalibrationError, match=r"no_size\.yaml: missing key 'image_size'"):
        read_stereo_calibration(path)
    with pytest.raises(StereoCalibrationError, match=r"missing stereo calibration file .*absent\.yaml"):
        read_stereo_calibration(tmp_path / "absent.yaml")


def test_the_baseline_unit_is_detected_or_given(tmp_path: Path) -> None:
    k = np.array([[200.0, 0, 80], [0, 200.0, 60], [0, 0, 1]])
    common = {"K1": k, "K2": k, "R": np.eye(3), "image_width": 160, "image_height": 120}
    calib, how = read_stereo_calibration(
        write_fs(tmp_path / "mm.yaml", **common, T=np.array([-4.8, 0.0, 0.0]))
    )
    assert calib.baseline == pytest.approx(0.0048) and "mm" in how and "auto" in how
    calib, how = read_stereo_calibration(
        write_fs(tmp_path / "m.yaml", **common, T=np.array([-0.0048, 0.0, 0.0]))
    )
    assert calib.baseline == pytest.approx(0.0048) and "read as m" in how
    calib, _ = read_stereo_calibration(tmp_path / "mm.yaml", t_unit="m")  # given: no detection
    assert calib.baseline == pytest.approx(4.8)
    back, how = read_stereo_calibration(
        write_stereo_calibration(plane_rig(), tmp_path / "w.yaml", t_unit="mm")
    )
    assert back.baseline == pytest.approx(plane_rig().baseline) and "T_unit in the file" in how
    assert np.allclose(back.R, plane_rig().R) and back.image_size == (160, 120)


def test_mismatched_left_and_right_frame_counts_are_refused(tmp_path: Path, pairs) -> None:
    src = write_stereo_layout(pairs[0].recording, pairs[0].right, tmp_path / "src")
    (src / "right" / "000011.png").unlink()
    with pytest.raises(StereoFormatError, match=r"left has 12 frames but .*right has 11"):
        read_stereo(src)
    (src / "stereo.yaml").unlink()
    with pytest.raises(StereoFormatError, match=r"no stereo calibration \(stereo\.yaml"):
        read_stereo(src)


def test_ingest_round_trip_stores_depth_registered_to_the_left_image(tmp_path: Path, pairs) -> None:
    pair = pairs[1]
    rec = pair.recording
    src = write_stereo_layout(rec, pair.right, tmp_path / "src", t_unit="mm")
    assert "stereo" in INGEST_FORMATS and "stereo" in OPTIONS
    out, summary = ingest(
        "stereo",
        src,
        tmp_path / "store",
        show=False,
        stereo={"lr_check": "full"},
        kinematics={"csv": str(src / "kinematics.csv"), "position_unit": "m"},
        calibration=str(src / "camera_from_robot.json"),
    )
    store = open_store(out)
    assert summary["frames_kept"] == len(rec) and store.meta["format"] == "stereo"
    assert np.array_equal(store.rgb, rec.rgb)  # no distortion: the left image itself
    assert store.depth.shape == rec.rgb.shape[:3] and store.depth_scale == 0.001
    fx, fy, cx, cy = rec.meta["rgb_intrinsics"]
    assert (store.intrinsics.fx, store.intrinsics.fy, store.intrinsics.cx, store.intrinsics.cy) == (
        fx,
        fy,
        cx,
        cy,
    )
    assert np.array_equal(store.force, rec.force) and np.array_equal(store.t, rec.t)
    seen = (store.depth > 0) & pair.tissue
    error_mm = np.abs(store.depth[seen].astype(np.float64) - 1000 * pair.true_depth[seen])
    assert np.median(error_mm) < TISSUE_ERROR_MM
    assert store.meta["stereo"]["baseline_m"] == pytest.approx(0.04)
    assert "mm" in store.meta["stereo"]["t_unit"]
    # the robot's log and the hand-eye calibration come along: what the contact compositions read
    assert store.meta["state_fields"][:3] == ["x0", "y0", "z0"]
    assert np.allclose(store.state[:, :3], rec.state[:, :3], atol=1e-7)
    pose, truth = store.meta["camera_from_specimen"], rec.meta["camera_from_specimen"]
    assert np.allclose(pose["origin"], truth["origin"]) and np.allclose(pose["axes"], truth["axes"])


def test_left_and_right_videos_are_read_in_step(tmp_path: Path, pairs) -> None:
    pair = pairs[0]
    src = write_stereo_layout(pair.recording, pair.right, tmp_path / "src")
    for eye, frames in (("left", pair.recording.rgb), ("right", pair.right)):
        writer = cv2.VideoWriter(str(src / f"{eye}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (224, 224))
        for img in frames:
            writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        writer.release()
        for p in (src / eye).iterdir():
            p.unlink()
        (src / eye).rmdir()
    rec = read_stereo(src)
    assert rec.rgb.shape == pair.recording.rgb.shape and rec.depth.shape == (12, 224, 224)
    assert np.abs(rec.rgb.astype(int) - pair.recording.rgb).mean() < 4  # a lossy codec
    assert (rec.depth > 0).mean() > 0.3


def test_the_ingest_config_declares_the_matcher_defaults() -> None:
    block = yaml.safe_load((config_dir() / "ingest.yaml").read_text())["stereo"]
    assert set(block) == {"calibration", "t_unit", *DEFAULT_PARAMS}
    assert {k: block[k] for k in DEFAULT_PARAMS} == DEFAULT_PARAMS


def test_a_distorted_left_image_is_stored_undistorted_with_its_own_intrinsics() -> None:
    ideal = plane_rig(turned=False)
    d1 = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
    calib = StereoCalibration(ideal.K1, d1, ideal.K2, ideal.D2, ideal.R, ideal.T, ideal.image_size)
    rig = StereoRig(calib, num_disparities=48)
    left = texture(120, 160)
    assert np.array_equal(StereoRig(ideal, num_disparities=48).left_image(left), left)  # no distortion: as is
    undistorted = rig.left_image(left)
    assert np.abs(undistorted.astype(int) - cv2.undistort(left, calib.K1, d1).astype(int)).max() <= 1
    assert rig.intrinsics == ideal.left_intrinsics


def test_bad_matcher_options_and_a_vertical_rig_are_named() -> None:
    calib = plane_rig(turned=False)
    with pytest.raises(
        ValueError, match=r"stereo\.num_disparities must be a positive multiple of 16, got 50"
    ):
        StereoRig(calib, num_disparities=50)
    with pytest.raises(ValueError, match=r"unknown option\(s\) bogus; valid: min_disparity"):
        StereoRig(calib, bogus=1)
    with pytest.raises(
        ValueError, match=r"stereo: min_disparity \+ num_disparities = 160 px leaves no column"
    ):
        StereoRig(calib, num_disparities=160)
    vertical = StereoCalibration(
        calib.K1, calib.D1, calib.K2, calib.D2, calib.R, np.array([0.0, -0.05, 0.0]), (160, 120)
    )
    with pytest.raises(ValueError, match=r"not side by side"):
        StereoRig(vertical)
