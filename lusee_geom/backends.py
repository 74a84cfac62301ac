"""Which ray-tracing backends this installation has.

The shading engine offers one API over several backends, chosen by
availability: ``embreex`` (Intel Embree, the default), ``open3d`` (the
``open3d`` extra, :class:`open3d.t.geometry.RaycastingScene`) and trimesh's
pure-numpy engine (``triangle``, slow, for reference).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
from dataclasses import dataclass

__all__ = ["SYSTEM_LIBRARIES", "BackendInfo", "ray_backends", "unusable_reason"]


@dataclass(frozen=True)
class BackendInfo:
    """Availability of one ray backend.

    ``installed`` is True when its distribution is installed; a backend that is
    installed but not ``available`` cannot load, and ``detail`` says why (a missing
    system library, with the package that provides it, when that is the cause).
    """

    name: str
    module: str
    available: bool
    version: str
    detail: str
    installed: bool = True

    @property
    def state(self) -> str:
        """``available (VERSION)``, ``installed but unusable`` or ``not installed``."""
        if self.available:
            return f"available ({self.version})"
        return "installed but unusable" if self.installed else "not installed"


_BACKENDS = (
    ("embreex", "embreex", "Intel Embree 4 occlusion queries (default)"),
    ("open3d", "open3d", "open3d RaycastingScene (extra: lusee-geom[open3d])"),
    ("triangle", "trimesh", "trimesh pure-numpy ray engine (reference, slow)"),
)

#: Distributions that provide each backend's module.
_DISTRIBUTIONS = {
    "embreex": ("embreex",),
    "open3d": ("open3d-cpu", "open3d"),
    "triangle": ("trimesh",),
}

#: System packages (Debian/Ubuntu) that provide shared libraries backends load.
SYSTEM_LIBRARIES = {"libusb-1.0": "libusb-1.0-0"}

_SHARED_LIBRARY = re.compile(r"(lib[A-Za-z0-9_+-]+(?:\.[0-9]+)*)\.so[0-9.]*")


def unusable_reason(exc: BaseException) -> str:
    """Why importing a backend failed, in one line: a missing shared library named,
    with the system package that provides it when known (open3d needs libusb)."""
    text = (str(exc).splitlines() or [""])[0]
    m = _SHARED_LIBRARY.search(text)
    if m is None:
        return f"{type(exc).__name__}: {text}"
    lib = m.group(1)
    package = next((pkg for stem, pkg in SYSTEM_LIBRARIES.items() if lib.startswith(stem)), None)
    how = f" (Debian/Ubuntu: apt-get install {package})" if package else ""
    return f"the system library {m.group(0)} is missing{how}: {text}"


def _installed(name: str) -> bool:
    for dist in _DISTRIBUTIONS.get(name, ()):
        try:
            importlib.metadata.version(dist)
            return True
        except importlib.metadata.PackageNotFoundError:
            continue
    return False


def ray_backends() -> list[BackendInfo]:
    """Probe each ray backend by importing it; never raises.

    Returns
    -------
    list of BackendInfo
        In order of preference; a backend whose import fails has the reason in
        its ``detail`` and says whether it is installed.
    """
    out = []
    for name, module, detail in _BACKENDS:
        try:
            mod = importlib.import_module(module)
            if name == "embreex":
                importlib.import_module("embreex.rtcore_scene")
            if name == "triangle":
                importlib.import_module("rtree")  # trimesh's ray_triangle needs it
            out.append(BackendInfo(name, module, True, getattr(mod, "__version__", "?"), detail))
        except Exception as exc:
            installed = _installed(name)
            reason = unusable_reason(exc)
            word = "installed but unusable" if installed else "unavailable"
            out.append(BackendInfo(name, module, False, "", f"{detail}; {word}: {reason}",
                                   installed))  # fmt: skip
    return out
