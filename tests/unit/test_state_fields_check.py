"""A state encoder's columns are checked against each recording's ``meta.state_fields`` before training: a
lab's log without orientation has no shaft axis, and the 3-axis Contact-TCN (which reads it) is refused with
what the data holds and the best composition for it, not trained on the wrong columns."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from forcevision.config.errors import CompositionError
from forcevision.data.store import write_store
from forcevision.runner.composition import check_composition
from forcevision.synth.generate import generate_recordings


def _store(tmp_path, keep: list[str] | None):
    rec = generate_recordings(n_recordings=1, frames=60, rgb_size=32, depth_size=24)[0]
    if keep is not None:
        fields = list(rec.meta["state_fields"])
        # the synthetic columns it keeps; a quaternion part or a jaw angle the generator has not: zeros
        cols = [
            rec.state[:, fields.index(f)] if f in fields else np.zeros(len(rec), np.float32) for f in keep
        ]
        rec = replace(rec, state=np.stack(cols, axis=1), meta={**rec.meta, "state_fields": keep})
    write_store(rec, tmp_path / "stores" / rec.name)
    return tmp_path / "stores"


def test_compositions_run_on_a_store_that_holds_their_fields(tmp_path, compose):
    root = _store(tmp_path, None)
    check_composition(compose(["experiment=contact_tcn_ensemble_liver", f"data.root={root}"]))
    check_composition(compose(["model=contact_xyz_tcn", f"data.root={root}"]))


def test_a_store_without_the_shaft_axis_is_refused_naming_fields_and_the_way_out(tmp_path, compose):
    root = _store(tmp_path, ["x0", "y0", "z0", "vx0", "vy0", "vz0", "jaw0"])
    cfg = compose(["experiment=contact_tcn_ensemble_liver", "model=contact_xyz_tcn", f"data.root={root}"])
    with pytest.raises(CompositionError) as err:
        check_composition(cfg)
    msg = str(err.value)
    assert "model.encoders.state.fields" in msg and "vx0, vy0, ax0, ay0" in msg
    assert "holds vx0, vy0, jaw0, (none) there" in msg and "orientation" in msg
    assert "experiment=contact_tcn_ensemble_liver" in msg  # the data still has RGB-D, state and calibration


def test_columns_that_hold_other_fields_are_refused(tmp_path, compose):
    root = _store(tmp_path, ["x0", "y0", "z0", "vx0", "vy0", "vz0", "qx0", "qy0", "qz0"])
    with pytest.raises(CompositionError, match=r"holds vx0, vy0, qx0, qy0 there"):
        check_composition(compose(["model=contact_xyz_tcn", f"data.root={root}"]))
