"""``python -m forcevision [APP] [key=value …]``: train (the default), or the named app of :mod:`forcevision.cli`.

``python -m forcevision experiment=rpctcn_liver`` trains; ``python -m forcevision eval ckpt_path=…`` runs
``forcevision.cli.eval`` (each app is also a console script, ``forcevision-eval``, and a module,
``python -m forcevision.cli.eval``). A Hydra override always holds ``=`` or starts with ``-``/``+``/``~``,
so a bare first word can only name an app.
"""

from __future__ import annotations

import importlib
import sys

#: the apps of forcevision.cli a first bare word may name
APPS = (
    "train",
    "eval",
    "ingest",
    "synth",
    "predict",
    "stream",
    "export",
    "bench",
    "ablation",
    "plugins",
    "ply",
)


def main(argv: list[str] | None = None) -> None:
    """Dispatch to ``forcevision.cli.<app>.main`` (train without an app name); an unknown word is named."""
    args = sys.argv[1:] if argv is None else list(argv)
    app = "train"
    if args and args[0] in APPS:
        app = args.pop(0)
    elif args and "=" not in args[0] and not args[0].startswith(("-", "+", "~")):
        import difflib

        close = difflib.get_close_matches(args[0], APPS, n=2)
        hint = f" Did you mean {' or '.join(close)}?" if close else ""
        raise SystemExit(f"forcevision: unknown app '{args[0]}'.{hint} Apps: {', '.join(APPS)}")
    sys.argv = [f"forcevision {app}" if app != "train" else "forcevision", *args]
    module = importlib.import_module(f"forcevision.cli.{app}")
    result = module.main()
    if isinstance(result, int):
        raise SystemExit(result)


if __name__ == "__main__":
    main()
