"""forcevision.utils.warning_filters silences exactly the expected, harmless notices (issue 26)."""

from __future__ import annotations

import logging
import warnings

import pytest

from forcevision.utils.warning_filters import in_memory_batches, quiet_known_warnings


def _warn_from(module: str, message: str, category: type[Warning] = UserWarning) -> None:
    """Emit ``message`` as if from ``module`` (the filters match the module that warns)."""
    warnings.warn_explicit(
        message, category, filename=f"{module.replace('.', '/')}.py", lineno=1, module=module
    )


def test_known_warnings_are_silenced_and_others_are_not():
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        quiet_known_warnings()
        quiet_known_warnings()  # idempotent
        _warn_from(
            "lightning.pytorch.utilities._pytree",
            "`isinstance(treespec, LeafSpec)` is deprecated, use `isinstance(treespec, TreeSpec)` instead.",
            FutureWarning,
        )
        _warn_from(
            "lightning.pytorch.loops.fit_loop", "Found 1 module(s) in eval mode at the start of training."
        )
        kept = [
            ("lightning.pytorch.loops.fit_loop", "Found 1 module(s) that something else"),
            (
                "forcevision.lit.module",
                "Found 1 module(s) in eval mode at the start of training.",
            ),  # not lightning's
            (
                "lightning.pytorch.trainer.connectors.data_connector",
                "The 'train_dataloader' does not have many workers",
            ),
        ]
        for module, message in kept:
            _warn_from(module, message)
    assert [str(w.message) for w in seen] == [message for _, message in kept]


def test_the_few_workers_notice_is_silenced_only_over_in_memory_batches():
    notice = "The 'train_dataloader' does not have many workers which may be a bottleneck."
    module = "lightning.pytorch.trainer.connectors.data_connector"
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with in_memory_batches():
            _warn_from(module, notice)
        with in_memory_batches(active=False):
            _warn_from(module, notice)
        _warn_from(module, notice)
    assert len(seen) == 2


def test_lightnings_tip_is_dropped_and_its_other_info_kept(caplog: pytest.LogCaptureFixture):
    log = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    before = list(log.filters)
    try:
        with warnings.catch_warnings(), caplog.at_level(logging.INFO, logger=log.name):
            quiet_known_warnings()
            log.info("💡 Tip: For seamless cloud logging, try installing [litlogger](https://pypi.org/…)")
            log.info("GPU available: False, used: False")
    finally:
        log.filters[:] = before
    assert [r.getMessage() for r in caplog.records] == ["GPU available: False, used: False"]
