"""Progress bars (counts, elapsed, ETA) for synthesis, ingest, feature caching, fine-tuning and training:
drawn on a terminal or when asked for, never in quiet mode, so CI logs stay clean; the summary stays."""

from __future__ import annotations

import io
import logging
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

import forcevision.utils.progress as progress
from forcevision.utils.progress import (
    PROGRESS_ENV,
    QUIET_ENV,
    Bar,
    bars_enabled,
    is_quiet,
    progress_bar,
    quiet_mode,
    track,
    training_callbacks,
)


@pytest.fixture(autouse=True)
def no_progress_env(monkeypatch):
    """Each test starts from the defaults: neither env switch set."""
    monkeypatch.delenv(QUIET_ENV, raising=False)
    monkeypatch.delenv(PROGRESS_ENV, raising=False)


def terminal() -> Console:
    return Console(file=io.StringIO(), force_terminal=True, width=120)


def pipe() -> Console:
    return Console(file=io.StringIO(), force_terminal=False, width=120)


def test_a_terminal_gets_the_description_counts_and_an_eta():
    console = terminal()
    with progress_bar(4, "encoding frames", console=console) as bar:
        for _ in range(4):
            bar()
    assert bar.drawn and bar.completed == 4
    text = console.file.getvalue()
    assert "encoding frames" in text and "4/4" in text and "eta" in text and "0:00:00" in text


def test_no_terminal_draws_nothing_but_the_bar_still_counts():
    console = pipe()
    with progress_bar(3, "reading", console=console) as bar:
        bar(2)
        bar()
    assert not bar.drawn and bar.completed == 3 and bar.total == 3
    assert console.file.getvalue() == ""


def test_an_explicit_request_draws_without_a_terminal(monkeypatch):
    monkeypatch.setenv(PROGRESS_ENV, "1")
    console = pipe()
    with progress_bar(3, "reading", console=console) as bar:
        bar(3)
    assert bar.drawn and "reading" in console.file.getvalue() and "3/3" in console.file.getvalue()


@pytest.mark.parametrize("how", ["env", "config"])
def test_quiet_mode_wins_over_a_terminal_and_an_explicit_request(monkeypatch, how):
    monkeypatch.setenv(PROGRESS_ENV, "1")
    if how == "env":
        monkeypatch.setenv(QUIET_ENV, "true")
    console = terminal()
    with quiet_mode(True if how == "config" else None), progress_bar(2, "x", console=console) as bar:
        assert is_quiet()
        bar(2)
    assert not bar.drawn and bar.completed == 2 and console.file.getvalue() == ""
    # the env switch holds everywhere; the config key only within its block
    assert bars_enabled(True, terminal()) is (how == "config") and is_quiet() is (how == "env")


def test_a_caller_may_refuse_a_bar():
    assert bars_enabled(True, terminal()) and not bars_enabled(False, terminal())
    console = terminal()
    with progress_bar(2, "x", enabled=False, console=console) as bar:
        bar(2)
    assert not bar.drawn and console.file.getvalue() == ""


def test_quiet_mode_quiets_lightning_and_restores_it_and_rejects_non_booleans():
    log = logging.getLogger("lightning.pytorch")
    before = log.level
    with quiet_mode(True):
        assert log.getEffectiveLevel() >= logging.WARNING
        with quiet_mode(None):  # None: as it was
            assert is_quiet()
        with quiet_mode(False):
            assert not is_quiet()
        assert is_quiet()
    assert not is_quiet() and log.level == before
    with pytest.raises(ValueError, match="quiet: expected true or false, got 'yes'"), quiet_mode("yes"):  # type: ignore[arg-type]
        pass


def test_track_yields_every_item_and_restart_starts_over():
    console = terminal()
    assert list(track(range(5), "items", console=console)) == [0, 1, 2, 3, 4]
    assert "5/5" in console.file.getvalue()
    bar = Bar(None)
    tick = bar.restart(10)
    tick(4)
    assert tick is bar and (bar.total, bar.completed) == (10, 4)


def test_training_callbacks_keep_the_rich_bar_only_where_bars_are_drawn(monkeypatch):
    from lightning.pytorch.callbacks import EarlyStopping, RichProgressBar

    other, rich_bar = EarlyStopping(monitor="val/mae"), RichProgressBar()
    kept, show = training_callbacks([other, rich_bar])  # pytest: stdout is not a terminal
    assert kept == [other] and show is False
    monkeypatch.setenv(PROGRESS_ENV, "1")
    assert training_callbacks([other, rich_bar]) == ([other, rich_bar], True)
    # trainer.enable_progress_bar=false
    assert training_callbacks([other, rich_bar], enabled=False) == ([other], False)
    with quiet_mode(True):
        assert training_callbacks([other, rich_bar]) == ([other], False)


@pytest.fixture
def bars(monkeypatch) -> list[tuple[str, Bar]]:
    """Every bar the loops open, through ``forcevision.utils.progress.progress_bar`` (wherever imported)."""
    opened: list[tuple[str, Bar]] = []
    real = progress.progress_bar

    from contextlib import contextmanager

    @contextmanager
    def spy(total, description, **kw):
        with real(total, description, **kw) as bar:
            opened.append((description, bar))
            yield bar

    import forcevision.data.features
    import forcevision.data.ingest
    import forcevision.synth.generate

    for module in (forcevision.synth.generate, forcevision.data.ingest, forcevision.data.features):
        monkeypatch.setattr(module, "progress_bar", spy)
    return opened


def test_synthesis_counts_every_rendered_frame(bars):
    from forcevision.synth.generate import generate_recordings

    generate_recordings("liver", n_recordings=2, frames=16, rgb_size=32, depth_size=24)
    [(description, bar)] = bars
    assert description == "synth liver: rendering frames" and (bar.total, bar.completed) == (32, 32)
    seen: list[int] = []
    generate_recordings("liver", n_recordings=1, frames=16, rgb_size=32, depth_size=24, progress=seen.append)
    assert sum(seen) == 16 and not bars[-1][1].drawn  # a caller's callback: no bar of our own


def test_synth_cli_quiet_prints_no_bar_but_its_report(tmp_path: Path, capsys, monkeypatch):
    from forcevision.cli.synth import main

    monkeypatch.setenv(PROGRESS_ENV, "1")
    args = [f"out={tmp_path / 'out'}", "n_recordings=1", "frames=16", "rgb_size=32", "depth_size=24"]
    assert main([*args, f"hydra.run.dir={tmp_path / 'run'}"]) == 0
    shown = capsys.readouterr().out
    assert "synth liver: rendering frames" in shown and "16/16" in shown
    assert main([*args, "quiet=true", f"out={tmp_path / 'q'}", f"hydra.run.dir={tmp_path / 'run'}"]) == 0
    quiet = capsys.readouterr().out
    assert "rendering frames" not in quiet and "frames/s" in quiet and "synth-liver-0-0" in quiet


def test_ingest_counts_the_decoded_frames_and_quiet_keeps_the_summary(tmp_path, bars, capsys, monkeypatch):
    from forcevision.data.ingest import ingest
    from tests.unit.test_ingest import N, make_folder

    source = make_folder(tmp_path / "src")
    monkeypatch.setenv(PROGRESS_ENV, "1")
    ingest("folder", source, tmp_path / "a")
    [(description, bar)] = bars
    assert description == "reading folder frames" and bar.drawn and bar.completed == bar.total == 2 * N
    assert f"{2 * N}/{2 * N}" in capsys.readouterr().out
    ingest("folder", source, tmp_path / "b", quiet=True)
    out = capsys.readouterr().out
    assert not bars[-1][1].drawn and "reading folder frames" not in out and "frames kept" in out


def test_feature_caching_counts_every_encoded_frame(bars):
    from forcevision.data.features import extract_features
    from forcevision.data.frames import PointCloudSpec
    from forcevision.models.estimator import ForceEstimator
    from forcevision.synth.generate import generate_recordings

    recs = generate_recordings("liver", n_recordings=2, frames=16, rgb_size=32, depth_size=24)
    model = {"encoders": {"state": {"name": "state"}}, "fusion": {"name": "concat"},
             "temporal": {"name": "single_frame"}}  # fmt: skip
    frames = {0: np.arange(3, 12), 1: np.arange(0, 5)}
    extract_features(ForceEstimator(**model), recs, frames, PointCloudSpec(), batch_size=4, device="cpu")
    assert [(d, b.total, b.completed) for d, b in bars[1:]] == [("state: encoding frames", 14, 14)]
    assert not bars[1][1].drawn  # pytest's stdout is not a terminal


def test_finetuning_trains_under_the_rich_bar_where_bars_are_drawn(monkeypatch, capsys):
    import forcevision.runner.finetune as ft
    from forcevision.data.frames import PointCloudSpec
    from forcevision.models.encoders.state import StateEncoder
    from forcevision.synth.generate import generate_recordings

    chosen: list[tuple[list, bool]] = []
    real = ft.training_callbacks
    monkeypatch.setattr(ft, "training_callbacks", lambda cbs, on: chosen.append(real(cbs, on)) or chosen[-1])
    recs = generate_recordings("liver", n_recordings=1, frames=24, rgb_size=32, depth_size=24)
    args = ({"state": StateEncoder(fields=[0, 1, 2], hidden=[8])}, recs, {0: np.arange(0, 16)},
            {0: np.arange(16, 24)}, PointCloudSpec(), ["state"])  # fmt: skip
    monkeypatch.setenv(PROGRESS_ENV, "1")
    ft.finetune_encoders(*args, epochs=1, batch_size=8, accelerator="cpu")
    names = [type(c).__name__ for c in chosen[-1][0]]
    assert chosen[-1][1] is True and "RichProgressBar" in names
    with quiet_mode(True):
        ft.finetune_encoders(*args, epochs=1, batch_size=8, accelerator="cpu")
    assert chosen[-1][1] is False and "RichProgressBar" not in [type(c).__name__ for c in chosen[-1][0]]


@pytest.mark.parametrize("quiet", [False, True])
def test_training_draws_its_bars_unless_quiet_and_prints_the_summary(compose, capsys, monkeypatch, quiet):
    """Asked for bars (as a terminal would get them): synthesis, feature caching and Lightning's rich bar;
    ``quiet=true`` leaves only the summary and where the outputs are."""
    from forcevision.cli.train import run

    monkeypatch.setenv(PROGRESS_ENV, "1")
    cfg = compose(["model=state_tcn", "debug=fast", f"quiet={str(quiet).lower()}"])
    run(cfg)
    out = capsys.readouterr().out
    bars_shown = ["synth liver: rendering frames", "64/64", "state: encoding frames", "Epoch 0/0"]
    assert [b for b in bars_shown if b in out] == ([] if quiet else bars_shown), out
    assert "force estimation (N)" in out and f"run dir: {cfg.paths.output_dir}" in out
