"""A depth-reading model trained on stereo depth: the default synthetic liver benchmark seen by a stereo
endoscope (forcevision/synth/stereo.py, 40 mm baseline at 0.775 m), written as the raw stereo layout,
ingested with ``format=stereo`` (the depth comes from the pair), then
``python -m forcevision experiment=dh_tcn_liver data.root=<stores> seed=0``.

Measured (bench/stereo.py, seed 0, 2-core AMD EPYC; this test's run gave the same 18.97 N): the stereo
depth's median error over the tissue is 1.9 mm and it does not resolve the dimple beside the tool, and
dh_tcn's test MAE on it is 19.0 N against the training median's 12.2 N (9.7 N on the benchmark's own depth
sensor, 3.5 N on noise-free depth): the pipeline runs, the model does not beat the median. Asserted: the run finishes with a finite test MAE and a prediction
that follows the force (Pearson r > 0.3; 0.58 measured); below the median is not asserted.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from forcevision.data.ingest import ingest
from forcevision.synth.stereo import generate_stereo_recordings, write_stereo_layout
from tests.conftest import REPO, run_multirun


@pytest.mark.slow
def test_dh_tcn_trains_on_depth_from_a_stereo_endoscope(tmp_path: Path) -> None:
    options = yaml.safe_load((REPO / "conf/synthetic/benchmark.yaml").read_text())
    pairs = generate_stereo_recordings(**{**options, "preset": "liver"}, progress=lambda n: None)
    stores = tmp_path / "stores"
    for pair in pairs:
        name = pair.recording.name
        src = write_stereo_layout(pair.recording, pair.right, tmp_path / "raw" / name)
        _, summary = ingest("stereo", src, stores / name, show=False)
        assert summary["frames_kept"] == len(pair.recording)
    runs = run_multirun(tmp_path, ["experiment=dh_tcn_liver", f"data.root={stores}", "seed=0"])
    assert len(runs) == 1
    mae, median = runs[0]["test"]["mae"], runs[0]["baselines"]["median"]["test"]["mae"]
    r = runs[0]["test"]["pearson_r"]
    print(f"dh_tcn on stereo depth: test MAE {mae}, r {r}, median baseline {median}")
    assert math.isfinite(mae) and math.isfinite(median)
    assert r > 0.3
