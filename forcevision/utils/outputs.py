"""The run-output contract: metrics.json, predictions.csv, the resolved config — written atomically."""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

#: errno values of a full disk (or an exhausted quota)
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


class DiskFullError(OSError):
    """No space left on the device while writing ``filename``: nothing was replaced (atomic writes leave
    the previous version as it was) and no partial file is left behind. ``errno`` is ENOSPC (or EDQUOT)."""


@contextlib.contextmanager
def disk_full_names(path: str | os.PathLike[str], what: str = "file") -> Iterator[None]:
    """Re-raise a full-disk ``OSError`` of the block as :class:`DiskFullError` naming ``path`` and ``what``
    it is (so the message says which file could not be written, not just "No space left on device")."""
    try:
        yield
    except DiskFullError:
        raise
    except OSError as exc:
        if exc.errno not in DISK_FULL_ERRNOS:
            raise
        raise DiskFullError(
            exc.errno,
            f"No space left on device writing the {what} (the previous one, if any, is intact and no partial "
            "file was left; free some space and run again)",
            str(path),
        ) from exc


def sibling_tempfile(path: str | os.PathLike[str], suffix: str = ".tmp") -> tuple[int, str]:
    """A temporary file next to ``path`` (same file system, so ``os.replace`` is atomic) with the
    permissions a plain ``open()`` would give it (``mkstemp`` alone gives 0600): ``(fd, name)``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return fd, tmp


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with disk_full_names(path):
        fd, tmp = sibling_tempfile(path)
        try:
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return path


def run_output_dir(cfg: Any) -> Path:
    """The run's output folder: Hydra's ``paths.output_dir``, or ``cfg.output_dir`` outside a Hydra run."""
    try:
        return Path(cfg.paths.output_dir)
    except Exception:  # noqa: BLE001 - outside a Hydra run (e.g. compose() in tests) the resolver fails
        return Path(cfg.get("output_dir", "outputs/run"))


def json_safe(value: Any) -> Any:
    """``value`` with numpy scalars as Python numbers and non-finite floats as None (strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and callable(value.item):
        return json_safe(value.item())
    return value


def write_metrics(path: str | os.PathLike[str], metrics: Mapping[str, Any]) -> Path:
    """metrics.json (NaN and inf become null so every JSON reader accepts it)."""
    return atomic_write_text(path, json.dumps(json_safe(metrics), indent=2, allow_nan=False) + "\n")


PREDICTION_COLUMNS = ("split", "recording", "frame", "t", "reference", "prediction")
#: written after those when the rows carry them: the calibrated interval (forcevision/evaluation/intervals.py), then
#: what the head gave before calibration (σ of a Gaussian head, or its raw quantiles)
INTERVAL_COLUMNS = ("lower", "upper", "scale", "lower_raw", "upper_raw")
#: written after those when the rows carry them (model.target=xyz): the x and y forces, reference and predicted
AXIS_COLUMNS = ("reference_x", "reference_y", "prediction_x", "prediction_y")
#: written last when the rows carry it (model.members > 1): the members' standard deviation (N), their disagreement
ENSEMBLE_COLUMNS = ("member_std",)


def write_predictions(path: str | os.PathLike[str], rows: Iterable[Mapping[str, Any]]) -> Path:
    """predictions.csv with one row per evaluated frame (its interval where one was calibrated, its x and y
    forces for a 3-axis model, an ensemble's member spread)."""
    rows = list(rows)
    extra = INTERVAL_COLUMNS + AXIS_COLUMNS + ENSEMBLE_COLUMNS
    columns = PREDICTION_COLUMNS + tuple(c for c in extra if rows and c in rows[0])
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row[k] for k in columns})
    return atomic_write_text(path, buf.getvalue())
