"""forcevision: learn to see tool–tissue forces from RGB-D video."""

__version__ = "0.1.0"
