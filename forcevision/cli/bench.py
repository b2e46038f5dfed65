"""The inference benchmark: ``python -m forcevision bench [quick=true] [device=cuda] [out=FILE] [docs=FILE]``.

Measures side by side, in one run, encoding once per frame against once per window, the fully
convolutional TCN against per-window heads, the all-in streaming rates (sequential and pipelined), VGG16
against this CPU's matmul rate at the precision it ran at (``auto``: bf16 only where native), and the
ONNX export's agreement and latency ratio; each measurement within ``budget_s``
(:mod:`forcevision.benchmarks`, one module per benchmark; :func:`forcevision.benchmarks.suite.run` is the
app). Absolute times hold only on the machine that made them: read the ratios, and the ``machine`` record
of the result (``bench.json`` in the run's folder, or ``out``).
"""

from __future__ import annotations

from collections.abc import Sequence

from forcevision.benchmarks.suite import run

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry (Hydra app on ``conf/bench.yaml``); the exit code."""
    from forcevision.config.app import run_app

    return run_app("bench", run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
