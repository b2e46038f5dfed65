"""Kept for old imports: ``forcevision.paths`` is :mod:`forcevision.utils.paths` (plugins import it)."""

import sys

from forcevision.utils import paths

sys.modules[__name__] = paths
