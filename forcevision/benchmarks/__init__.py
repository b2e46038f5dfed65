"""The benchmarks, one module each, measured side by side in one run by :func:`forcevision.benchmarks.suite.run`.

``python -m forcevision bench`` runs them all (``forcevision.cli.bench``); the scripts in ``bench/`` time
other parts (loading, fine-tuning, ensembles, generation) with the same machine record and timing helpers
(:mod:`forcevision.benchmarks.machine`). Absolute times hold only on the machine that made them: read the
ratios, and the ``machine`` record beside every result.
"""
