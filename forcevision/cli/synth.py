"""CLI: ``python -m forcevision synth out=<dir> preset=liver n_recordings=6 frames=400 seed=0`` writes stores
(or, with ``layout=folder|video_csv|rosbag|stereo``, each recording as a lab records it, and the ingest command).

A Hydra app on ``conf/synth.yaml`` (every option with its default; ``--help`` lists them); the options
are :func:`forcevision.synth.generate.generate_recordings`'s arguments plus ``out``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from forcevision.config.app import run_app
from forcevision.synth.generate import generate_recordings
from forcevision.synth.layouts import ingest_command, ingest_options, write_layout
from forcevision.synth.stereo import generate_stereo_recordings, stereo_ingest_options, write_stereo_layout
from forcevision.utils.progress import quiet_mode


def run(cfg: DictConfig) -> int:
    """Hydra task: generate the recordings, write one store per recording under ``out``, report the rate."""
    opts = OmegaConf.to_container(cfg, resolve=True)
    out = Path(str(opts.pop("out")))
    quiet = opts.pop("quiet", None)
    layout, ros_version = str(opts.pop("layout")), int(opts.pop("ros_version"))
    baseline = float(opts.pop("baseline"))
    total = (int(opts["n_recordings"]) + int(opts.get("held_out") or 0)) * int(opts["frames"])
    start = time.perf_counter()
    with quiet_mode(quiet):  # the bar: forcevision.utils.progress (generate_recordings draws it)
        if layout == "stereo":
            pairs = generate_stereo_recordings(baseline, **opts)
        else:
            recs = generate_recordings(**opts)
    elapsed = time.perf_counter() - start
    if layout == "stereo":  # left/ and right/ eyes, stereo.yaml, force, kinematics and calibration files
        for pair in pairs:
            source = write_stereo_layout(
                pair.recording, pair.right, out / pair.recording.name, baseline=baseline
            )
            print(source)
            options = stereo_ingest_options(pair.recording, source)
            print("  " + ingest_command(options, out / "stores" / pair.recording.name))
        print(f"{total} frames in {elapsed:.1f} s: {total / max(elapsed, 1e-9):.0f} frames/s")
        return 0
    for rec in recs:
        source = write_layout(rec, out, layout, ros_version=ros_version)
        print(source)
        if layout != "store":  # the command that reads it back, as a lab would ingest its recording
            print("  " + ingest_command(ingest_options(layout, rec, source), out / "stores" / rec.name))
    print(f"{total} frames in {elapsed:.1f} s: {total / max(elapsed, 1e-9):.0f} frames/s")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/synth.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("synth", run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
