"""Kept for old imports: ``forcevision.train`` is :mod:`forcevision.cli.train` (plugins' tests import ``run``)."""

import sys

from forcevision.cli import train

if __name__ == "__main__":  # python -m forcevision.train, as before
    raise SystemExit(train.main())
sys.modules[__name__] = train
