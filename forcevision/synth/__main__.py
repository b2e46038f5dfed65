"""``python -m forcevision.synth`` is ``python -m forcevision synth`` (:mod:`forcevision.cli.synth`)."""

from forcevision.cli.synth import main

if __name__ == "__main__":
    raise SystemExit(main())
