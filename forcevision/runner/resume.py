"""Resuming an interrupted run from its last checkpoint, refused when the config changed in between."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

__all__ = ["LAST_CHECKPOINT", "RESUME_MODES", "resume_checkpoint"]

RESUME_MODES = ("auto", "never")
#: the checkpoint a run leaves after every epoch (``callbacks.model_checkpoint.save_last``)
LAST_CHECKPOINT = Path("checkpoints") / "last.ckpt"
#: config keys that may differ between an interrupted run and its resumption
_RESUME_FREE_KEYS = ("ckpt_path", "resume", "quiet")  # quiet: progress bars only


def _config_lines(text: str) -> dict[str, str]:
    """Flattened ``key: value`` lines of a resolved config (for naming what changed)."""
    import yaml

    flat: dict[str, str] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{prefix}.{k}" if prefix else str(k))
        else:
            flat[prefix] = repr(node)

    walk(yaml.safe_load(text) or {}, "")
    return {k: v for k, v in flat.items() if k.split(".")[0] not in _RESUME_FREE_KEYS}


def resume_checkpoint(cfg: DictConfig, out_dir: Path) -> str | None:
    """The checkpoint ``fit`` resumes from: ``ckpt_path`` (a file, or ``last`` for this run dir's
    ``checkpoints/last.ckpt``), else with ``resume=auto`` the run dir's last.ckpt where an interrupted run
    left one. A run dir resumed automatically must hold the same config as before (its config.yaml),
    else the error names the keys that differ."""
    mode = str(cfg.get("resume") or "auto")
    if mode not in RESUME_MODES:
        raise ValueError(f"resume: unknown mode '{mode}'; valid: {', '.join(RESUME_MODES)}")
    asked = cfg.get("ckpt_path")
    last = out_dir / LAST_CHECKPOINT
    if asked:
        path = last if str(asked) == "last" else Path(str(asked)).expanduser()
        if not path.is_file():
            raise FileNotFoundError(
                f"ckpt_path: '{asked}' → {path} is not a file"
                + (" (no epoch of this run dir finished yet)" if str(asked) == "last" else "")
            )
        return str(path)
    if mode == "never" or not last.is_file():
        return None
    previous = out_dir / "config.yaml"
    if previous.is_file():
        old, new = _config_lines(previous.read_text()), _config_lines(OmegaConf.to_yaml(cfg, resolve=True))
        changed = sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))
        if changed:
            raise ValueError(
                f"resume: {out_dir} holds an interrupted run ({LAST_CHECKPOINT}) of another config; "
                f"changed: {', '.join(changed[:5])}{' …' if len(changed) > 5 else ''}. Resume it with the "
                "same config, start afresh with resume=never (its checkpoints are overwritten), or use "
                "another hydra.run.dir"
            )
    return str(last)
