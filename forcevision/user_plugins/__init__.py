"""Namespace for modules found in ``plugins/`` folders.

Its ``__path__`` is the list of plugin folders (``FORCEVISION_PLUGIN_PATH``, set by discovery), so a
class defined in ``plugins/my_encoder.py`` is ``forcevision.user_plugins.my_encoder.MyEncoder``
everywhere — also in spawned DataLoader workers, which inherit the environment variable and can
therefore unpickle it.
"""

import os

__path__ = [p for p in os.environ.get("FORCEVISION_PLUGIN_PATH", "").split(os.pathsep) if p]
