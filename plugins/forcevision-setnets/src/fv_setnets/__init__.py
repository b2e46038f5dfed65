"""forcevision-setnets: a DGCNN point encoder, a causal transformer head and a gated-sum fusion.

forcevision calls :func:`register` through the package's ``forcevision.plugins`` entry point. Importing the
package itself stays light (no torch): Hydra imports ``fv_setnets.conf`` to read the configs that the
search-path plugin (``hydra_plugins/fv_setnets_searchpath``) adds, and that must not run component code.
"""

from __future__ import annotations

__all__ = ["CONFIG_PACKAGE", "register"]

#: the package holding the Hydra configs, as the ``pkg://`` search-path entry names it
CONFIG_PACKAGE = "fv_setnets.conf"


def register() -> None:
    """Register the three components (importing their modules runs their ``@REGISTRY.register``)."""
    from fv_setnets import causal_transformer, dgcnn, gated_sum  # noqa: F401
