"""Errors by condition (issue 14): contact phases from the reference, counts, bins, meta keys, bias sign."""

from __future__ import annotations

import numpy as np
import pytest

from forcevision.evaluation.breakdown import breakdown, contact_phases


def test_phases_of_one_press():
    press = -np.concatenate([np.zeros(5), np.linspace(0, 40, 10), np.linspace(40, 0, 10), np.zeros(5)])
    phase = contact_phases(press, contact_n=2.0, phase_frames=1)
    assert list(phase[:5]) == ["rest"] * 5
    assert set(phase[6:14]) == {"loading"}
    assert set(phase[16:23]) == {"unloading"}
    assert list(phase[-5:]) == ["rest"] * 5


def rows(split, rec, ref, pred):
    return [
        {"split": split, "recording": rec, "frame": i, "t": i, "reference": r, "prediction": p}
        for i, (r, p) in enumerate(zip(ref, pred, strict=True))
    ]


def test_counts_mae_and_bias_by_every_condition():
    ref = -np.concatenate([np.zeros(4), np.linspace(10, 50, 9), np.linspace(50, 10, 9)])
    under = ref * 0.8  # under-reaches everywhere by 20 %
    data = rows("test", "a", ref, under) + rows("test", "b", ref, ref)
    meta = {"a": {"view": 0, "specimen": "s1", "seed": 3}, "b": {"view": 1, "specimen": "s1", "seed": 4}}
    out = breakdown(data, meta, bin_width=20.0)["test"]
    assert set(out) == {
        "recording",
        "view",
        "force_bin",
        "phase",
    }  # specimen does not vary; seed is no condition
    assert out["recording"]["b"]["mae"] == 0.0
    assert out["recording"]["a"]["n"] == len(ref)
    assert out["recording"]["a"]["bias"] < 0  # under-reach is negative bias
    assert out["view"]["0"] == out["recording"]["a"]
    assert list(out["force_bin"]) == ["0–20 N", "20–40 N", "40–60 N"]
    assert sum(v["n"] for v in out["force_bin"].values()) == 2 * len(ref)
    assert sum(v["n"] for v in out["phase"].values()) == 2 * len(ref)
    assert out["phase"]["rest"]["n"] == 8
    assert out["phase"]["loading"]["mae"] == pytest.approx(out["phase"]["unloading"]["mae"], rel=0.25)
