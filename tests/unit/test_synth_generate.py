"""The synthetic benchmark generator: shapes, metadata, determinism of the store, speed, CLI, loader."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from forcevision.cli.synth import main
from forcevision.data.loading import load_recordings
from forcevision.data.store import write_store
from forcevision.synth.generate import generate_recordings, recording_plan


def _hashes(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_same_seed_byte_identical_store_other_seed_differs(tmp_path: Path) -> None:
    kw = dict(preset="liver", n_recordings=1, frames=40, rgb_size=64, depth_size=48, n_tools=2)
    a = write_store(generate_recordings(seed=7, **kw)[0], tmp_path / "a")
    b = write_store(generate_recordings(seed=7, **kw)[0], tmp_path / "b")
    c = write_store(generate_recordings(seed=8, **kw)[0], tmp_path / "c")
    ha, hb, hc = _hashes(a), _hashes(b), _hashes(c)
    assert ha == hb and set(ha) >= {"rgb.npy", "depth.npy", "force.npy", "t.npy", "state.npy", "meta.json"}
    for key in ("rgb.npy", "depth.npy", "force.npy", "state.npy"):
        assert ha[key] != hc[key]


def test_shapes_meta_and_force_convention() -> None:
    recs = generate_recordings("phantom", n_recordings=4, frames=120, seed=1, rgb_size=224, depth_size=151)
    assert [r.meta["view"] for r in recs] == [0, 1, 2, 3]
    assert {r.meta["tool"] for r in recs} == {"probe", "grasper"}
    for r in recs:
        assert r.rgb.shape == (120, 224, 224, 3) and r.rgb.dtype == np.uint8
        assert r.depth.shape == (120, 151, 151) and r.depth.dtype == np.uint16
        assert r.state.shape == (120, 9) and r.force.dtype == np.float32
        assert {"view", "stiffness", "tool", "preset", "rgb_intrinsics"} <= set(r.meta)
        valid = r.depth[r.depth > 0]
        assert 0.0 < np.mean(r.depth == 0) < 0.25 and 550 < np.median(valid) < 900
        z, bias, n_rest = r.target, r.meta["rest_bias"][2], r.meta["rest_frames"]
        assert abs(z[:n_rest].mean() - bias) < 0.01 and z[:n_rest].std() < 0.03  # rest: the bias
        assert z.max() < bias + 0.1  # pressing is negative
        steps = (z.astype(np.float64) - z[0]) / 0.0125
        assert np.abs(steps - np.round(steps)).max() < 0.02  # 12.5 mN resolution (float32 storage)
    assert min(r.target.min() - r.meta["rest_bias"][2] for r in recs) < -20


def test_views_tools_and_scale() -> None:
    assert [v for _, v, _ in recording_plan(3, views=[2])] == [2, 2, 2]
    with pytest.raises(ValueError, match="views"):
        recording_plan(1, views=[7])
    with pytest.raises(ValueError, match="preset"):
        generate_recordings("kidney")
    kw = dict(n_recordings=1, frames=120, rgb_size=32, depth_size=24, noise=False)
    base, double = generate_recordings(**kw)[0], generate_recordings(force_scale=2.0, **kw)[0]
    fb = base.meta["rest_bias"][2] - base.target
    fd = double.meta["rest_bias"][2] - double.target
    assert fd.max() == pytest.approx(2 * fb.max(), rel=0.01)
    assert np.array_equal(base.depth, double.depth) and not np.any(base.depth == 0)  # ideal sensor: no holes


def test_cli_and_loader(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    args = ["preset=phantom", f"out={out}", "n_recordings=2", "frames=16", "rgb_size=32", "depth_size=24"]
    assert main([*args, f"hydra.run.dir={tmp_path / 'run'}"]) == 0
    assert "frames/s" in capsys.readouterr().out
    recs = load_recordings({"root": str(out)})
    assert [r.name for r in recs] == ["synth-phantom-0-0", "synth-phantom-0-1"]
    gen = load_recordings(
        {
            "root": None,
            "synthetic": {
                "preset": "phantom",
                "n_recordings": 2,
                "frames": 16,
                "rgb_size": 32,
                "depth_size": 24,
                "views": [0, 1],
            },
        }
    )
    np.testing.assert_array_equal(gen[1].depth, recs[1].depth)


def test_cli_bad_arguments_name_the_key(tmp_path: Path, capsys) -> None:
    run = f"hydra.run.dir={tmp_path / 'run'}"
    assert main([f"out={tmp_path / 'out'}", "frame=3", run]) == 1
    assert "frame: unknown key; did you mean frames?" in capsys.readouterr().err
    assert main(["preset=liver", run]) == 1
    err = capsys.readouterr().err
    assert "missing out" in err and "usage: python -m forcevision synth" in err
    assert main([f"out={tmp_path / 'out'}", "preset=kidney", run]) == 1
    assert "preset 'kidney'" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_elastic_control_changes_only_the_force_and_rest_fraction_sets_the_rest() -> None:
    kw = dict(preset="liver", n_recordings=1, frames=150, rgb_size=32, depth_size=24, noise=False)
    visco = generate_recordings(rest_fraction=0.2, **kw)[0]
    elastic = generate_recordings(rest_fraction=0.2, elastic=True, **kw)[0]
    assert visco.meta["rest_frames"] == 30 and not visco.meta["elastic"] and elastic.meta["elastic"]
    for key in ("rgb", "depth", "state", "t"):
        assert np.array_equal(getattr(visco, key), getattr(elastic, key)), key
    press_v = visco.meta["rest_bias"][2] - visco.target
    press_e = elastic.meta["rest_bias"][2] - elastic.target
    assert press_e.max() > 1.2 * press_v.max()  # relaxation lowers the liver's force at the same presses
    with pytest.raises(ValueError, match="rest_fraction"):
        generate_recordings(rest_fraction=1.0, **kw)


def test_state_is_the_tip_in_the_plate_frame() -> None:
    r = generate_recordings("liver", n_recordings=1, frames=150, rgb_size=32, depth_size=24, noise=False)[0]
    z = r.state[:, 2]
    n_rest, thickness = r.meta["rest_frames"], r.meta["thickness"]
    assert np.all(z[:n_rest] > thickness)  # hovering above the specimen, z up from the plate
    assert z.min() < thickness - 0.5 * r.meta["max_indentation"]  # pressed into it
    press = r.meta["rest_bias"][2] - r.target
    assert np.corrcoef(z, press)[0, 1] < -0.5  # lower tip, larger force


def test_force_and_state_do_not_depend_on_the_image_size() -> None:
    small = generate_recordings("liver", n_recordings=2, frames=60, rgb_size=32, depth_size=24)
    large = generate_recordings("liver", n_recordings=2, frames=60, rgb_size=96, depth_size=64)
    for a, b in zip(small, large, strict=True):
        assert np.array_equal(a.force, b.force) and np.array_equal(a.state, b.state)


def test_tangential_forces_come_from_contact_friction_shear_and_drag() -> None:
    """x and y read the sensor's bias out of contact, and in contact they hold friction, shear and drag: bounded
    by (mu + tilt + drag) times the normal force, and along the tip's motion while it slides."""
    rec = generate_recordings(n_recordings=1, frames=300, rgb_size=32, depth_size=24, noise=False)[0]
    bias = np.asarray(rec.meta["rest_bias"])
    normal = bias[2] - rec.force[:, 2].astype(np.float64)
    shear = rec.force[:, :2].astype(np.float64) - np.round(bias[:2] / 0.0125) * 0.0125
    free = normal < 0.02
    assert free.sum() > 20 and np.abs(shear[free]).max() <= 0.0125 + 1e-6  # no contact, no tangential force
    touching = normal > 5.0
    assert touching.sum() > 20 and np.abs(shear[touching]).max() > 0.5
    tip_velocity = rec.state[:, 3:5].astype(np.float64)  # vx, vy of the tip (plate frame)
    speed = np.linalg.norm(tip_velocity, axis=1)
    moving = touching & (speed > 1e-3)
    cos = np.einsum("ij,ij->i", shear[moving], tip_velocity[moving]) / (
        np.linalg.norm(shear[moving], axis=1) * speed[moving] + 1e-12
    )
    assert (
        np.median(cos) > 0.0
    )  # friction and drag point along the motion (the tissue is dragged with the tip)
