"""Output files get the permissions a plain open() gives (not mkstemp's 0600), so a lab's group can read them."""

from __future__ import annotations

import os
import stat

import matplotlib

matplotlib.use("Agg")

from forcevision.evaluation.plots import save  # noqa: E402
from forcevision.utils.outputs import atomic_write_text  # noqa: E402


def test_atomic_writes_honour_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        text = atomic_write_text(tmp_path / "metrics.json", "{}\n")
        import matplotlib.pyplot as plt

        png = save(plt.figure(), tmp_path / "fig.png")
    finally:
        os.umask(old)
    for path in (text, png):
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind
