"""WindowSpec owns window offsets: indices, spans, target ranges, needed frames; margins are never in YAML."""

from __future__ import annotations

import numpy as np
import pytest

from forcevision.data.splits import split_recordings
from forcevision.data.windows import WindowSpec
from forcevision.lit.datamodule import ForceDataModule
from tests.conftest import tiny_recording


def test_offsets_indices_and_span_agree() -> None:
    spec = WindowSpec(3, 2)
    assert spec.offsets.tolist() == [-3, -2, -1, 0, 1, 2] and spec.offsets.dtype == np.int64
    assert spec.indices(10).tolist() == [7, 8, 9, 10, 11, 12]
    assert spec.indices(np.array([5, 9])).shape == (2, spec.length)
    # the span of consecutive targets is the union of their windows
    np.testing.assert_array_equal(spec.span(5, 9), np.unique(spec.indices(np.arange(5, 10))))
    with pytest.raises(ValueError, match="lookbehind and lookahead must be >= 0"):
        WindowSpec(-1, 0)


def test_targets_and_margin() -> None:
    spec = WindowSpec(7, 7)
    assert spec.targets(30).tolist() == list(range(7, 23))
    assert spec.targets(30, margin=9).tolist() == list(range(9, 21))
    assert len(WindowSpec(14).targets(10)) == 0
    with pytest.raises(ValueError, match="margin must be >= 0"):
        spec.targets(30, margin=-1)


def test_frames_needed_per_recording() -> None:
    spec = WindowSpec(2, 1)
    got = spec.frames_needed([(0, np.array([5, 6])), (1, np.array([3])), (0, np.array([20]))])
    assert got[0].tolist() == [3, 4, 5, 6, 7, 18, 19, 20, 21] and got[1].tolist() == [1, 2, 3, 4]


def test_check_targets_names_recording_and_frame() -> None:
    spec = WindowSpec(4, 2)
    spec.check_targets(np.arange(4, 18), 20, "ok")
    with pytest.raises(ValueError, match=r"recording 'rec-a': target frame 3 has no full window .*1 of 3"):
        spec.check_targets(np.array([10, 3, 11]), 20, "rec-a")
    with pytest.raises(ValueError, match=r"recording 'rec-b': target frame 18 "):
        spec.check_targets(np.array([10, 18]), 20, "rec-b")


def test_data_module_margin_defaults_to_zero_and_is_an_override() -> None:
    recs = [tiny_recording(120, "a")]
    cfg = {"split": "all", "batch_size": 4}
    dm = ForceDataModule(cfg, 2, 0, ["rgb"], recordings=recs, max_abs_force=1.0)
    dm.setup()
    assert dm.margin == 0
    np.testing.assert_array_equal(dm.splits["all"][0][1], dm.spec.targets(120))
    wide = ForceDataModule({**cfg, "margin": 7}, 2, 0, ["rgb"], recordings=recs, max_abs_force=1.0)
    wide.setup()
    assert wide.splits["all"][0][1].tolist() == list(range(7, 113))
    with pytest.raises(ValueError, match=r"data\.margin must be an integer >= 0 \(frames\), got -1"):
        ForceDataModule({**cfg, "margin": -1}, 2, 0, ["rgb"], recordings=recs).setup()


@pytest.mark.parametrize("margin", [0, 7])
def test_default_gap_covers_the_window_and_the_margin(margin: int) -> None:
    spec = WindowSpec(7, 7)
    out = split_recordings([tiny_recording(300)], spec, "blocked", margin=margin)
    blocks = ("train", "val", "test")  # the calib split is empty unless data.split.calibration holds one out
    frames = {k: set(spec.indices(out[k][0][1]).ravel().tolist()) for k in blocks}
    assert not frames["train"] & frames["val"] and not frames["val"] & frames["test"]
    wide = WindowSpec(2 * margin, 0)  # the longest window a margin aligns: it must not leak either
    frames = {k: set(wide.indices(out[k][0][1]).ravel().tolist()) for k in blocks}
    assert not frames["train"] & frames["val"] and not frames["val"] & frames["test"]


@pytest.mark.parametrize("data", ["synthetic", "synthetic_liver", "synthetic_phantom", "gao2018"])
def test_data_configs_write_no_margin(data: str, tmp_path) -> None:
    from tests.conftest import compose_train

    overrides = [f"data={data}"] + (["data.root=/nowhere"] if data == "gao2018" else [])
    cfg = compose_train(overrides, tmp_path)
    assert "margin" not in cfg.data
    assert cfg.data.synthetic.preset == ("phantom" if data == "synthetic_phantom" else "liver")
