"""``python -m lusee_geom``: versions, ray backends, and the ephemeris kernels' span."""

from __future__ import annotations

import importlib.metadata
import platform
import sys

import numpy as np


def report() -> str:
    """What this installation has: package versions, ray backends, kernel coverage."""
    from lusee_geom import __version__
    from lusee_geom.backends import ray_backends

    lines = [f"lusee-geom {__version__} on Python {platform.python_version()}", "", "packages:"]
    for dist in (
        "numpy", "scipy", "trimesh", "embreex", "manifold3d", "shapely", "astropy",
        "spiceypy", "lunarsky", "skyfield-data", "pyarrow", "pandas", "open3d-cpu",
        "open3d", "cascadio", "rerun-sdk", "pvlib",
    ):  # fmt: skip
        try:
            version = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            version = "not installed"
        lines.append(f"  {dist:<14} {version}")
    lines += ["", "ray backends:"]
    for b in ray_backends():
        lines.append(f"  {b.name:<9} {b.state:<22} {b.detail}")
    lines += ["", "ephemeris kernels (shipped in packages, no download):"]
    try:
        from lusee_geom import kernels

        for name, path in kernels.kernel_paths().items():
            lines.append(f"  {name:<28} {path}")
        start, stop = kernels.coverage()
        lines.append(
            f"  coverage (UTC): {np.datetime_as_string(start, unit='s')} .. "
            f"{np.datetime_as_string(stop, unit='s')}"
        )
    except Exception as exc:
        lines.append(f"  unavailable: {type(exc).__name__}: {exc}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report())
    sys.exit(0)
