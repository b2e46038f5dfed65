"""Export point clouds to PLY: ``python -m forcevision ply source=<store or recording> out=<dir> [frames=[0,10]]``.

A Hydra app on ``conf/ply.yaml`` (``--help`` lists its options); :func:`export` is the same from Python.
One ``<recording>_<frame>.ply`` per frame (see :mod:`forcevision.data.ply` for the two kinds of cloud).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from forcevision.data.frames import PointCloudSpec
from forcevision.data.loading import load_recordings
from forcevision.data.ply import CLOUDS, PlyError, export_ply, has_depth
from forcevision.config.app import REPORTED_ERRORS, run_app
from forcevision.utils.progress import progress_bar, quiet_mode

__all__ = ["export", "frame_list", "main", "run"]


def frame_list(frames: Any) -> list[int] | None:
    """``frames=`` as a list of indices: null → None (every frame), one index, or a list of them."""
    if frames is None:
        return None
    items = frames if isinstance(frames, list | tuple) else [frames]
    if not items or any(isinstance(f, bool) or not isinstance(f, int) for f in items):
        raise ValueError(f"frames: expected a frame index or a list of them (e.g. [0,10]), got {frames!r}")
    return [int(f) for f in items]


def export(
    source: str | Path,
    out: str | Path,
    *,
    frames: Any = None,
    recording: str | None = None,
    cloud: str = "encoder",
    points: Mapping[str, Any] | None = None,
    show: bool = True,
) -> list[Path]:
    """Write one PLY per frame of every recording in ``source`` (a store, a gao2018 folder, or a folder of
    them; ``recording`` picks one) into ``out``; the paths written."""
    if cloud not in CLOUDS:
        raise ValueError(f"cloud: must be one of {', '.join(CLOUDS)}, got '{cloud}'")
    wanted = frame_list(frames)
    spec = PointCloudSpec.from_config(points)
    recordings = load_recordings({"root": str(source), "format": "auto"})
    if recording is not None:
        names = [r.name for r in recordings]
        if recording not in names:
            raise ValueError(
                f"recording: '{recording}' is not in source '{source}'; it holds {', '.join(names)}"
            )
        recordings = [recordings[names.index(recording)]]
    for rec in recordings:  # refuse before writing anything
        if not has_depth(rec):
            raise ValueError(
                f"source: recording '{rec.name}' has no depth frames (an RGB-only recording, e.g. ingested "
                "with format=video_csv): there is no point cloud to export"
            )
        if wanted is not None and (bad := [f for f in wanted if not 0 <= f < len(rec)]):
            raise ValueError(f"frames: {bad} out of range 0..{len(rec) - 1} of recording '{rec.name}'")
    total = sum(len(r) if wanted is None else len(wanted) for r in recordings)
    paths: list[Path] = []
    with progress_bar(total, "writing PLY files", enabled=show) as bar:
        for rec in recordings:
            paths += export_ply(rec, wanted, out, cloud, spec, progress=bar)
    return paths


def run(cfg: DictConfig) -> int:
    """Hydra task: :func:`export` with the composed options; the last line says where the files are."""
    opts = OmegaConf.to_container(cfg, resolve=True)
    with quiet_mode(opts.get("quiet")):
        paths = export(
            str(opts["source"]),
            str(opts["out"]),
            frames=opts.get("frames"),
            recording=opts.get("recording"),
            cloud=str(opts.get("cloud", "encoder")),
            points=opts.get("points"),
            show=bool(opts.get("show", True)),
        )
    shown = ", ".join(p.name for p in paths[:3]) + (", …" if len(paths) > 3 else "")
    print(f"wrote {len(paths)} PLY file(s) ({opts.get('cloud')} cloud): {shown}")
    print(f"ply: {Path(str(opts['out'])).resolve()}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (Hydra, ``conf/ply.yaml``); ``argv`` defaults to ``sys.argv[1:]``; the exit code."""
    return run_app("ply", run, argv, errors=(*REPORTED_ERRORS, PlyError))


if __name__ == "__main__":
    raise SystemExit(main())
