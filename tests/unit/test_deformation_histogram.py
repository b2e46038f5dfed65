"""Deformation histogram encoder: linear binning, its first moment, place invariance, config and errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from forcevision.models.encoders.deformation_histogram import (
    DEFAULT_CENTRES_MM,
    DeformationHistogramEncoder,
    soft_histogram,
)
from forcevision.registry import ENCODERS
from forcevision.registry.discovery import discover


def deformation(mm: np.ndarray, valid: np.ndarray | None = None) -> torch.Tensor:
    """``[N, h, w]`` displacement in mm (and validity) → the data module's ``[N, 2, h, w]`` input in metres."""
    valid = np.ones_like(mm, dtype=bool) if valid is None else valid
    disp = np.where(valid, mm / 1000.0, 0.0)
    return torch.from_numpy(np.stack([disp, valid.astype(np.float64)], axis=1).astype(np.float32))


def test_values_on_centres_and_between_them_are_binned_linearly():
    centres = torch.tensor([-1.0, 0.0, 2.0])
    values = torch.tensor([[0.0, 0.0, 1.0, 2.0]])  # two at 0, one halfway 0..2, one at 2
    hist = soft_histogram(values, torch.ones_like(values, dtype=torch.bool), centres)
    assert hist.tolist() == [[0.0, 0.625, 0.375]]


def test_values_beyond_the_ends_count_in_the_end_bins_and_invalid_ones_not_at_all():
    centres = torch.tensor([0.0, 1.0])
    values = torch.tensor([[-5.0, 7.0, 0.5, 100.0]])
    valid = torch.tensor([[True, True, True, False]])
    hist = soft_histogram(values, valid, centres)
    assert torch.allclose(hist, torch.tensor([[0.5, 0.5]]))  # -5 → bin 0, 7 → bin 1, 0.5 split


def test_a_frame_without_valid_pixels_gives_zeros():
    enc = DeformationHistogramEncoder()
    out = enc(deformation(np.zeros((1, 4, 4)), valid=np.zeros((1, 4, 4), dtype=bool)))
    assert out.shape == (1, len(DEFAULT_CENTRES_MM))
    assert torch.count_nonzero(out) == 0


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-20.0, 10.0, allow_nan=False), min_size=1, max_size=64),
    st.integers(0, 10_000),
)
def test_shares_sum_to_one_and_keep_the_mean_displacement(values_mm, seed):
    """Linear binning preserves the first moment: Σ share·centre = the mean displacement (the displaced
    volume per pixel), for any values inside the centres' range."""
    mm = np.asarray(values_mm, dtype=np.float64).reshape(1, 1, -1)
    out = DeformationHistogramEncoder()(deformation(mm)).double()
    centres = torch.tensor(DEFAULT_CENTRES_MM, dtype=torch.float64)
    assert out.sum().item() == pytest.approx(1.0, abs=1e-5)
    assert (out @ centres).item() == pytest.approx(float(mm.mean()), abs=1e-3)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10), st.integers(0, 10), st.floats(0.5, 8.0))
def test_a_dimple_gives_the_same_histogram_wherever_it_is(row, col, depth_mm):
    """The encoder has no notion of place: the same press at another spot of the frame reads the same."""

    def dimple_at(r: int, c: int) -> np.ndarray:
        mm = np.zeros((1, 16, 16))
        yy, xx = np.mgrid[:5, :5]
        mm[0, r : r + 5, c : c + 5] = depth_mm * np.exp(-((yy - 2) ** 2 + (xx - 2) ** 2) / 4.0)
        return mm

    enc = DeformationHistogramEncoder()
    assert torch.allclose(enc(deformation(dimple_at(0, 0))), enc(deformation(dimple_at(row, col))), atol=1e-6)


def test_a_deeper_press_moves_weight_to_deeper_bins():
    enc = DeformationHistogramEncoder()
    centres = torch.tensor(DEFAULT_CENTRES_MM)
    shallow, deep = np.zeros((1, 8, 8)), np.zeros((1, 8, 8))
    shallow[0, 2:5, 2:5], deep[0, 2:5, 2:5] = 1.0, 4.0
    m_shallow = (enc(deformation(shallow)) @ centres).item()
    m_deep = (enc(deformation(deep)) @ centres).item()
    assert m_deep == pytest.approx(4 * m_shallow, rel=1e-4) and m_deep > m_shallow > 0


def test_registered_with_its_config_and_reads_deformation():
    discover()
    enc = ENCODERS.build(
        {"name": "deformation_histogram", "centres_mm": [-1.0, 0.0, 1.0]},
        config_key="model.encoders.deformation",
    )
    assert isinstance(enc, DeformationHistogramEncoder)
    assert enc.input_key == "deformation" and enc.out_dim == 3
    assert not list(enc.parameters())  # nothing to train: staged training caches it


@pytest.mark.parametrize("centres", [[1.0], [0.0, 0.0, 1.0], [2.0, 1.0]])
def test_bad_centres_are_refused_with_the_key(centres):
    with pytest.raises(ValueError, match="centres_mm"):
        DeformationHistogramEncoder(centres_mm=centres)


def test_wrong_input_shape_is_refused():
    with pytest.raises(ValueError, match=r"deformation \[N, 2, h, w\]"):
        DeformationHistogramEncoder()(torch.zeros(2, 1, 4, 4))
