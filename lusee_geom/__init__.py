"""LuSEE-Night solar shadowing and power toolkit: geometry, layouts, sun, shading.

``import lusee_geom`` is light: it never imports the power model (``sim``) or
the playback (``viz``). Sub-modules are imported on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "assembly",
    "constants",
    "errors",
    "frames",
    "layout",
    "parts",
    "sun",
]


def __getattr__(name: str) -> Any:
    if name in __all__ and name != "__version__":
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
