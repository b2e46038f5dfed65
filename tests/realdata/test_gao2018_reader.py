"""The Gao 2018 reader on the real sample (700 frames) and on broken copies of a few of its frames."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from forcevision.data.formats.gao2018 import read_gao2018
from forcevision.data.recording import GAO2018_INTRINSICS, Intrinsics

SAMPLE = Path(__file__).parents[2] / ".." / "shared" / "data" / "gao2018-liver-1-1"
if not SAMPLE.is_dir():
    pytest.skip(f"real sample not found at {SAMPLE}", allow_module_level=True)

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def rec():
    return read_gao2018(SAMPLE)


def test_reads_sample(rec) -> None:
    assert rec.name == "1-1"
    assert rec.rgb.shape == (700, 224, 224, 3) and rec.rgb.dtype == np.uint8
    assert rec.depth.shape == (700, 151, 151) and rec.depth.dtype == np.uint16
    assert rec.depth.min() >= 646
    assert rec.force.shape == (700, 3) and rec.force.dtype == np.float32
    labels = np.loadtxt(SAMPLE / "Force_ori" / "data1-1-z.txt")
    np.testing.assert_allclose(rec.force[:, 2], labels, atol=1e-5)
    assert rec.t.dtype == np.int64 and np.all(np.diff(rec.t) > 0)
    assert rec.intrinsics == Intrinsics(*GAO2018_INTRINSICS)
    assert rec.depth_scale == 0.001
    assert rec.meta["sync"] == "by_index" and rec.meta["n_frames"] == 700
    assert rec.meta["recording_id"] == "1-1"


def test_rgb_is_converted_from_bgr(rec) -> None:
    bgr = cv2.imread(str(SAMPLE / "rgbimage1-1" / "data7.png"), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(rec.rgb[6], bgr[..., ::-1])
    raw = cv2.imread(str(SAMPLE / "depthimage1-1" / "data7.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(rec.depth[6], raw)


N = 5


def _copy(tmp: Path) -> Path:
    """A 5-frame copy of the sample with a 5-row CSV (the header and first rows of the real one)."""
    root = tmp / "gao"
    for sub in ("rgbimage1-1", "depthimage1-1"):
        (root / sub).mkdir(parents=True)
        for i in range(1, N + 1):
            shutil.copyfile(SAMPLE / sub / f"data{i}.png", root / sub / f"data{i}.png")
    (root / "Force_ori").mkdir()
    lines = (SAMPLE / "Force_ori" / "1-1-force.txt").read_text().splitlines()[: N + 1]
    (root / "Force_ori" / "1-1-force.txt").write_text("\n".join(lines) + "\n")
    return root


def _csv(root: Path) -> Path:
    return root / "Force_ori" / "1-1-force.txt"


def test_small_copy_reads(tmp_path: Path) -> None:
    r = read_gao2018(_copy(tmp_path), name="1-1")
    assert len(r) == N and r.rgb.shape == (N, 224, 224, 3)


def test_truncated_png_names_file(tmp_path: Path) -> None:
    root = _copy(tmp_path)
    png = root / "rgbimage1-1" / "data3.png"
    png.write_bytes(png.read_bytes()[:200])
    with pytest.raises(ValueError, match=r"rgbimage1-1[/\\]data3\.png"):
        read_gao2018(root)


def test_nan_row_names_line(tmp_path: Path) -> None:
    root = _copy(tmp_path)
    lines = _csv(root).read_text().splitlines()
    cells = lines[3].split(",")
    cells[6] = "nan"  # field.wrench.force.z of data row 3 (file line 4)
    lines[3] = ",".join(cells)
    _csv(root).write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"1-1-force\.txt, line 4"):
        read_gao2018(root)
    cells[6] = ""
    lines[3] = ",".join(cells)
    _csv(root).write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"1-1-force\.txt, line 4"):
        read_gao2018(root)


def test_other_errors_name_the_problem(tmp_path: Path) -> None:
    root = _copy(tmp_path)
    text = _csv(root).read_text()
    _csv(root).write_text(text.replace("field.wrench.force.y", "field.wrench.force.q", 1))
    with pytest.raises(ValueError, match=r"1-1-force\.txt.*'field\.wrench\.force\.y'"):
        read_gao2018(root)
    _csv(root).write_text("\n".join(text.splitlines()[:-1]) + "\n")  # 4 rows for 5 frames
    with pytest.raises(ValueError, match=r"4 rows.*5 frames"):
        read_gao2018(root)
    _csv(root).write_text(text)
    (root / "depthimage1-1" / "data2.png").unlink()
    with pytest.raises(ValueError, match=r"missing data2\.png"):
        read_gao2018(root)
    shutil.copyfile(SAMPLE / "depthimage1-1" / "data2.png", root / "depthimage1-1" / "data2.png")
    cv2.imwrite(str(root / "rgbimage1-1" / "data4.png"), np.zeros((100, 120, 3), np.uint8))
    with pytest.raises(ValueError, match=r"data4\.png has size \(100, 120, 3\).*\(224, 224, 3\)"):
        read_gao2018(root)
    shutil.copyfile(SAMPLE / "rgbimage1-1" / "data4.png", root / "rgbimage1-1" / "data4.png")
    cv2.imwrite(str(root / "depthimage1-1" / "data5.png"), np.zeros((151, 151), np.uint8))
    with pytest.raises(ValueError, match=r"data5\.png must be single-channel 16-bit"):
        read_gao2018(root)
    shutil.rmtree(root / "Force_ori")
    with pytest.raises(ValueError, match="missing folder .*Force_ori"):
        read_gao2018(root)
    with pytest.raises(ValueError, match="missing folder"):
        read_gao2018(tmp_path / "nowhere")
