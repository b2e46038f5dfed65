"""Ingest a raw recording into the store: read a format, synchronise, write, summarise.

:func:`ingest` is what ``python -m forcevision ingest format=… source=… out=…`` runs
(:mod:`forcevision.cli.ingest`); the source is never modified.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from forcevision.data.recording import Recording
from forcevision.data.store import write_store
from forcevision.data.sync import SyncReport, apply_rebias
from forcevision.utils.progress import progress_bar, quiet_mode

__all__ = ["INGEST_FORMATS", "OPTIONS", "ingest", "print_summary", "summarise"]

INGEST_FORMATS = ("gao2018", "folder", "video", "video_csv", "rosbag", "stereo")
OPTIONS = (
    "sync",
    "on_error",
    "rebias",
    "name",
    "view",
    "specimen",
    "video",
    "show",
    "quiet",
    "topics",
    "stamp",
    "intrinsics",
    "force_csv",
    "time_column",
    "time_unit",
    "force_columns",
    "video_start",
    "fps",
    "kinematics",
    "calibration",
    "stereo",
    "estimate",
)


def _is_inside(a: Path, b: Path) -> bool:
    a, b = a.resolve(), b.resolve()
    return a == b or b in a.parents


def _read(fmt: str, source: Path, opts: Mapping[str, Any], start: Callable[[int], Callable[[int], None]]):
    sync, on_error, rebias = (
        dict(opts.get("sync") or {}),
        str(opts.get("on_error", "raise")),
        opts.get("rebias"),
    )
    if fmt == "gao2018":
        from forcevision.data.formats.gao2018 import read_gao2018

        rec = read_gao2018(source, on_error=on_error)
        start(len(rec))(len(rec))
        force, offset, how = apply_rebias(rec.force, rebias)
        skip = rec.meta.pop("skip_report", None) or {}
        report = SyncReport.by_index(len(rec), "gao2018: frame i is paired with force row i (as upstream)")
        report.frames_in = int(skip.get("frames_in", len(rec)))
        for why, n in (skip.get("dropped") or {}).items():
            setattr(report, f"dropped_{why}", int(n))
        report.duplicates, report.non_monotonic = skip.get("duplicates", 0), skip.get("non_monotonic", 0)
        report.notes.extend(f"skipped {msg}" for msg in skip.get("skipped", []))
        report.rebias, report.rebias_source = offset, how
        rec.force = force
        rec.meta["sync"] = report.to_dict()
        if opts.get("name"):
            rec.name = str(opts["name"])
        return rec
    common = {
        "sync": sync,
        "on_error": on_error,
        "rebias": rebias,
        "name": opts.get("name"),
        "progress": start,
    }
    if fmt == "folder":
        from forcevision.data.formats.folder import FORCE_LOG_OPTIONS, read_folder

        return read_folder(source, **common, **{k: opts.get(k) for k in FORCE_LOG_OPTIONS})
    if fmt == "rosbag":
        from forcevision.data.formats.rosbag import read_rosbag

        topics = {k: v for k, v in dict(opts.get("topics") or {}).items() if k != "kinematics"}
        return read_rosbag(
            source,
            topics=topics,
            stamp=str(opts.get("stamp", "header")),
            intrinsics=opts.get("intrinsics"),
            **common,
        )
    if fmt == "stereo":  # the stereo matcher's options and the stereo calibration: the stereo: block
        from forcevision.data.formats.folder import FORCE_LOG_OPTIONS
        from forcevision.data.formats.stereo import read_stereo

        force_log = {k: opts.get(k) for k in FORCE_LOG_OPTIONS}
        return read_stereo(source, **dict(opts.get("stereo") or {}), force_log=force_log, **common)
    if fmt == "video_csv":
        from forcevision.data.formats.video_csv import read_video_csv

        keys = ("force_csv", "video", "time_column", "time_unit", "force_columns", "video_start", "fps")
        return read_video_csv(source, **{k: opts[k] for k in keys if opts.get(k) is not None}, **common)
    from forcevision.data.formats.video import read_video_recording

    return read_video_recording(source, video=opts.get("video"), **common)


def _attach_robot_log(fmt: str, source: Path, rec: Recording, options: Mapping[str, Any]) -> None:
    """The robot's log (``kinematics.csv``, or a bag's ``topics.kinematics``) resampled to the frame times:
    robot state for the models; the two are exclusive."""
    from forcevision.data.robot_inputs import attach_kinematics, check_kinematics_keys, read_kinematics_option

    kinematics = {k: v for k, v in dict(options.get("kinematics") or {}).items() if v is not None}
    check_kinematics_keys(kinematics)
    bag_topics = list((options.get("topics") or {}).get("kinematics") or [])
    if bag_topics and fmt != "rosbag":
        raise ValueError(f"topics.kinematics: names topics of a bag, but format={fmt}; give kinematics.csv=")
    if bag_topics and kinematics.get("csv"):
        raise ValueError("kinematics.csv and topics.kinematics both name the robot's log; give one")
    if kinematics.get("csv"):
        attach_kinematics(rec, read_kinematics_option(kinematics), kinematics)
    elif bag_topics:
        from forcevision.data.formats.kinematics import DEFAULT_MAX_GAP_MS
        from forcevision.data.formats.rosbag_kinematics import read_kinematics_topics

        log = read_kinematics_topics(
            source,
            bag_topics,
            stamp=str(options.get("stamp", "header")),
            tools=list(kinematics["tools"]) if kinematics.get("tools") else None,
            max_gap_ms=float(kinematics.get("max_gap_ms") or DEFAULT_MAX_GAP_MS),
        )
        attach_kinematics(rec, log, kinematics)


def summarise(rec: Recording, out: Path, seconds: float) -> dict[str, Any]:
    """The ingest summary: frames kept/dropped and why, force range, sync error percentiles, timing."""
    rep = rec.meta.get("sync") or {}
    f = np.asarray(rec.force, dtype=np.float64)
    return {
        "out": str(out),
        "name": rec.name,
        "format": rec.meta.get("format"),
        "frames_in": rep.get("frames_in", len(rec)),
        "frames_kept": len(rec),
        "dropped": {
            "no_force_within_tolerance": rep.get("dropped_no_force", 0),
            "bad_stamp": rep.get("dropped_bad_stamp", 0),
            "unreadable_frame": rep.get("dropped_unreadable_frame", 0),
            "bad_force_row": rep.get("dropped_bad_force_row", 0),
        },
        "duplicates": rep.get("duplicates", 0),
        "non_monotonic": rep.get("non_monotonic", 0),
        "force_min": [float(x) for x in f.min(axis=0)],
        "force_max": [float(x) for x in f.max(axis=0)],
        "sync_error_ms": {k: rep.get(f"error_ms_{k}") for k in ("p50", "p95", "max")},
        "sync_method": rep.get("method"),
        "rebias": rep.get("rebias"),
        "robot": _robot_line(rec.meta),
        "seconds": round(seconds, 3),
    }


def _robot_line(meta: Mapping[str, Any]) -> str | None:
    """One line on the robot state and calibration ingest attached (None when there are neither)."""
    kin, parts = meta.get("kinematics") or {}, []
    if kin:
        rate = kin.get("rate_hz")
        parts.append(
            f"{', '.join(kin.get('tools') or [])} at {rate:.0f} Hz, velocity {kin.get('velocity')}"
            if rate
            else ", ".join(kin.get("tools") or [])
        )
    if meta.get("camera_from_specimen"):
        parts.append(f"calibration {Path(str(meta.get('calibration_source', '?'))).name}")
    return "; ".join(parts) or None


def print_summary(summary: Mapping[str, Any]) -> None:
    """The summary as a rich table on stdout."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"ingested {summary['name']} → {summary['out']}", show_header=False)

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return "—" if v is None else str(v)

    table.add_row("format / sync", f"{summary['format']} / {summary['sync_method']}")
    table.add_row("frames kept", f"{summary['frames_kept']} of {summary['frames_in']}")
    for why, n in summary["dropped"].items():
        table.add_row(f"dropped: {why}", str(n))
    table.add_row("duplicate / non-monotonic stamps", f"{summary['duplicates']} / {summary['non_monotonic']}")
    table.add_row("force min (x, y, z) N", fmt(summary["force_min"]))
    table.add_row("force max (x, y, z) N", fmt(summary["force_max"]))
    table.add_row("sync error p50/p95/max ms", " / ".join(fmt(v) for v in summary["sync_error_ms"].values()))
    table.add_row("rebias offset", fmt(summary["rebias"]))
    if summary.get("robot"):
        table.add_row("robot state / calibration", summary["robot"])
    table.add_row("seconds", fmt(summary["seconds"]))
    Console().print(table)


def ingest(format: str, source: str | Path, out: str | Path, **options: Any) -> tuple[Path, dict[str, Any]]:
    """Read ``source`` in ``format``, synchronise, write the store at ``out``; the source is never modified."""
    if format not in INGEST_FORMATS:
        raise ValueError(f"format: unknown ingest format '{format}'; valid: {', '.join(INGEST_FORMATS)}")
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"unknown ingest option(s) {', '.join(unknown)}; valid: {', '.join(OPTIONS)}")
    source, out = Path(source).expanduser(), Path(out).expanduser()
    if not source.exists():
        raise FileNotFoundError(f"source: '{source}' does not exist")
    if _is_inside(out, source) or _is_inside(source, out):
        raise ValueError(f"out '{out}' and source '{source}' overlap; the source must stay untouched")
    show = bool(options.get("show", True))
    t0 = time.perf_counter()
    with (
        quiet_mode(options.get("quiet")),
        progress_bar(None, f"reading {format} frames", enabled=show) as bar,
    ):
        rec = _read(format, source, options, bar.restart)
        bar.finish()
    for key in ("view", "specimen"):
        if options.get(key) is not None:
            rec.meta[key] = options[key]
    _attach_robot_log(format, source, rec, options)
    if options.get("calibration") == "estimate":  # registered from the depth-located tool tips
        from forcevision.data.handeye import attach_estimated_calibration

        if rec.state is None:
            raise ValueError(
                "calibration=estimate registers the tool tips seen in depth to the kinematics' tips: give the "
                "robot's log (kinematics.csv= or topics.kinematics=)"
            )
        given = {k: v for k, v in dict(options.get("estimate") or {}).items() if v is not None}
        attach_estimated_calibration(rec, **given)
    elif options.get("calibration"):
        from forcevision.data.robot_inputs import attach_calibration

        attach_calibration(rec, options["calibration"])
    write_store(rec, out)
    summary = summarise(rec, out, time.perf_counter() - t0)
    if show:
        print_summary(summary)
    return out, summary
