"""Hand-eye calibration files (issue 27): JSON, YAML and OpenCV FileStorage read to the same pose, the pose
maps robot points as data/contact.py does, and every bad file is refused naming the file and the key."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from forcevision.data.contact import rest_surface
from forcevision.data.formats.calibration import Calibration, CalibrationError, read_calibration
from forcevision.data.geometry import depth_to_points
from forcevision.data.recording import Intrinsics
from tests.conftest import fuzz

K = Intrinsics(600.0, 610.0, 320.5, 240.25)


def rotation(angles: tuple[float, float, float]) -> np.ndarray:
    """R = Rz · Ry · Rx, a proper rotation."""
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def pose(angles=(0.3, -0.7, 2.1), t=(0.12, -0.34, 0.81)) -> np.ndarray:
    mat = np.eye(4)
    mat[:3, :3] = rotation(angles)
    mat[:3, 3] = t
    return mat


MAT = pose()


def write_json(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc))
    return path


def write_yaml(path: Path, doc: dict) -> Path:
    path.write_text(yaml.safe_dump(doc))
    return path


def write_opencv(path: Path, mat, k=None, depth_scale=None, matrix_key: str = "camera_from_robot") -> Path:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write(matrix_key, np.asarray(mat, dtype=np.float64))
    if k is not None:
        fs.write("K", np.asarray(k, dtype=np.float64))
    if depth_scale is not None:
        fs.write("depth_scale", float(depth_scale))
    fs.release()
    return path


def k_matrix(k: Intrinsics) -> np.ndarray:
    return np.array([[k.fx, 0, k.cx], [0, k.fy, k.cy], [0, 0, 1.0]])


def doc_of(mat, **extra) -> dict:
    return {"camera_from_robot": np.asarray(mat).tolist(), **extra}


INTR = {"fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy}


def all_formats(tmp_path: Path, mat) -> list[Path]:
    return [
        write_json(tmp_path / "cal.json", doc_of(mat, intrinsics=INTR, depth_scale=0.001)),
        write_yaml(tmp_path / "cal.yaml", doc_of(mat, intrinsics=INTR, depth_scale=0.001)),
        write_opencv(tmp_path / "cal_cv.yaml", mat, k=k_matrix(K), depth_scale=0.001),
    ]


def test_json_yaml_and_opencv_read_to_the_same_calibration(tmp_path):
    cals = [read_calibration(p) for p in all_formats(tmp_path, MAT)]
    for path, cal in zip(all_formats(tmp_path, MAT), cals, strict=True):
        assert isinstance(cal, Calibration) and cal.source == path
        assert cal.camera_from_robot.dtype == np.float64 and cal.camera_from_robot.shape == (4, 4)
        np.testing.assert_allclose(cal.camera_from_robot, MAT, rtol=0, atol=1e-12)
        assert cal.intrinsics == K and cal.depth_scale == pytest.approx(0.001)


def test_format_is_told_by_content_not_suffix(tmp_path):
    cv_as_txt = write_opencv(tmp_path / "cal.txt", MAT)
    json_as_yml = write_json(tmp_path / "cal.yml", doc_of(MAT))
    plain = write_yaml(tmp_path / "calibration", doc_of(MAT))
    for path in (cv_as_txt, json_as_yml, plain):
        np.testing.assert_allclose(read_calibration(path).camera_from_robot, MAT, atol=1e-12)
    text = cv_as_txt.read_text()
    assert text.startswith(("%YAML:1.0", "%YAML 1.")) and "!!opencv-matrix" in text


def test_optional_fields_and_camera_matrix_key(tmp_path):
    bare = read_calibration(write_json(tmp_path / "bare.json", doc_of(MAT)))
    assert bare.intrinsics is None and bare.depth_scale is None
    with_k = read_calibration(
        write_yaml(tmp_path / "k.yaml", doc_of(MAT, camera_matrix=k_matrix(K).tolist()))
    )
    assert with_k.intrinsics == K


def test_to_meta_round_trips_through_contacts_mapping(tmp_path):
    """A robot point mapped by camera_from_robot lands, through contact.py's own mapping, where it began."""
    cal = read_calibration(write_json(tmp_path / "cal.json", doc_of(MAT)))
    meta = cal.to_meta()
    pose_meta = meta["camera_from_specimen"]
    assert set(pose_meta) >= {"origin", "axes", "camera_from_robot"}
    assert np.asarray(pose_meta["origin"]).shape == (3,) and np.asarray(pose_meta["axes"]).shape == (3, 3)
    assert pose_meta["camera_from_robot"] == MAT.tolist()
    json.dumps(meta)  # plain lists and floats: meta.json can hold it

    # a rest depth whose pixels back-project to known camera points, read back by contact.rest_surface
    rng = np.random.default_rng(0)
    depth_scale = 0.001
    rest = rng.uniform(400, 1200, size=(6, 8))  # depth units → 0.4–1.2 m
    cam = depth_to_points(rest * depth_scale, K).reshape(-1, 3)
    robot_expected = (np.linalg.inv(MAT) @ np.c_[cam, np.ones(len(cam))].T).T[:, :3]
    np.testing.assert_allclose((MAT @ np.c_[robot_expected, np.ones(len(cam))].T).T[:, :3], cam, atol=1e-12)
    recording = SimpleNamespace(
        name="r", meta=meta, rest_depth=rest, rest_rgb=None, depth_scale=depth_scale, intrinsics=K
    )
    surface = rest_surface(recording)
    np.testing.assert_allclose(surface.xy, robot_expected[:, :2], atol=1e-5)
    np.testing.assert_allclose(surface.height, robot_expected[:, 2], atol=1e-5)


def bad(mat_fn):
    mat = MAT.copy()
    mat_fn(mat)
    return mat


def _reflect(m):
    m[:3, 0] *= -1


def _shear(m):
    m[0, 1] += 0.01


def _bottom(m):
    m[3] = [0, 0, 0.1, 1]


def _millimetres(m):
    m[:3, 3] *= 1000


def _nan(m):
    m[1, 2] = np.nan


BAD_MATRICES = {
    "reflection": (bad(_reflect), "reflection"),
    "not orthonormal": (bad(_shear), "orthonormal"),
    "last row": (bad(_bottom), "last row"),
    "millimetres": (bad(_millimetres), "looks like millimetres; give metres"),
    "non-finite": (bad(_nan), "non-finite"),
    "shape 3x4": (MAT[:3], "shape"),
    "shape flat": (MAT.reshape(-1), "shape"),
}


@pytest.mark.parametrize("case", sorted(BAD_MATRICES))
@pytest.mark.parametrize("fmt", ["json", "yaml", "opencv"])
def test_bad_matrices_are_refused_naming_the_file_and_key(tmp_path, case, fmt):
    mat, words = BAD_MATRICES[case]
    if fmt == "opencv" and mat.ndim == 1:
        mat = mat[None]  # FileStorage writes a 1×16 matrix
    if fmt == "json":
        path = write_json(tmp_path / "bad.json", {"camera_from_robot": np.asarray(mat).tolist()})
    elif fmt == "yaml":
        # YAML cannot hold NaN through json-style lists; safe_dump writes .nan, which safe_load reads back
        path = write_yaml(tmp_path / "bad.yaml", {"camera_from_robot": np.asarray(mat).tolist()})
    else:
        path = write_opencv(tmp_path / "bad_cv.yml", mat)
    with pytest.raises(CalibrationError) as info:
        read_calibration(path)
    msg = str(info.value)
    assert str(path) in msg and "camera_from_robot" in msg and words in msg, msg


def test_missing_matrix_is_named(tmp_path):
    for path in (
        write_json(tmp_path / "none.json", {"intrinsics": INTR}),
        write_yaml(tmp_path / "none.yaml", {"depth_scale": 0.001}),
        write_opencv(tmp_path / "none_cv.yml", MAT, matrix_key="T_cam_base"),
    ):
        with pytest.raises(CalibrationError, match="missing key 'camera_from_robot'") as info:
            read_calibration(path)
        assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("extra", "key"),
    [
        ({"intrinsics": {**INTR, "fx": 0.0}}, "intrinsics.fx"),
        ({"intrinsics": {**INTR, "fy": -600.0}}, "intrinsics.fy"),
        ({"K": (k_matrix(K) * [[-1, 1, 1], [1, 1, 1], [1, 1, 1]]).tolist()}, "K[0][0]"),
    ],
)
def test_non_positive_focal_lengths_are_refused(tmp_path, extra, key):
    path = write_json(tmp_path / "f.json", doc_of(MAT, **extra))
    with pytest.raises(CalibrationError, match="focal length must be positive") as info:
        read_calibration(path)
    assert str(path) in str(info.value) and key in str(info.value)


def test_opencv_non_positive_focal_length_names_the_key(tmp_path):
    k = k_matrix(K)
    k[1, 1] = 0.0
    path = write_opencv(tmp_path / "f_cv.yml", MAT, k=k)
    with pytest.raises(CalibrationError, match="focal length") as info:
        read_calibration(path)
    assert str(path) in str(info.value) and "K[1][1]" in str(info.value)


@pytest.mark.parametrize(
    ("doc", "key"),
    [
        ({"intrinsics": {"fx": 1.0, "fy": 1.0, "cx": 0.0}}, "intrinsics"),
        ({"intrinsics": {**INTR, "cx": "nan"}}, "intrinsics.cx"),
        ({"intrinsics": [1, 2, 3, 4]}, "intrinsics"),
        ({"depth_scale": -0.001}, "depth_scale"),
        ({"depth_scale": "a lot"}, "depth_scale"),
        ({"K": [[1, 0], [0, 1]]}, "K"),
    ],
)
def test_other_bad_fields_name_the_file_and_key(tmp_path, doc, key):
    path = write_json(tmp_path / "x.json", doc_of(MAT, **doc))
    with pytest.raises(CalibrationError) as info:
        read_calibration(path)
    assert str(path) in str(info.value) and f"'{key}" in str(info.value)


def test_unreadable_files_name_the_file(tmp_path):
    broken_json = tmp_path / "b.json"
    broken_json.write_text('{"camera_from_robot": [[1, 0')
    broken_yaml = tmp_path / "b.yaml"
    broken_yaml.write_text("camera_from_robot: [[1, 0\n  - :")
    scalar = tmp_path / "s.yaml"
    scalar.write_text("42\n")
    for path in (broken_json, broken_yaml, scalar, tmp_path / "absent.json"):
        with pytest.raises(CalibrationError) as info:
            read_calibration(path)
        assert str(path) in str(info.value)


def test_calibration_is_frozen(tmp_path):
    cal = read_calibration(write_json(tmp_path / "c.json", doc_of(MAT)))
    with pytest.raises(AttributeError):
        cal.depth_scale = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        cal.camera_from_robot[0, 0] = 2.0


angle = st.floats(-np.pi, np.pi, allow_nan=False)
metres = st.floats(-3.0, 3.0, allow_nan=False)


@fuzz(40)
@given(angles=st.tuples(angle, angle, angle), t=st.tuples(metres, metres, metres))
def test_any_proper_pose_round_trips_through_every_format(tmp_path_factory, angles, t):
    mat = pose(angles, t)
    folder = tmp_path_factory.mktemp("fuzz")
    for path in all_formats(folder, mat):
        cal = read_calibration(path)
        np.testing.assert_allclose(cal.camera_from_robot, mat, rtol=0, atol=1e-12)
        meta = cal.to_meta()["camera_from_specimen"]
        origin, axes = np.asarray(meta["origin"]), np.asarray(meta["axes"])
        p = np.asarray(t) * 0.5 + 0.1
        cam = mat[:3, :3] @ p + mat[:3, 3]
        np.testing.assert_allclose((cam - origin) @ axes.T, p, atol=1e-9)  # contact.py's mapping


def test_hand_written_opencv_yaml_1_0_is_read(tmp_path):
    """The ``%YAML:1.0`` header that OpenCV 3/4 and most hand-eye tools write (PyYAML cannot parse it)."""
    data = ", ".join(repr(float(v)) for v in MAT.ravel())
    k = ", ".join(repr(float(v)) for v in k_matrix(K).ravel())
    path = tmp_path / "handeye.yml"
    path.write_text(
        "%YAML:1.0\n---\n"
        f"camera_from_robot: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n   data: [ {data} ]\n"
        f"camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {k} ]\n"
        "depth_scale: 1.0000000000000000e-03\n"
    )
    cal = read_calibration(path)
    np.testing.assert_allclose(cal.camera_from_robot, MAT, rtol=0, atol=1e-12)
    assert cal.intrinsics == K and cal.depth_scale == pytest.approx(0.001)
