"""One CLI style: every entry point is a Hydra app (--help lists its own options, hydra.* keys work)."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from forcevision.cli.plugins import main as plugins_main
from forcevision.config.app import logging_restored

REPO = Path(__file__).resolve().parents[2]

#: each tool's own options, as --help must list them
OPTIONS = {
    "ingest": [
        "format: ???",
        "source: ???",
        "out: ???",
        "sync:",
        "method: nearest",
        "tolerance_ms:",
        "on_error:",
    ]
    + ["rebias:", "rest_frames:", "topics:", "camera_info:", "stamp:", "intrinsics:"],
    "synth": ["out: ???", "preset: liver", "n_recordings:", "frames:", "seed:", "rgb_size:", "elastic:"],
    "ablation": ["sweep: null", "sweep_dir:", "split: test", "margin: null", "dry_run:"],
    "plugins": ["json: false", "plugins:", "dirs: []"],
    "predict": ["ckpt_path: ???", "source: ???", "out:", "threshold_n:"],
    "stream": ["ckpt_path: ???", "source: ???", "lookahead:", "realtime:"],
    "export": ["ckpt_path: ???", "format: onnx", "out:", "opset:"],
    "bench": ["source:", "frames:", "quick: false", "out: null", "docs: null"],
}


def cli(module: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``python -m <module> args…`` as a user types it (fresh process, the repo on the path)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCEVISION_OFFLINE": "1"}
    env.pop("FORCEVISION_OUTPUTS", None)
    cmd = [sys.executable, "-m", module, *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=env, timeout=120)


@pytest.mark.parametrize("tool", sorted(OPTIONS))
def test_help_lists_the_tools_own_options(tool: str, tmp_path: Path) -> None:
    proc = cli("forcevision", tool, "--help", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith(f"usage: python -m forcevision {tool} ")
    missing = [o for o in OPTIONS[tool] if o not in proc.stdout]
    assert not missing, proc.stdout
    assert "hydra.run.dir=DIR" in proc.stdout and "model/encoder" not in proc.stdout  # not train's groups
    assert list(tmp_path.iterdir()) == []  # --help writes nothing


def in_process(main: Callable[[], object], prog: str, args: list[str], monkeypatch) -> int:
    """Run a Hydra ``main()`` that reads sys.argv; its exit code (0 when it returns)."""
    monkeypatch.setattr(sys, "argv", [prog, *args])
    try:
        with logging_restored():
            main()
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


@pytest.mark.parametrize(
    ("module", "options"),
    [
        ("forcevision.cli.train", ["train_mode:", "seed:", "loss:", "model=", "|temporal/…", "experiment="]),
        ("forcevision.cli.eval", ["ckpt_path: ???", "accelerator:", "extract:", "bin_width:", "data="]),
    ],
)
def test_train_and_eval_help_and_hydra_keys(module: str, options: list[str], tmp_path, monkeypatch, capsys):
    """train and eval print the same commented help as the other apps (usage, groups, options), not
    Hydra's stock page ("train is powered by Hydra" and a bare list of options)."""
    main = importlib.import_module(module).main
    assert in_process(main, module, ["--help"], monkeypatch) == 0
    out = capsys.readouterr().out
    assert not [o for o in options if o not in out], out
    assert out.startswith("usage: python -m forcevision") and "is powered by Hydra" not in out
    assert "== Config groups (group=option) ==" in out and "hydra.run.dir=DIR" in out
    run_dir = tmp_path / "run"
    assert in_process(main, module, ["--cfg", "hydra", f"hydra.run.dir={run_dir}"], monkeypatch) == 0
    assert f"dir: {run_dir}" in capsys.readouterr().out


def make_folder(root: Path, n: int = 4) -> Path:
    """A tiny folder-format recording (see docs/data-format.md): n frames at 30 fps, force every 5 ms."""
    for kind in ("rgb", "depth"):
        (root / kind).mkdir(parents=True)
    for i in range(n):
        cv2.imwrite(str(root / "rgb" / f"{i:04d}.png"), np.full((6, 8, 3), 20 * i, np.uint8))
        cv2.imwrite(str(root / "depth" / f"{i:04d}.png"), np.full((6, 8), 600 + i, np.uint16))
    (root / "camera.json").write_text(
        json.dumps({"fx": 9.0, "fy": 9.0, "cx": 4.0, "cy": 3.0, "depth_scale": 0.001})
    )
    frames = ["frame,t_ns", *(f"{i},{1_000_000_000 + i * 33_333_333}" for i in range(n))]
    (root / "frames.csv").write_text("\n".join(frames) + "\n")
    force = ["t_ns,fx,fy,fz", *(f"{1_000_000_000 + k * 5_000_000},0,0,{-0.1 * k:.2f}" for k in range(40))]
    (root / "force.csv").write_text("\n".join(force) + "\n")
    return root


def test_ingest_accepts_hydra_keys(tmp_path: Path) -> None:
    src = make_folder(tmp_path / "src")
    run_dir, out = tmp_path / "run", tmp_path / "store"
    proc = cli(
        "forcevision.cli.ingest",
        "format=folder",
        f"source={src}",
        f"out={out}",
        "sync.method=linear",
        "show=false",
        f"hydra.run.dir={run_dir}",
        "hydra.job.name=ingest_test",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads((out / "meta.json").read_text())["meta"]["sync"]["method"] == "linear"
    assert (run_dir / "ingest_test.log").is_file() and not (run_dir / ".hydra").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "src", "store"]  # no outputs/ in the cwd


def test_synth_accepts_hydra_keys(tmp_path: Path) -> None:
    run_dir, out = tmp_path / "run", tmp_path / "stores"
    args = ["n_recordings=1", "frames=8", "rgb_size=16", "depth_size=12", f"hydra.run.dir={run_dir}"]
    proc = cli("forcevision.synth", f"out={out}", *args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "synth-liver-0-0" / "meta.json").is_file() and "frames/s" in proc.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "stores"]


def test_plugins_accepts_hydra_keys_and_writes_nothing(tmp_path: Path, monkeypatch, capsys) -> None:
    args = ["json=true", f"plugins.dirs=[{tmp_path / 'none'}]", f"hydra.run.dir={tmp_path / 'run'}"]
    proc = cli("forcevision.cli.plugins", *args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    heads = {row["name"] for row in json.loads(proc.stdout)["components"]["temporal_heads"]}
    assert {"tcn", "lstm", "single_frame"} <= heads
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    (tmp_path / "run").rmdir()
    monkeypatch.chdir(tmp_path)
    assert plugins_main(["--json"]) == 0  # the former flag still works
    assert "temporal_heads" in json.loads(capsys.readouterr().out)["components"]
    assert list(tmp_path.iterdir()) == []  # by default: no run folder, no log file


def test_ablation_accepts_hydra_keys(tmp_path: Path) -> None:
    job = tmp_path / "sweep" / "0"
    job.mkdir(parents=True)
    block = {"mae": 2.0, "percent_of_max": 4.0, "pearson_r": 0.8}
    (job / "metrics.json").write_text(json.dumps({"test": block, "baselines": {}}))
    proc = cli(
        "forcevision.cli.ablation",
        f"sweep_dir={tmp_path / 'sweep'}",
        f"hydra.run.dir={tmp_path / 'run'}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "sweep" / "results.md").is_file() and (tmp_path / "run").is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "sweep"]


def test_console_scripts_name_every_entry_point() -> None:
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    tools = ("train", "eval", "ingest", "synth", "ablation", "plugins", "predict", "stream", "export")
    assert {f"forcevision-{t}" for t in tools} | {"forcevision"} <= set(scripts)
    for name, target in scripts.items():
        module, _, attr = target.partition(":")
        assert callable(getattr(importlib.import_module(module), attr)), name
