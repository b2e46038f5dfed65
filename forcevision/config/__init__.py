"""Configuration: config-key checking and its errors, the ConfigStore glue, and the Hydra app runner."""

from forcevision.config.components import (
    plugin_dirs_from_overrides,
    prepare_composition,
    register_component_configs,
    to_container,
)

__all__ = ["plugin_dirs_from_overrides", "prepare_composition", "register_component_configs", "to_container"]
