"""Kept for old imports: ``forcevision.discovery`` is :mod:`forcevision.registry.discovery` (plugins import it)."""

import sys

from forcevision.registry import discovery

sys.modules[__name__] = discovery
