"""Plane-of-array irradiance on PV cells and the paper-level power model.

The Moon has no atmosphere, so the only source is the direct solar beam:

``E = S (1 au / r)**2 * f_disk * f_lit * max(cos i, 0)``

with ``S`` the solar constant at 1 au (1361 W m-2, Kopp and Lean 2011 [1]_),
``r`` the site-to-sun distance, ``f_disk`` the fraction of the solar disk
above the horizon (:func:`lusee_geom.sun.disk_fraction`), ``f_lit`` the lit
fraction of the cell from the shading model and ``i`` the angle between the
sun and the cell normal. There is no diffuse sky term.

Light reflected by the regolith is neglected by default. The lunar
regolith's Bond albedo is about 0.1 (highlands somewhat more), and a vertical
side panel sees the ground over half of its hemisphere, so the neglected
term is at most a few per cent of the direct beam on a side panel when the
sun is high, and zero for an upward-facing top panel. It can be switched on
with ``albedo`` (isotropic Lambertian ground, unshaded by the lander): see
:func:`plane_of_array_irradiance`.

Every function is vectorised over time; time is the leading axis and
per-cell arrays are (n_t, n_cells).

References
----------
.. [1] Kopp, G. and Lean, J. L. (2011), "A new, lower value of total solar
   irradiance: Evidence and climate significance", Geophys. Res. Lett. 38,
   L01706. https://doi.org/10.1029/2010GL045777
.. [2] Duffie, J. A. and Beckman, W. A. (2013), *Solar Engineering of
   Thermal Processes*, 4th ed., sec. 2.16 (isotropic ground-reflected term,
   view factor ``(1 - cos beta) / 2``). https://doi.org/10.1002/9781118671603
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.constants import SOLAR_CONSTANT_W_M2
from lusee_geom.errors import InputError

__all__ = [
    "ground_view_factor",
    "plane_of_array_irradiance",
    "simple_power_W",
]


def _finite(name: str, value: ArrayLike) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected numbers: {exc}", field=name) from exc
    if not np.all(np.isfinite(arr)):
        raise InputError("expected finite numbers (no NaN or inf)", field=name)
    return arr


def _in_range(name: str, arr: NDArray[np.float64], lo: float, hi: float) -> None:
    if np.any((arr < lo) | (arr > hi)):
        bad = arr[(arr < lo) | (arr > hi)].ravel()[0]
        raise InputError(f"value {bad!r} outside [{lo:g}, {hi:g}]", field=name)


def _per_time(name: str, value: ArrayLike, n_t: int) -> NDArray[np.float64]:
    arr = _finite(name, value)
    if arr.ndim == 0:
        return np.full(n_t, float(arr))
    if arr.shape != (n_t,):
        raise InputError(
            f"expected shape ({n_t},) (one value per time), got {arr.shape}", field=name
        )
    return arr


def ground_view_factor(tilt_deg: ArrayLike) -> NDArray[np.float64]:
    """View factor from a tilted plane to an infinite flat ground [2]_.

    Parameters
    ----------
    tilt_deg : (...) float [deg]
        Angle between the panel normal and local Up: 0 for a top panel facing
        the zenith, 90 for a vertical side panel.

    Returns
    -------
    (...) float
        ``(1 - cos tilt) / 2``: 0 for an upward panel, 0.5 for a vertical one.
    """
    t = _finite("tilt_deg", tilt_deg)
    return (1.0 - np.cos(np.deg2rad(t))) / 2.0


def plane_of_array_irradiance(
    lit_fraction: ArrayLike,
    cos_incidence: ArrayLike,
    disk_fraction: ArrayLike,
    distance_au: ArrayLike,
    solar_constant_W_m2: float = SOLAR_CONSTANT_W_M2,
    *,
    albedo: float = 0.0,
    ground_view_factor: ArrayLike | None = None,
    sun_cos_zenith: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Irradiance on each cell [W m-2], direct beam (plus optional ground term).

    ``E = S (1 au / r)**2 * f_disk * f_lit * max(cos i, 0)
    + albedo * S (1 au / r)**2 * f_disk * max(cos z, 0) * F_ground``

    Parameters
    ----------
    lit_fraction : (n_t, n_cells) float
        Lit fraction of each cell's area, in [0, 1] (broadcastable to
        (n_t, n_cells), e.g. 1.0 for no shading).
    cos_incidence : (n_t, n_cells) float
        Cosine of the angle between the sun direction and the cell's outward
        normal, in [-1, 1]; negative values (sun behind the cell) give 0.
    disk_fraction : (n_t,) float
        Fraction of the solar disk above the horizon, in [0, 1].
    distance_au : (n_t,) float [au]
        Site-to-sun distance (> 0).
    solar_constant_W_m2 : float [W m-2]
        Total solar irradiance at 1 au; default
        :data:`lusee_geom.constants.SOLAR_CONSTANT_W_M2` (1361).
    albedo : float
        Bond albedo of the regolith for the optional ground-reflected term,
        in [0, 1]; default 0 (neglected, as in the paper).
    ground_view_factor : (n_cells,) float, optional
        View factor from each cell to the ground, e.g.
        ``ground_view_factor(tilt_deg)`` (0.5 for vertical side panels, 0 for
        the top). Required when ``albedo > 0``.
    sun_cos_zenith : (n_t,) float, optional
        Cosine of the sun's zenith angle (``sin`` of the altitude), which sets
        the irradiance on the ground. Required when ``albedo > 0``.

    Returns
    -------
    (n_t, n_cells) float [W m-2]
        Plane-of-array irradiance, >= 0.

    Raises
    ------
    InputError
        For non-finite values, values out of range, shapes that do not match,
        or ``albedo > 0`` without ``ground_view_factor`` and
        ``sun_cos_zenith``.

    Notes
    -----
    The ground term treats the regolith as an infinite, flat, isotropic
    (Lambertian) reflector lit by the same (partly set) disk, with the
    lander's own shadow on the ground ignored and no shading of the reflected
    light by the structure. It is an upper-bound style estimate for side
    panels, not a radiosity model.
    """
    lit = _finite("lit_fraction", lit_fraction)
    cosi = _finite("cos_incidence", cos_incidence)
    _in_range("lit_fraction", lit, 0.0, 1.0)
    _in_range("cos_incidence", cosi, -1.0 - 1e-12, 1.0 + 1e-12)
    try:
        shape = np.broadcast_shapes(lit.shape, cosi.shape)
    except ValueError as exc:
        raise InputError(
            f"lit_fraction {lit.shape} and cos_incidence {cosi.shape} do not broadcast",
            field="cos_incidence",
        ) from exc
    if len(shape) != 2:
        raise InputError(
            f"expected (n_t, n_cells) arrays, got broadcast shape {shape}", field="lit_fraction"
        )
    n_t = shape[0]
    disk = _per_time("disk_fraction", disk_fraction, n_t)
    _in_range("disk_fraction", disk, 0.0, 1.0)
    dist = _per_time("distance_au", distance_au, n_t)
    if np.any(dist <= 0.0):
        raise InputError("distance must be > 0 au", field="distance_au")
    s = float(_finite("solar_constant_W_m2", solar_constant_W_m2))
    if s < 0.0:
        raise InputError("solar constant must be >= 0 W m-2", field="solar_constant_W_m2")
    a = float(_finite("albedo", albedo))
    _in_range("albedo", np.asarray(a), 0.0, 1.0)

    beam = s / dist**2 * disk  # (n_t,) normal-incidence irradiance of the visible disk
    e = beam[:, None] * lit * np.clip(cosi, 0.0, 1.0)
    e = np.broadcast_to(e, shape).astype(float, copy=True)
    if a > 0.0:
        if ground_view_factor is None or sun_cos_zenith is None:
            raise InputError(
                "albedo > 0 needs ground_view_factor (n_cells,) and sun_cos_zenith (n_t,)",
                field="albedo",
            )
        fg = _finite("ground_view_factor", ground_view_factor)
        _in_range("ground_view_factor", fg, 0.0, 1.0)
        if fg.ndim == 0:
            fg = np.full(shape[1], float(fg))
        if fg.shape != (shape[1],):
            raise InputError(
                f"expected shape ({shape[1]},) (one value per cell), got {fg.shape}",
                field="ground_view_factor",
            )
        cz = _per_time("sun_cos_zenith", sun_cos_zenith, n_t)
        e += a * (beam * np.clip(cz, 0.0, 1.0))[:, None] * fg[None, :]
    return e


def simple_power_W(
    irradiance_W_m2: ArrayLike,
    area_m2: ArrayLike,
    efficiency: ArrayLike,
    derate: ArrayLike = 1.0,
) -> NDArray[np.float64]:
    """Paper-level PV power: irradiance x area x efficiency x derate.

    Each cell delivers its own share; there is no series-string mismatch, no
    bypass-diode loss and no MPPT loss (see :mod:`lusee_sim.string` for those).

    Parameters
    ----------
    irradiance_W_m2 : (n_t, n_cells) float [W m-2]
        Plane-of-array irradiance (:func:`plane_of_array_irradiance`).
    area_m2 : (n_cells,) float [m2]
        Active area of each cell (or panel, if columns are panels).
    efficiency : float, (n_cells,) or (n_t, n_cells) float
        Conversion efficiency (fraction), e.g. from
        :meth:`lusee_sim.efficiency.EfficiencyTable.at` at the PV temperature.
    derate : float, (n_cells,) or (n_t, n_cells) float
        Extra multiplier, e.g. :meth:`lusee_sim.efficiency.Derates.factor`.

    Returns
    -------
    (n_t, n_cells) float [W]
        Electrical power per cell.

    Raises
    ------
    InputError
        For non-finite or negative inputs, efficiencies or derates outside
        [0, 1], or shapes that do not broadcast.
    """
    e = _finite("irradiance_W_m2", irradiance_W_m2)
    area = _finite("area_m2", area_m2)
    eff = _finite("efficiency", efficiency)
    der = _finite("derate", derate)
    if np.any(e < 0.0):
        raise InputError("irradiance must be >= 0 W m-2", field="irradiance_W_m2")
    if np.any(area < 0.0):
        raise InputError("area must be >= 0 m2", field="area_m2")
    _in_range("efficiency", eff, 0.0, 1.0)
    _in_range("derate", der, 0.0, 1.0)
    try:
        return np.asarray(e * area * eff * der, dtype=float)
    except ValueError as exc:
        raise InputError(
            f"shapes do not broadcast: irradiance {e.shape}, area {area.shape}, "
            f"efficiency {eff.shape}, derate {der.shape}",
            field="area_m2",
        ) from exc
