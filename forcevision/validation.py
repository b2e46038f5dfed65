"""Kept for old imports: ``forcevision.validation`` held config-key checking (now
:mod:`forcevision.config.keys`, errors in :mod:`forcevision.config.errors`) and composition checks (now
:mod:`forcevision.runner.composition`). Plugins' tests import it."""

from forcevision.config.errors import CompositionError, ConfigKeyError, UnknownComponentNameError
from forcevision.config.keys import check_keys, unknown_key_message
from forcevision.config.overrides import check_overrides
from forcevision.runner.composition import RecordingSummary, check_composition, recording_summaries

__all__ = [
    "CompositionError",
    "ConfigKeyError",
    "RecordingSummary",
    "UnknownComponentNameError",
    "check_composition",
    "check_keys",
    "check_overrides",
    "recording_summaries",
    "unknown_key_message",
]
