"""Body-frame shading lookup table: lit fraction per cell over a grid of sun directions.

The lit fraction of a cell depends only on the sun direction in the lander
body frame B (and on the geometry, the layout and the turntable angle), not
on the attitude or the date. A :class:`ShadingLUT` tabulates it once over an
(azimuth, elevation) grid of body-frame directions, so trade studies over
many attitudes (e.g. 21^3 yaw/pitch/roll combinations) or many lunar cycles
interpolate instead of shading every step.

Grid
----
Azimuth [deg] from +y (North) toward +x (East), uniform, 2 deg by default
(:func:`default_azimuth_grid_deg`). Elevation [deg] above the body x-y plane
(:func:`default_elevation_grid_deg`): finer near the horizon, where shadows
are long and change fast, from -20 to 90 deg. Negative body elevations are
included because a tilted lander sees the sun below its own x-y plane while
the sun is above the local horizon, and the vertical East and West panels
are lit there: with a tilt of at most t in total, a sun above the local
horizon is never below elevation -t in the body frame, so -20 deg covers the
+-10 deg spec in every axis (combined tilt at most about 14.1 deg) with
margin.

Interpolation
-------------
:meth:`ShadingLUT.lit_fraction_at` interpolates bilinearly in (azimuth,
elevation), periodic in azimuth, with two corrections that keep it exact
where the geometry is known exactly:

* Front-facing mask. A table node where the sun is behind (or in) a cell's
  plane holds 0 (as :func:`~lusee_geom.shading.compute_shading` returns). A
  plain bilinear blend between such a 0 and a lit node would ramp the cell
  down across the whole grid interval next to the plane crossing (for the
  top cells, across 0 < el < 0.25 deg). Instead each cell's bilinear weights
  are restricted to the nodes where that cell faces the sun and renormalised
  (the value near the crossing comes from the lit-side nodes), and the
  result is set to 0 wherever the exact ``n . s`` of the query is
  ``<= COS_MIN`` (the same test as the shadow engine). If none of the four
  nodes faces the sun while the query does (only possible for a tilted plane
  crossing a grid interval through its elevation edge, with ``n . s`` of the
  order of the grid step squared) the value is 0.
* Zenith. The elevation-90 row is computed once at exactly (0, 0, 1) and
  copied to every azimuth, so every azimuth at the zenith gives the same
  value and the interpolated field is continuous over the pole (likewise a
  -90 row at (0, 0, -1)).

Sun directions below the lowest grid elevation (or above the highest, for a
grid that stops short of 90 deg) are handled by ``out_of_range``: ``"clamp"``
(default) uses the nearest grid elevation at the same azimuth, ``"nan"``
returns NaN, ``"raise"`` raises :class:`~lusee_geom.errors.InputError`.
Clamping is the default because the region below -20 deg in the body frame
is reached only with the sun below the local horizon for any attitude in
spec, where the disk-above-horizon factor is 0; a back-facing cell is 0 in
every mode (the exact ``n . s`` test comes first).

Accuracy (default instrument ``builtin:lusee_night``, :func:`default_layout`
(104 cells: 52 top, 26 East, 26 West), turntable 0, default grid 180 az x
67 el = 12060 nodes, 11881 distinct directions, in one ``compute_shading``
call: 7 to 9 s on the 2-core machine, up to 10.5 s while other jobs held
both cores; most of it in the 3 to 14 deg rows, where shadows cover the
most cells). Absolute error in
lit-fraction units over all cells and samples, from
``interpolation_error(lut, scene)`` (2000 samples, seed 0) and, in
brackets, with ``n_samples=20000``:

=============  ===============  ==================  ===================
elevation      max |error|      RMS                 max |error| x cos
=============  ===============  ==================  ===================
all            0.63 (0.90)      0.0070 (0.0066)     0.15 (0.16)
-20 to 0 deg   0 (0)            0 (0)               0 (0)
0 to 5 deg     0.63 (0.90)      0.020 (0.019)       0.04 (0.10)
5 to 15 deg    0.32 (0.29)      0.012 (0.011)       0.15 (0.16)
15 to 90 deg   0.10 (0.16)      0.0035 (0.0035)     0.05 (0.08)
=============  ===============  ==================  ===================

RMS over the front-facing (sample, cell) pairs only: 0.0089 (0.0084). By
panel (20000 samples): top max 0.90, RMS 0.011, max x cos 0.05; East and
West max 0.17 and 0.12, RMS 0.0023, max x cos 0.16 and 0.12. Below the body
x-y plane nothing shades the side panels of this instrument, so the error
there is 0. The maxima come from the 3 m monopoles: a 12 mm rod a few
metres out casts, near the horizon, a thin shadow that moves by more than
a cell width per grid step (0.25 deg in elevation moves it about 0.7 m
at el 1.2 deg), so a cell can be crossed by a shadow no node sees (the worst
sample: top cell ``top-N-01`` at az 173.2, el 1.2 deg, fully shadowed,
interpolated 0.90). This is the geometry, not the scheme; near the horizon
it hits the top cells, whose cosine of incidence is below 0.09 there, so
the power error (``x cos``) stays below 0.16 of a cell's normal-incidence
power. Above 5 deg the elevation step dominates the error, below 5 deg the
azimuth step does as much (a finer azimuth step costs build time in
proportion).

Node error
----------
``method="exact"`` (default) nodes are the direct exact computation, bit for
bit. ``method="sampled"`` (or ``"auto"`` when it picks ``sampled``:
CAD-scale open assemblies) computes the nodes with :mod:`lusee_geom.sampled`
at a coarser node resolution than the engine's defaults,
:data:`LUT_SAMPLED_GRID_MM` (4 mm initial grid, against 2 mm) and
:data:`LUT_SAMPLED_EDGE_TOL_MM` (0.02 mm edge tolerance, against 1e-3 mm):
about a third of the rays and of the time (``open-1000000``, 820 661
triangles, ``bench/lut.py``: 6 500 against 19 900 rays per direction, 3.0
times less wall and 3.2 times less CPU time on every 10th azimuth; the whole
default table cold in 62 s wall (min of 2), 36 s CPU, at a load average of
4.5 to 6 on 2 cores, where the engine's defaults take about 180 s). The
nodes are deterministic (same inputs, same bits). Their absolute
error in lit-fraction units over 603 directions (every 40 deg of azimuth
from 20 deg, all 67 elevations) x 104 cells, against
``compute_shading(method="exact")``, with the engine's defaults in brackets:

==============  ================  ===================  ===================
case            max               RMS                  99.9th percentile
==============  ================  ===================  ===================
builtin         4.5e-3 (1.3e-3)   2.8e-5 (7.0e-6)      2.2e-4 (1.6e-5)
wt-1000000      5.9e-3 (5.9e-3)   3.9e-5 (3.2e-5)      2.1e-4 (2.5e-5)
==============  ================  ===================  ===================

(builtin: ``builtin:lusee_night``; wt-1000000: the watertight CAD-like deck
of ``bench/cad_meshes.py``, 1 M triangles). On ``open-1000000`` (azimuths
0, 40, ..., 320 deg) against the engine's defaults: max 3.9e-3, RMS 3.8e-5,
99.9th percentile 3.1e-4. So the RMS node error is about 1/200 of the
interpolation RMS (0.007) and 99.9 % of the nodes are within 3e-4; the few
larger ones (a handful per 60 000, up to 6e-3 with either resolution) come
from shadow features narrower than the grid or shadow edges that run along
a grid line, which the sampled engine's ``lit_error_bound`` does not
see. Against the exact method on open (non-watertight) meshes both
resolutions differ by up to 0.05 (``open-1000000``) or 0.1
(``open-10000``): rays pass through dropped faces, which the exact
silhouette engine fills (its reference engine, one polygon per triangle,
agrees with the rays); that is a modelling choice between the engines, not
a node error. ``metadata`` records ``sampled_grid_mm``,
``sampled_edge_tol_mm``, the largest ``lit_error_bound`` of the build
(``sampled_error_bound_max``) and ``node_error`` (:data:`SAMPLED_NODE_ERROR`).

Sun model: tables default to the shadow engine's point sun. For this
instrument the solar disk matters more than the engine's docstring
suggests: a 12 mm monopole more than about 1.3 m away is narrower than the
0.53 deg disk and casts penumbra only, and point and disk (64 samples)
lit fractions differ by up to 0.47 (RMS 0.020) at 0.5 to 15 deg elevation
and up to 0.36 (RMS 0.011) above 15 deg (300 random directions each), more
than the interpolation error. ``build_lut(..., sun_disk="disk")`` tabulates
the disk-averaged lit fraction instead, at ``disk_samples`` times the cost;
its table is smoother, so it interpolates better.

Caching: :func:`cached_lut` and :func:`cached_lut_for_assembly` keep tables
in the result cache (:mod:`lusee_geom.cache`, kind ``lut``) under
:func:`lut_cache_key`, a SHA-256 of the posed geometry, the cells, the grids,
the method, the sun model and the shadow engines' sources; a read is checked
against the recorded array digests and against the scene's hashes, and
anything else is rebuilt.

Storage: ``lit_fraction`` is float64 (180 x 67 x 104 x 8 B = 10 MB), so a
table node reproduces the direct computation bit for bit. NetCDF files
(:meth:`ShadingLUT.to_netcdf`) have dimensions ``az``, ``el``, ``cell``
(and ``xyz`` for the cell normals) and carry :attr:`ShadingLUT.metadata` as
global attributes.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.compiled import writable
from lusee_geom.constants import SUN_ANGULAR_RADIUS_1AU_DEG
from lusee_geom.errors import InputError
from lusee_geom.fileio import netcdf_metadata
from lusee_geom.frames import az_el_from_vector, vector_from_az_el
from lusee_geom.shading import (
    COS_MIN,
    DISK_SAMPLES,
    ShadowScene,
    compute_shading,
    unit_sun_vectors,
)

if TYPE_CHECKING:
    import xarray as xr

    from lusee_geom.assembly import Assembly
    from lusee_geom.layout import Layout

__all__ = [
    "LUT_FORMAT",
    "LUT_SAMPLED_EDGE_TOL_MM",
    "LUT_SAMPLED_GRID_MM",
    "OUT_OF_RANGE",
    "SAMPLED_NODE_ERROR",
    "ShadingLUT",
    "build_lut",
    "build_lut_for_assembly",
    "cached_lut",
    "cached_lut_for_assembly",
    "default_azimuth_grid_deg",
    "default_elevation_grid_deg",
    "interpolation_error",
    "lut_cache_key",
    "scene_geometry_hash",
]

#: Format tag stored in ``metadata["format"]`` and in NetCDF files.
LUT_FORMAT = "lusee_geom.lut/v1"

#: Policies for sun elevations outside the table's elevation range.
OUT_OF_RANGE = ("clamp", "nan", "raise")

#: Elevations this close to the table's range [deg] count as inside (round-off).
_EL_TOL_DEG = 1e-9

#: Queries are interpolated in chunks of this many directions (bounds memory).
_CHUNK = 4096

#: Initial grid [mm] of the ``sampled`` method for table nodes (the engine's
#: default, :data:`lusee_geom.sampled.GRID_MM`, is 2 mm); see "Node error".
LUT_SAMPLED_GRID_MM = 4.0
#: Shadow-edge tolerance [mm] of the ``sampled`` method for table nodes (the
#: engine's default, :data:`lusee_geom.sampled.EDGE_TOL_MM`, is 1e-3 mm).
LUT_SAMPLED_EDGE_TOL_MM = 0.02
#: The measured node error of ``sampled`` tables (``metadata["node_error"]``; see
#: "Node error" in the module docstring for the cases and the reference).
SAMPLED_NODE_ERROR = (
    "|node - exact| in lit fraction over 603 directions x 104 cells: builtin max 4.5e-3, "
    "RMS 2.8e-5, 99.9th percentile 2.2e-4; wt-1000000 max 5.9e-3, RMS 3.9e-5, 99.9th "
    "percentile 2.1e-4; open meshes: rays see light through dropped faces that exact "
    "(silhouette engine) fills, up to 0.05 (open-1000000); deterministic"
)

#: Positive elevations of the default grid [deg]; see :func:`default_elevation_grid_deg`.
_DEFAULT_EL_POSITIVE = (
    0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5,
    5.0, 5.625, 6.25, 6.875, 7.5, 8.125, 8.75, 9.375, 10.0, 11.0, 12.0, 13.0, 14.0,
    15.5, 17.0, 18.5, 20.0, 22.0, 24.0, 26.0, 28.0, 30.0, 32.5, 35.0, 37.5, 40.0,
    42.5, 45.0, 47.5, 50.0, 52.5, 55.0, 57.5, 60.0, 63.0, 66.0, 69.0, 72.0, 75.0,
    78.0, 81.0, 84.0, 87.0, 90.0,
)  # fmt: skip

#: Negative elevations of the default grid [deg] (side panels only; coarse).
_DEFAULT_EL_NEGATIVE = (-20.0, -15.0, -10.0, -7.5, -5.0, -3.0, -2.0, -1.0, -0.5)


# --------------------------------------------------------------------------------------
# Grids
# --------------------------------------------------------------------------------------


def default_elevation_grid_deg(min_el_deg: float = -20.0) -> NDArray[np.float64]:
    """Default elevation nodes [deg], finer near the horizon.

    Steps [deg] of 0.25 up to 2, 0.5 to 5, 0.625 to 10, 1 to 14, 1.5 to 20,
    2 to 30, 2.5 to 60 and 3 to 90 (58 nodes from 0 to 90). Below the
    horizon, where only side panels can be lit (and, on the default
    instrument, nothing shades them), the nodes are -0.5, -1, -2, -3, -5,
    -7.5, -10, -15, -20 and every 10 deg beyond; they cost next to nothing
    to build.
    The steps were tuned against :func:`interpolation_error` (see the
    module docstring for the resulting errors).

    Parameters
    ----------
    min_el_deg : float [deg]
        Lowest elevation, in [-90, 0]. Nodes below it are dropped and
        ``min_el_deg`` itself is added.

    Returns
    -------
    (n_el,) float [deg]
        Strictly increasing, ending at 90.

    Raises
    ------
    InputError
        ``min_el_deg`` outside [-90, 0] or not finite.
    """
    lo = float(min_el_deg)
    if not (math.isfinite(lo) and -90.0 <= lo <= 0.0):
        raise InputError(
            f"expected a finite value in [-90, 0], got {min_el_deg!r}", field="min_el_deg"
        )
    extra = np.arange(-30.0, -90.0 - 1e-9, -10.0)
    neg = np.concatenate([extra, _DEFAULT_EL_NEGATIVE])
    el = np.concatenate([[lo], neg[neg > lo], _DEFAULT_EL_POSITIVE])
    return np.unique(el)


def default_azimuth_grid_deg(step_deg: float = 2.0) -> NDArray[np.float64]:
    """Uniform azimuth nodes [deg] in [0, 360).

    Parameters
    ----------
    step_deg : float [deg]
        Grid step; must divide 360 (to 1e-9) so the grid closes on itself.

    Returns
    -------
    (n_az,) float [deg]
        ``0, step, 2 step, ..., 360 - step``.

    Raises
    ------
    InputError
        A step that is not positive or does not divide 360.
    """
    step = float(step_deg)
    if not (math.isfinite(step) and 0.0 < step <= 360.0):
        raise InputError(f"expected a step in (0, 360] deg, got {step_deg!r}", field="step_deg")
    n = round(360.0 / step)
    if abs(n * step - 360.0) > 1e-9:
        raise InputError(f"the step must divide 360 deg, got {step_deg!r}", field="step_deg")
    return np.arange(n) * (360.0 / n)


def _check_grid(
    values: ArrayLike, name: str, lo: float, hi: float, hi_open: bool, min_n: int
) -> NDArray[np.float64]:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1 or a.size < min_n:
        raise InputError(
            f"expected a 1-D array of at least {min_n} values [deg], got shape {a.shape}",
            field=name,
        )
    if not np.isfinite(a).all():
        raise InputError("expected finite values [deg]", field=name)
    if np.any(np.diff(a) <= 0.0):
        raise InputError("expected strictly increasing values [deg]", field=name)
    top_bad = a[-1] >= hi if hi_open else a[-1] > hi
    if a[0] < lo or top_bad:
        rng = f"[{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise InputError(f"expected values in {rng} deg, got {a[0]:g} to {a[-1]:g}", field=name)
    return a


# --------------------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------------------


def _interp_kernel() -> Callable[..., NDArray[np.float64]] | None:
    """:meth:`ShadingLUT._interp`'s masked bilinear sum as one compiled loop, or None
    (``lusee_geom.compiled.numba_jit`` is None).

    The same floats as the NumPy code: per row and cell the four weighted nodes are
    added in the same order, from the same weights, with no fused multiply-add.
    """
    from lusee_geom.compiled import compiled_once

    return compiled_once("lusee_geom.lut.interp", _build_interp)


def compile_lookup() -> bool:
    """Compile the interpolation loop now (in this process) rather than at first use.

    A Dask worker runs this before its tasks (``lusee.trades``): compiling inside
    the first task holds the worker's GIL for a second or more, and Dask then
    fetches a broadcast table a second time.

    Returns
    -------
    bool
        Whether the compiled loop is in use (:func:`lusee_geom.compiled.numba_jit`).
    """
    kernel = _interp_kernel()
    if kernel is None:
        return False
    one = np.zeros(1)
    i = np.zeros(1, dtype=np.int64)
    z = np.array([[0.0, 0.0, 1.0]])
    f, m = np.zeros((2, 1)), np.ones((2, 1))
    kernel(f, m, i, i, one, one, z, z.copy(), float(COS_MIN), np.empty((1, 1)))
    return True


def _build_interp(jit: Callable[[Callable[..., Any]], Callable[..., Any]]) -> Callable[..., Any]:
    """The loop of :func:`_interp_kernel` compiled by ``jit`` (the identity runs it in
    Python, as the tests do)."""

    @jit
    def interp(f, m, k0, k1, ta, te, s, nrm, cos_min, out):  # pragma: no cover - compiled
        # f, m (nodes, cells): masked values and mask; k0, k1 (n,): the node rows at
        # the lower elevation of the two bracketing azimuths (the upper elevation is
        # the next row); ta, te (n,) the fractions; s (n, 3) the unit sun vectors.
        n, n_cells = out.shape
        for q in range(n):
            a1 = ta[q]
            e1 = te[q]
            w0 = (1.0 - a1) * (1.0 - e1)
            w1 = a1 * (1.0 - e1)
            w2 = (1.0 - a1) * e1
            w3 = a1 * e1
            r0 = k0[q]
            r1 = k1[q]
            sx = s[q, 0]
            sy = s[q, 1]
            sz = s[q, 2]
            for c in range(n_cells):
                num = 0.0 + f[r0, c] * w0
                num += f[r1, c] * w1
                num += f[r0 + 1, c] * w2
                num += f[r1 + 1, c] * w3
                den = 0.0 + m[r0, c] * w0
                den += m[r1, c] * w1
                den += m[r0 + 1, c] * w2
                den += m[r1 + 1, c] * w3
                if den > 0.0:
                    num = num / den
                cos = sx * nrm[c, 0] + sy * nrm[c, 1] + sz * nrm[c, 2]
                num *= 1.0 if cos > cos_min else 0.0
                out[q, c] = min(num, 1.0)
        return out

    return interp


@dataclass(frozen=True, eq=False)
class ShadingLUT:
    """Lit fraction per cell on an (azimuth, elevation) grid of body-frame sun directions.

    Attributes
    ----------
    az_deg : (n_az,) float [deg]
        Azimuth nodes, strictly increasing in [0, 360), from +y toward +x;
        periodic (the interval after the last node wraps to the first).
    el_deg : (n_el,) float [deg]
        Elevation nodes above the body x-y plane, strictly increasing in
        [-90, 90], at least two.
    cell_id : (n_cells,) str
        Cell ids, in layout order.
    normal : (n_cells, 3) float
        Unit sun-side cell normals in the body frame (for the exact
        front-facing test of :meth:`lit_fraction_at`).
    lit_fraction : (n_az, n_el, n_cells) float64
        Lit fraction in [0, 1] at every node (0 where the cell faces away).
    metadata : dict of str to str
        Provenance: ``format``, ``lusee_version``, ``method``, ``sun_disk``,
        ``scene_geometry_sha256`` (:func:`scene_geometry_hash`),
        ``layout_sha256``, ``grid``, ``interpolation``, for ``sampled``
        tables ``sampled_grid_mm``, ``sampled_edge_tol_mm``,
        ``sampled_error_bound_max`` and ``node_error``, and when known
        ``assembly_sha256``, ``assembly``, ``turntable_deg``.

    Raises
    ------
    InputError
        Inconsistent shapes or bad grids (on construction).
    """

    az_deg: NDArray[np.float64]
    el_deg: NDArray[np.float64]
    cell_id: NDArray[np.str_]
    normal: NDArray[np.float64]
    lit_fraction: NDArray[np.float64]
    metadata: dict[str, str]

    def __post_init__(self) -> None:
        az = _check_grid(self.az_deg, "az_deg", 0.0, 360.0, True, 1)
        el = _check_grid(self.el_deg, "el_deg", -90.0, 90.0, False, 2)
        cid = np.asarray(self.cell_id).astype(str)
        if cid.ndim != 1:
            raise InputError(
                f"expected a 1-D array of cell ids, got shape {cid.shape}", field="cell_id"
            )
        nrm = np.asarray(self.normal, dtype=float)
        if nrm.shape != (cid.size, 3):
            raise InputError(f"expected shape ({cid.size}, 3), got {nrm.shape}", field="normal")
        lit = np.asarray(self.lit_fraction, dtype=np.float64)
        want = (az.size, el.size, cid.size)
        if lit.shape != want:
            raise InputError(
                f"expected shape (n_az, n_el, n_cells) = {want}, got {lit.shape}",
                field="lit_fraction",
            )
        meta = {str(k): str(v) for k, v in dict(self.metadata).items()}
        for name, value in (
            ("az_deg", az),
            ("el_deg", el),
            ("cell_id", cid),
            ("normal", nrm),
            ("lit_fraction", lit),
        ):
            value = np.array(value, copy=True)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "metadata", meta)

    # ---- shape

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return int(self.cell_id.size)

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(n_az, n_el, n_cells)``."""
        return tuple(self.lit_fraction.shape)  # type: ignore[return-value]

    def __repr__(self) -> str:
        n_az, n_el, n_c = self.shape
        return (
            f"ShadingLUT({n_az} az x {n_el} el [{self.el_deg[0]:g}, {self.el_deg[-1]:g}] deg, "
            f"{n_c} cells)"
        )

    @functools.cached_property
    def _front(self) -> NDArray[np.bool_]:
        """``(n_az, n_el, n_cells) bool``: the cell faces the sun at the node."""
        a, e = np.meshgrid(self.az_deg, self.el_deg, indexing="ij")
        s = vector_from_az_el(a, e)
        pole = np.abs(self.el_deg) == 90.0  # as built: exactly (0, 0, +-1)
        s[:, pole, :2] = 0.0
        s[:, pole, 2] = np.sign(self.el_deg[pole])
        return (s @ self.normal.T) > COS_MIN

    @functools.cached_property
    def _flat_tables(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Masked values and mask as float, each ``(n_az * n_el, n_cells)``."""
        m = self._front.reshape(-1, self.n_cells)
        f = np.where(m, self.lit_fraction.reshape(-1, self.n_cells), 0.0)
        return np.ascontiguousarray(f), m.astype(np.float64)

    # ---- lookup

    def lit_fraction_at(
        self,
        sun_body: ArrayLike,
        *,
        out_of_range: Literal["clamp", "nan", "raise"] = "clamp",
    ) -> NDArray[np.float64]:
        """Interpolated lit fraction of every cell for body-frame sun directions.

        Bilinear in (azimuth, elevation), periodic in azimuth, restricted per
        cell to the nodes where the cell faces the sun (weights renormalised),
        and exactly 0 where ``n . s <= COS_MIN`` for the query itself (see the
        module docstring). At a table node it returns the node's value.
        Vectorised (in chunks of a few thousand directions to bound memory):
        about 5 us per direction for 104 cells on the 2-core machine, against
        about 0.5 ms for direct exact shading.

        Parameters
        ----------
        sun_body : (n, 3) float
            Sun directions in the lander body frame (any length; normalised
            here). A single (3,) vector is taken as n = 1.
        out_of_range : {"clamp", "nan", "raise"}
            Elevations outside ``[el_deg[0], el_deg[-1]]``: use the nearest
            grid elevation at the same azimuth, return NaN (for the cells
            that face the sun), or raise.

        Returns
        -------
        (n, n_cells) float
            Lit fraction in [0, 1].

        Raises
        ------
        InputError
            Bad shape, non-finite or zero vectors, an unknown
            ``out_of_range``, or (with ``"raise"``) an elevation out of range.
        """
        if out_of_range not in OUT_OF_RANGE:
            raise InputError(
                f"expected one of {', '.join(OUT_OF_RANGE)}, got {out_of_range!r}",
                field="out_of_range",
            )
        s = unit_sun_vectors(sun_body)
        az, el = az_el_from_vector(s)
        lo, hi = self.el_deg[0], self.el_deg[-1]
        outside = (el < lo - _EL_TOL_DEG) | (el > hi + _EL_TOL_DEG)  # round-off is in range
        if out_of_range == "raise" and outside.any():
            k = int(np.flatnonzero(outside)[0])
            raise InputError(
                f"sun elevation {el[k]:.6g} deg at row {k} is outside the table's range "
                f"[{lo:g}, {hi:g}] deg",
                field="sun_body",
            )
        out = np.empty((len(s), self.n_cells))
        for start in range(0, len(s), _CHUNK):
            sl = slice(start, start + _CHUNK)
            out[sl] = self._interp(s[sl], az[sl], el[sl])
        if out_of_range == "nan" and outside.any():
            rows = out[outside]
            rows[(s[outside] @ self.normal.T) > COS_MIN] = np.nan
            out[outside] = rows
        return out

    def _interp(
        self, s: NDArray[np.float64], az: NDArray[np.float64], el: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Vectorised masked bilinear interpolation of one chunk of unit vectors."""
        ag, eg = self.az_deg, self.el_deg
        n_az, n_el = ag.size, eg.size
        # elevation: clamp, bracket, fraction
        e = np.clip(el, eg[0], eg[-1])
        j = np.clip(np.searchsorted(eg, e, side="right") - 1, 0, n_el - 2)
        te = (e - eg[j]) / (eg[j + 1] - eg[j])
        # azimuth: periodic, nodes extended by one period
        ext = np.append(ag, ag[0] + 360.0)
        a = (az - ag[0]) % 360.0 + ag[0]
        i = np.clip(np.searchsorted(ext, a, side="right") - 1, 0, n_az - 1)
        ta = (a - ext[i]) / (ext[i + 1] - ext[i])
        i1 = (i + 1) % n_az
        f, m = self._flat_tables
        i0, i1 = i * n_el, i1 * n_el
        kernel = _interp_kernel()
        if kernel is not None:
            # writable C arrays (float64, the rows int64): the one signature
            # compile_lookup makes (lusee_geom.compiled.writable)
            k0, k1 = (np.ascontiguousarray(k, dtype=np.int64) for k in (i0 + j, i1 + j))
            out = np.empty((len(s), self.n_cells))
            return kernel(
                f, m, k0, k1, writable(ta), writable(te), writable(s), writable(self.normal),
                float(COS_MIN), out,
            )  # fmt: skip
        shape = (len(s), self.n_cells)
        num, den, tmp = np.zeros(shape), np.zeros(shape), np.empty(shape)
        for k, w in (
            (i0 + j, (1.0 - ta) * (1.0 - te)),
            (i1 + j, ta * (1.0 - te)),
            (i0 + j + 1, (1.0 - ta) * te),
            (i1 + j + 1, ta * te),
        ):
            wc = w[:, None]
            np.take(f, k, axis=0, out=tmp)
            tmp *= wc
            num += tmp
            np.take(m, k, axis=0, out=tmp)
            tmp *= wc
            den += tmp
        # where no weighted node faces the sun, num is 0 too (masked values are 0)
        np.divide(num, den, out=num, where=den > 0.0)
        nrm = self.normal
        cos = s[:, 0:1] * nrm[:, 0] + s[:, 1:2] * nrm[:, 1] + s[:, 2:3] * nrm[:, 2]
        num *= cos > COS_MIN
        return np.minimum(num, 1.0, out=num)

    # ---- files

    def to_dataset(self) -> xr.Dataset:
        """The table as an :class:`xarray.Dataset` (dims ``az``, ``el``, ``cell``, ``xyz``)."""
        import xarray as xr

        az = np.asarray(self.az_deg, dtype=float)
        el = np.asarray(self.el_deg, dtype=float)
        az_attrs = {"units": "degree", "long_name": "sun azimuth in the lander body frame "
                    "(from +y North toward +x East)"}  # fmt: skip
        el_attrs = {"units": "degree", "long_name": "sun elevation above the body x-y plane"}
        return xr.Dataset(
            data_vars={
                "lit_fraction": (
                    ("az", "el", "cell"),
                    np.asarray(self.lit_fraction),
                    {"units": "1", "long_name": "lit fraction of the cell area"},
                ),
                "normal": (
                    ("cell", "xyz"),
                    np.asarray(self.normal),
                    {"units": "1", "long_name": "cell unit normal in the lander body frame"},
                ),
            },
            coords={
                # CF coordinate variables (named as their dimensions) and, for
                # readers of earlier files, the same values as az_deg / el_deg
                "az": ("az", az, az_attrs),
                "el": ("el", el, el_attrs),
                "az_deg": ("az", az, az_attrs),
                "el_deg": ("el", el, el_attrs),
                "cell_id": (
                    "cell",
                    np.asarray(self.cell_id).astype(object),
                    {"long_name": "PV cell id"},
                ),
                "xyz": (
                    "xyz",
                    np.array(["x", "y", "z"], dtype=object),
                    {"long_name": "body-frame axis"},
                ),
            },
            attrs=dict(self.metadata),
        )

    def to_netcdf(self, path: str | os.PathLike[str]) -> Path:
        """Write the table to a NetCDF-4 (HDF5) file, atomically.

        CF-1.10 (:func:`lusee_geom.fileio.write_netcdf`): variables
        ``lit_fraction (az, el, cell)`` (float64, deflated) and ``normal (cell,
        xyz)``, coordinate variables ``az (az)`` and ``el (el)`` [degree] (also
        as ``az_deg``, ``el_deg``), ``cell_id (cell)`` and ``xyz``; global
        attributes ``Conventions``, ``title``, ``source`` and :attr:`metadata`
        (numbers typed).

        Parameters
        ----------
        path : path
            Target file (conventionally ``.nc``); written through a temporary
            file beside it and renamed on success.

        Returns
        -------
        Path
        """
        from lusee_geom.fileio import write_netcdf

        # lossless deflate: the table is mostly exact 0s and 1s (about 8x smaller)
        return write_netcdf(self.to_dataset(), path, title="LuSEE-Night shading lookup table")

    @classmethod
    def from_netcdf(cls, path: str | os.PathLike[str]) -> ShadingLUT:
        """Read a table written by :meth:`to_netcdf`.

        Parameters
        ----------
        path : path

        Returns
        -------
        ShadingLUT

        Raises
        ------
        InputError
            Naming the file (and the field): unreadable or not NetCDF/HDF5, a
            missing variable, wrong dimensions, bad grids, or lit fractions
            outside [0, 1].
        """
        import xarray as xr

        path = Path(path)
        if not path.is_file():
            raise InputError("no such file", source=path)
        try:
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                ds = ds.load()
        except Exception as exc:  # h5py / h5netcdf raise several types
            raise InputError(
                f"not a readable NetCDF-4 shading LUT ({type(exc).__name__}: {exc})", source=path
            ) from None
        want = {
            "lit_fraction": ("az", "el", "cell"),
            "normal": ("cell", "xyz"),
            "az_deg": ("az",),
            "el_deg": ("el",),
            "cell_id": ("cell",),
        }
        for name, dims in want.items():
            if name not in ds.variables:
                raise InputError(f"missing variable {name!r}", source=path, field=name)
            got = tuple(ds[name].dims)
            if got != dims:
                raise InputError(f"expected dimensions {dims}, got {got}", source=path, field=name)
        if ds.sizes.get("xyz") != 3:
            raise InputError(
                f"expected 3 components, got {ds.sizes.get('xyz')}", source=path, field="normal"
            )
        lit = np.asarray(ds["lit_fraction"].values)
        if not np.issubdtype(lit.dtype, np.floating):
            raise InputError(
                f"expected floating-point values, got {lit.dtype}",
                source=path,
                field="lit_fraction",
            )
        lit = lit.astype(np.float64)
        if not np.isfinite(lit).all() or lit.min(initial=0.0) < 0.0 or lit.max(initial=0.0) > 1.0:
            raise InputError("expected finite values in [0, 1]", source=path, field="lit_fraction")
        try:
            return cls(
                az_deg=np.asarray(ds["az_deg"].values, dtype=float),
                el_deg=np.asarray(ds["el_deg"].values, dtype=float),
                cell_id=np.asarray(ds["cell_id"].values).astype(str),
                normal=np.asarray(ds["normal"].values, dtype=float),
                lit_fraction=lit,
                metadata=netcdf_metadata(ds.attrs),
            )
        except InputError as exc:
            raise InputError(exc.message, source=path, field=exc.field) from None


# --------------------------------------------------------------------------------------
# Building
# --------------------------------------------------------------------------------------


def scene_geometry_hash(scene: ShadowScene) -> str:
    """SHA-256 hex digest of a scene's posed occluder geometry (body frame).

    Covers the part names, vertices (little-endian float64) and faces
    (little-endian int64) as posed in the scene, so it changes with the
    turntable angle; it identifies what a table was shaded against.
    """
    h = hashlib.sha256(b"lusee_geom.lut.scene/v1\0")

    def put(b: bytes) -> None:
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)

    for name, mesh in zip(scene.part_names, scene.meshes, strict=False):
        put(str(name).encode("utf-8"))
        put(np.ascontiguousarray(np.asarray(mesh.vertices) + 0.0, dtype="<f8").tobytes())
        put(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    return h.hexdigest()


def _grid_description(az: NDArray[np.float64], el: NDArray[np.float64]) -> str:
    d = np.diff(np.append(az, az[0] + 360.0))
    if np.allclose(d, d[0], rtol=0.0, atol=1e-9):
        a = f"az: {az.size} nodes, uniform {d[0]:g} deg from {az[0]:g} deg (periodic)"
    else:
        a = f"az: {az.size} nodes in [{az[0]:g}, {az[-1]:g}] deg (periodic)"
    e = f"el: {el.size} nodes [{', '.join(f'{x:g}' for x in el)}] deg"
    return f"{a}; {e}"


def _sun_kwargs(
    sun_disk: str, angular_radius_deg: float, disk_samples: int, method: str = "exact"
) -> dict[str, Any]:
    kw: dict[str, Any] = {"method": method, "sun_disk": sun_disk}
    if sun_disk == "disk":
        kw.update(angular_radius_deg=angular_radius_deg, disk_samples=disk_samples)
    return kw


def _node_kwargs(method: str) -> dict[str, Any]:
    """The ``sampled`` resolution of table nodes for ``method`` (none for exact)."""
    if method == "exact":
        return {}
    return {"grid_mm": LUT_SAMPLED_GRID_MM, "edge_tol_mm": LUT_SAMPLED_EDGE_TOL_MM}


def build_lut(
    scene: ShadowScene,
    az_deg: ArrayLike | None = None,
    el_deg: ArrayLike | None = None,
    *,
    progress: Callable[[int], None] | None = None,
    metadata: Mapping[str, Any] | None = None,
    sun_disk: Literal["point", "disk"] = "point",
    angular_radius_deg: float = SUN_ANGULAR_RADIUS_1AU_DEG,
    disk_samples: int = DISK_SAMPLES,
    method: str = "exact",
) -> ShadingLUT:
    """Tabulate the exact lit fraction of every cell of ``scene`` over a direction grid.

    All grid directions go to one batched
    ``compute_shading(scene, ..., method="exact")`` call. A zenith (or
    nadir) row is computed once at exactly (0, 0, +-1) and copied to every
    azimuth.

    Parameters
    ----------
    scene : ShadowScene
        Occluders and cells (:meth:`ShadowScene.from_assembly`).
    az_deg : (n_az,) float [deg], optional
        Azimuth nodes, strictly increasing in [0, 360); default
        :func:`default_azimuth_grid_deg`.
    el_deg : (n_el,) float [deg], optional
        Elevation nodes, strictly increasing in [-90, 90], at least two;
        default :func:`default_elevation_grid_deg`.
    progress : callable, optional
        Passed to :func:`compute_shading` (called with direction counts).
    metadata : mapping, optional
        Extra provenance entries (values converted with ``str``), e.g.
        ``assembly_sha256`` and ``turntable_deg``, which a bare scene does
        not know; see :func:`build_lut_for_assembly`.
    sun_disk : {"point", "disk"}
        Sun model of :func:`compute_shading`. ``"point"`` (default, as in
        the shadow engine) is a point at the disk centre; ``"disk"``
        averages ``disk_samples`` directions over a disk of
        ``angular_radius_deg`` [deg] (penumbra), at ``disk_samples`` times
        the build cost. The thin monopoles of the LuSEE-Night model are
        narrower than the solar disk seen from a few metres, so there the
        two models differ by more than the interpolation error (see the
        module docstring).
    angular_radius_deg : float [deg]
        Solar angular radius for ``"disk"`` (default its value at 1 au).
    disk_samples : int
        Directions over the disk for ``"disk"``.
    method : {"exact", "auto", "sampled"}
        Shadow method of :func:`compute_shading`. ``"exact"`` (default) makes
        every node bit-identical to a direct exact computation; ``"auto"`` or
        ``"sampled"`` suit CAD-scale (e.g. million-triangle, open) assemblies:
        ``sampled`` nodes use the table's node resolution
        (:data:`LUT_SAMPLED_GRID_MM`, :data:`LUT_SAMPLED_EDGE_TOL_MM`) and
        carry the measured error of "Node error" in the module docstring.
        ``metadata["method"]`` is the method used.

    Returns
    -------
    ShadingLUT

    Raises
    ------
    InputError
        Bad grids or sun model.
    """
    import lusee_geom

    az = _check_grid(
        default_azimuth_grid_deg() if az_deg is None else az_deg, "az_deg", 0.0, 360.0, True, 1
    )
    el = _check_grid(
        default_elevation_grid_deg() if el_deg is None else el_deg, "el_deg", -90.0, 90.0, False, 2
    )
    pole = np.abs(el) == 90.0
    a, e = np.meshgrid(az, el[~pole], indexing="ij")  # (n_az, n_free)
    dirs = [vector_from_az_el(a, e).reshape(-1, 3)]
    dirs += [np.array([[0.0, 0.0, np.sign(x)]]) for x in el[pole]]
    s = np.concatenate(dirs)
    if method not in ("exact", "auto", "sampled"):
        raise InputError(f"expected one of exact, auto, sampled, got {method!r}", field="method")
    shaded = compute_shading(
        scene,
        s,
        progress=progress,
        **_sun_kwargs(sun_disk, angular_radius_deg, disk_samples, method),
        **_node_kwargs(method),
    )
    lit = shaded.lit_fraction
    n_cells = scene.layout.n_cells
    table = np.empty((az.size, el.size, n_cells))
    n_free = int((~pole).sum())
    table[:, ~pole] = lit[: az.size * n_free].reshape(az.size, n_free, n_cells)
    for k, jj in enumerate(np.flatnonzero(pole)):
        table[:, jj] = lit[az.size * n_free + k][None, :]
    meta = {
        "format": LUT_FORMAT,
        "lusee_version": str(lusee_geom.__version__),
        "method": shaded.method,
        "sun_disk": sun_disk,
        "scene_geometry_sha256": scene_geometry_hash(scene),
        "layout_sha256": scene.layout.content_hash(),
        "grid": _grid_description(az, el),
        "interpolation": (
            "bilinear in (az, el), periodic in az, weights restricted to front-facing "
            "nodes per cell, 0 where n.s <= COS_MIN"
        ),
        "lit_fraction_dtype": "float64",
    }
    if sun_disk == "disk":
        meta["angular_radius_deg"] = repr(float(angular_radius_deg))
        meta["disk_samples"] = str(int(disk_samples))
    if shaded.method == "sampled":
        meta["sampled_grid_mm"] = repr(LUT_SAMPLED_GRID_MM)
        meta["sampled_edge_tol_mm"] = repr(LUT_SAMPLED_EDGE_TOL_MM)
        meta["sampled_error_bound_max"] = repr(float(np.max(shaded.lit_error_bound, initial=0.0)))
        meta["node_error"] = SAMPLED_NODE_ERROR
    if metadata:
        meta.update({str(k): str(v) for k, v in metadata.items()})
    return ShadingLUT(
        az_deg=az,
        el_deg=el,
        cell_id=np.asarray(scene.layout.cell_id),
        normal=np.asarray(scene.layout.normal),
        lit_fraction=table,
        metadata=meta,
    )


def build_lut_for_assembly(
    assembly: Assembly,
    layout: Layout,
    turntable_deg: float = 0.0,
    az_deg: ArrayLike | None = None,
    el_deg: ArrayLike | None = None,
    *,
    progress: Callable[[int], None] | None = None,
    **shading: Any,
) -> ShadingLUT:
    """Pose ``assembly`` at ``turntable_deg`` [deg] for ``layout`` and tabulate it.

    Same as ``build_lut(ShadowScene.from_assembly(assembly, layout,
    turntable_deg), ...)`` with ``assembly_sha256``
    (:meth:`~lusee_geom.assembly.Assembly.content_hash`), ``assembly`` (its
    name) and ``turntable_deg`` added to the metadata. ``shading`` passes
    ``sun_disk``, ``angular_radius_deg`` and ``disk_samples`` to
    :func:`build_lut`.
    """
    scene = ShadowScene.from_assembly(assembly, layout, turntable_deg)
    return build_lut(
        scene,
        az_deg,
        el_deg,
        progress=progress,
        metadata=_assembly_metadata(assembly, turntable_deg),
        **shading,
    )


# --------------------------------------------------------------------------------------
# Caching across runs
# --------------------------------------------------------------------------------------

#: Result-cache kind of lookup tables (``<cache_dir>/lut/<key>.npz``).
LUT_CACHE_KIND = "lut"


def _shading_code_digest() -> str:
    """SHA-256 of the sources a table depends on (this module and the shadow engines)."""
    import sys

    from lusee_geom.shading import engine_source_digest

    return engine_source_digest(sys.modules[__name__])


def lut_cache_key(
    scene: ShadowScene,
    az_deg: ArrayLike | None = None,
    el_deg: ArrayLike | None = None,
    *,
    metadata: Mapping[str, Any] | None = None,
    sun_disk: Literal["point", "disk"] = "point",
    angular_radius_deg: float = SUN_ANGULAR_RADIUS_1AU_DEG,
    disk_samples: int = DISK_SAMPLES,
    method: str = "exact",
) -> str:
    """Content key of the table :func:`build_lut` would make from these arguments.

    A SHA-256 (:func:`lusee_geom.cache.content_key`) of the posed occluder
    geometry (:func:`scene_geometry_hash`: every vertex and face, so the
    turntable angle is in it), the cells (:meth:`Layout.content_hash`), the
    grids, the shadow method (with the ``sampled`` node resolution, so a
    table of another resolution is another entry) and sun model, the extra
    metadata, and the
    sources of this module and the shadow engines (an edited engine never
    reuses an old table).
    """
    from lusee_geom.cache import content_key

    az = np.asarray(default_azimuth_grid_deg() if az_deg is None else az_deg, dtype=float)
    el = np.asarray(default_elevation_grid_deg() if el_deg is None else el_deg, dtype=float)
    disk = sun_disk == "disk"
    return content_key(
        kind="lut",
        format=LUT_FORMAT,
        geometry=scene_geometry_hash(scene),
        layout=scene.layout.content_hash(),
        az_deg=az,
        el_deg=el,
        method=str(method),
        nodes=_node_kwargs(str(method)) or None,
        sun_disk=str(sun_disk),
        angular_radius_deg=float(angular_radius_deg) if disk else None,
        disk_samples=int(disk_samples) if disk else None,
        metadata={str(k): str(v) for k, v in dict(metadata or {}).items()},
        code=_shading_code_digest(),
    )


def _lut_from_entry(arrays: Mapping[str, np.ndarray], scene: ShadowScene) -> ShadingLUT | None:
    """The table of a cache entry, or None when it is not a table of ``scene``."""
    import json

    try:
        meta = json.loads(str(arrays["metadata_json"]))
        lut = ShadingLUT(
            az_deg=arrays["az_deg"],
            el_deg=arrays["el_deg"],
            cell_id=arrays["cell_id"],
            normal=arrays["normal"],
            lit_fraction=arrays["lit_fraction"],
            metadata=meta,
        )
    except (KeyError, ValueError, TypeError, InputError):
        return None
    lit = lut.lit_fraction
    if (
        list(lut.cell_id) != [str(c) for c in scene.layout.cell_id]
        or not np.array_equal(lut.normal, np.asarray(scene.layout.normal, dtype=float))
        or lut.metadata.get("scene_geometry_sha256") != scene_geometry_hash(scene)
        or lut.metadata.get("layout_sha256") != scene.layout.content_hash()
        or not np.isfinite(lit).all()
        or lit.min(initial=0.0) < 0.0
        or lit.max(initial=0.0) > 1.0
    ):
        return None
    return lut


def cached_lut(
    scene: ShadowScene,
    az_deg: ArrayLike | None = None,
    el_deg: ArrayLike | None = None,
    *,
    cache: Any = None,
    progress: Callable[[int], None] | None = None,
    metadata: Mapping[str, Any] | None = None,
    **shading: Any,
) -> tuple[ShadingLUT, bool]:
    """:func:`build_lut`, stored in and read back from the result cache.

    The entry's key is :func:`lut_cache_key` (geometry, cells, grids,
    method, sun model, code), so a table is reused across runs exactly when
    it would be rebuilt identically. A read is verified twice: the cache
    checks every array against the SHA-256 recorded when it was written
    (:class:`~lusee_geom.cache.ResultCache`; a damaged entry is a miss), and
    the table must name the scene's cells, normals, geometry hash and
    layout hash (anything else is rebuilt and overwritten). NumPy arrays
    only, no pickle; written atomically.

    Parameters
    ----------
    scene, az_deg, el_deg, progress, metadata, **shading
        As :func:`build_lut` (``shading``: ``sun_disk``,
        ``angular_radius_deg``, ``disk_samples``, ``method``).
    cache : lusee_geom.cache.ResultCache, optional
        Default ``ResultCache()`` (``$LUSEE_CACHE_DIR``, see
        :func:`lusee_geom.cache.cache_dir`).

    Returns
    -------
    lut : ShadingLUT
    hit : bool
        True when the table came from the cache.
    """
    import json

    from lusee_geom.cache import ResultCache

    cache = ResultCache() if cache is None else cache
    key = lut_cache_key(scene, az_deg, el_deg, metadata=metadata, **shading)
    arrays = cache.get(key, LUT_CACHE_KIND)
    if arrays is not None:
        lut = _lut_from_entry(arrays, scene)
        if lut is not None:
            return lut, True
    lut = build_lut(scene, az_deg, el_deg, progress=progress, metadata=metadata, **shading)
    cache.put(
        key,
        LUT_CACHE_KIND,
        {
            "az_deg": lut.az_deg,
            "el_deg": lut.el_deg,
            "cell_id": np.asarray(lut.cell_id).astype(str),
            "normal": lut.normal,
            "lit_fraction": lut.lit_fraction,
            "metadata_json": np.array(json.dumps(lut.metadata, sort_keys=True)),
        },
        meta={"shape": list(lut.shape), "method": lut.metadata.get("method", "")},
    )
    return lut, False


def _assembly_metadata(assembly: Assembly, turntable_deg: float) -> dict[str, str]:
    return {
        "assembly_sha256": assembly.content_hash(),
        "assembly": getattr(assembly, "name", ""),
        "turntable_deg": repr(float(turntable_deg)),
    }


def cached_lut_for_assembly(
    assembly: Assembly,
    layout: Layout,
    turntable_deg: float = 0.0,
    az_deg: ArrayLike | None = None,
    el_deg: ArrayLike | None = None,
    *,
    cache: Any = None,
    progress: Callable[[int], None] | None = None,
    **shading: Any,
) -> tuple[ShadingLUT, bool]:
    """:func:`build_lut_for_assembly` through the result cache (:func:`cached_lut`).

    Returns ``(lut, hit)``.
    """
    scene = ShadowScene.from_assembly(assembly, layout, turntable_deg)
    return cached_lut(
        scene,
        az_deg,
        el_deg,
        cache=cache,
        progress=progress,
        metadata=_assembly_metadata(assembly, turntable_deg),
        **shading,
    )


# --------------------------------------------------------------------------------------
# Accuracy
# --------------------------------------------------------------------------------------


def interpolation_error(
    lut: ShadingLUT,
    scene: ShadowScene,
    n_samples: int = 2000,
    seed: int = 0,
    *,
    band_edges_deg: ArrayLike = (0.0, 5.0, 15.0, 90.0),
) -> dict[str, Any]:
    """Error of :meth:`ShadingLUT.lit_fraction_at` against direct exact shading.

    Sun directions are drawn uniformly over the sphere cap above the table's
    lowest elevation (``sin el`` uniform in ``[sin el_min, 1]``, azimuth
    uniform), then shaded directly with ``compute_shading(method="exact")``
    and the table's sun model (``metadata["sun_disk"]``, with
    ``angular_radius_deg`` and ``disk_samples`` for ``"disk"``).

    Parameters
    ----------
    lut : ShadingLUT
    scene : ShadowScene
        The scene the table was built from (same cells, same order).
    n_samples : int
        Number of random directions.
    seed : int
        Seed of :func:`numpy.random.default_rng`.
    band_edges_deg : (k,) float [deg]
        Elevation band edges; a band from the table's lowest elevation to
        the first edge is added when the table reaches lower.

    Returns
    -------
    dict
        ``n_samples``, ``n_cells``, ``seed``; ``max_abs`` and ``rms_abs``
        (over all cells and samples, lit-fraction units), ``rms_abs_front``
        (over the (sample, cell) pairs where the cell faces the sun),
        ``max_abs_x_cos`` (the error times the cosine of incidence: the
        error in units of the cell's normal-incidence power), ``worst``
        (``az_deg``, ``el_deg``, ``cell_id``, ``lut``, ``direct`` of the
        largest error), and ``bands``: for each ``"lo-hi"`` band [deg]
        (``lo <= el < hi``; the last band includes 90) a dict with
        ``n_samples``, ``max_abs``, ``rms_abs``, ``rms_abs_front``,
        ``max_abs_x_cos``.

    Raises
    ------
    InputError
        The scene's cells differ from the table's.
    """
    if list(scene.layout.cell_id) != list(lut.cell_id):
        raise InputError("the scene's cells differ from the table's", field="scene")
    if int(n_samples) < 1:
        raise InputError(f"expected a positive count, got {n_samples!r}", field="n_samples")
    n = int(n_samples)
    rng = np.random.default_rng(seed)
    lo = float(lut.el_deg[0])
    z = rng.uniform(math.sin(math.radians(lo)), 1.0, n)
    az = rng.uniform(0.0, 360.0, n)
    el = np.degrees(np.arcsin(z))
    s = vector_from_az_el(az, el)
    meta = lut.metadata
    direct = compute_shading(
        scene,
        s,
        **_sun_kwargs(
            meta.get("sun_disk", "point"),
            float(meta.get("angular_radius_deg", SUN_ANGULAR_RADIUS_1AU_DEG)),
            int(meta.get("disk_samples", DISK_SAMPLES)),
        ),
    )
    got = lut.lit_fraction_at(s)
    err = np.abs(got - direct.lit_fraction)
    front = direct.cos_incidence > COS_MIN
    k = np.unravel_index(int(np.argmax(err)), err.shape)

    weighted = err * direct.cos_incidence

    def stats(rows: NDArray[np.bool_]) -> dict[str, float | int]:
        e, f = err[rows], front[rows]
        return {
            "n_samples": int(rows.sum()),
            "max_abs": float(e.max()) if e.size else 0.0,
            "rms_abs": float(np.sqrt(np.mean(e**2))) if e.size else 0.0,
            "rms_abs_front": float(np.sqrt(np.mean(e[f] ** 2))) if f.any() else 0.0,
            "max_abs_x_cos": float(weighted[rows].max()) if e.size else 0.0,
        }

    edges = np.asarray(band_edges_deg, dtype=float)
    edges = edges[(edges > lo) & (edges <= 90.0)]
    edges = np.unique(np.concatenate([[lo], edges, [90.0]]))
    bands = {}
    for b0, b1 in itertools.pairwise(edges):
        rows = (el >= b0) & (el < b1) if b1 < 90.0 else (el >= b0)
        bands[f"{b0:g}-{b1:g}"] = stats(rows)
    everything = stats(np.ones(n, dtype=bool))
    return {
        "n_samples": n,
        "n_cells": lut.n_cells,
        "seed": seed,
        "max_abs": everything["max_abs"],
        "rms_abs": everything["rms_abs"],
        "rms_abs_front": everything["rms_abs_front"],
        "max_abs_x_cos": everything["max_abs_x_cos"],
        "worst": {
            "az_deg": float(az[k[0]]),
            "el_deg": float(el[k[0]]),
            "cell_id": str(lut.cell_id[k[1]]),
            "lut": float(got[k]),
            "direct": float(direct.lit_fraction[k]),
        },
        "bands": bands,
    }
