"""forcevision-setnets' Hydra configs (a package, so that ``pkg://fv_setnets.conf`` resolves)."""
