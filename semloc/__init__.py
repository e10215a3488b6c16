"""semloc: long-term visual localization with hybrid features and a dense semantic 3D map.

Subpackages: `semloc.core` (contracts, registry, pipeline), `semloc.plugins` (built-in components),
`semloc.conf` (the Hydra config tree). Plugins load on first use, never at import.
"""
from __future__ import annotations

__version__ = "0.1.0"

from semloc.api import build, build_components, build_features, compose, create, registry  # noqa: E402 (imports no plugin)

__all__ = ["__version__", "build", "build_components", "build_features", "compose", "create", "registry"]
