"""Relay passes: the Lunar Pathfinder orbit as seen from the LuSEE-Night site.

Model (the LuSEE team's)
------------------------
The relay flies a fixed Keplerian ellipse (no perturbations: the real
frozen orbit's elements drift slowly, which this ignores). Its elements
(:class:`RelayOrbit`) are given in an inertial frame equal to the Moon-fixed
``MOON_ME`` axes *as they stand at the reference time* ``t_ref``; the
perifocal ellipse is oriented by the usual z-x-z rotation
``R = Rz(RAAN) Rx(i) Rz(argp)``. The mean anomaly is 0 at ``t_ref``: the
relay is at **periapsis** then. (The team's parameter is named
``aposelene_ref_time``, but their code starts the orbit at mean anomaly 0,
i.e. periselene; this module follows the code.) The period follows from
Kepler's law, ``T = 2 pi sqrt(a^3 / GM)`` with ``GM = G M_moon``
(about 10.8 h).

The Moon then turns under the orbit; the relay's position in ``MOON_ME`` at
time ``t`` is ``R_ME<-in(t) @ r_orbit(t)``, with two choices for that rotation
(``rotation=``):

``"spice"`` (default)
    The real lunar orientation from the DE421 libration kernels, the same
    orientation model as the sun ephemeris of :mod:`lusee_geom.sun`:
    ``R(t) = pxform('J2000', 'MOON_ME', et) @ pxform('J2000', 'MOON_ME',
    et_ref).T``. It includes the physical librations (about 0.03 deg in
    longitude), the non-uniform rotation relative to the inertial frame and
    the slow precession of the spin axis (18.6 yr period), all relative to
    the Moon's orientation at ``t_ref``.
``"sidereal"``
    The team's simplified model: a uniform rotation about the ``MOON_ME``
    z axis at the sidereal rate, one turn per 27.321661 d,
    ``R(t) = Rz(-2 pi (t - t_ref) / T_sid)`` (passive: the inertial orbit
    appears to turn westward in the Moon-fixed axes).

The two agree at ``t_ref`` and drift apart slowly (the spin-axis
precession, the librations and the difference between the uniform sidereal
rate and the real rotation): measured 0.06 deg after 30 d and 0.86 deg by
2026-01. Over the synodic month from 2026-01-10 they give the same pass
count (47 at a 10 deg mask) and total pass time within 0.3% (245.9 h vs
246.5 h); individual pass times shift by minutes.

Elevation is geometric (no refraction; the Moon has no atmosphere) above the
site's local horizontal plane (Up radial on the spherical Moon, the project
convention of :mod:`lusee_geom.frames`). Terrain and the lander's own
structure are not modelled: use the ``mask_deg`` elevation mask.

Every function is vectorised over time; time is the leading axis.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from os import PathLike
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from lusee_geom import kernels
from lusee_geom.errors import InputError
from lusee_geom.sun import (
    DEFAULT_SITE,
    Site,
    parse_step,
    time_grid,
)
from lusee_geom.times import as_utc, utc_scalar, utc_vector

__all__ = [
    "PASS_COLUMNS",
    "SIDEREAL_MONTH_D",
    "RelayOrbit",
    "in_pass",
    "pass_fraction",
    "read_pass_file",
    "relay_elevation_deg",
    "relay_passes",
    "relay_position_me_m",
]

#: Sidereal rotation period of the Moon used by the ``"sidereal"`` model [d].
SIDEREAL_MONTH_D: float = 27.321661

#: Columns of the table returned by :func:`relay_passes`.
PASS_COLUMNS: tuple[str, ...] = ("start_utc", "end_utc", "duration_h", "max_elevation_deg")

Rotation = Literal["spice", "sidereal"]
_ROTATIONS: tuple[str, ...] = ("spice", "sidereal")

#: Pass boundaries are refined until the bracket is shorter than this [s].
_REFINE_TOL_S: float = 0.5


@dataclass(frozen=True)
class RelayOrbit:
    """Keplerian elements of the relay orbit (Lunar Pathfinder, LuSEE team values).

    Parameters
    ----------
    a_m : float [m]
        Semi-major axis (5738 km).
    e : float
        Eccentricity, in [0, 1).
    inc_deg : float [deg]
        Inclination.
    raan_deg : float [deg]
        Right ascension (longitude) of the ascending node.
    argp_deg : float [deg]
        Argument of periapsis.
    ref_time_utc : str
        Reference time (ISO 8601, UTC): the epoch of the elements and the
        time at which the inertial frame coincides with ``MOON_ME``.
    mean_anomaly_ref_deg : float [deg]
        Mean anomaly at ``ref_time_utc``; 0 is periapsis. The team names its
        reference time ``aposelene_ref_time`` but its code starts at
        periapsis (mean anomaly 0); that is the default here.
    moon_mass_kg : float [kg]
        Mass of the Moon for Kepler's law.
    g_si : float [m^3 kg^-1 s^-2]
        Gravitational constant.

    Raises
    ------
    InputError
        For a non-positive or non-finite semi-major axis, mass or G, an
        eccentricity outside [0, 1), a non-finite angle, or an unreadable
        reference time.
    """

    a_m: float = 5_738_000.0
    e: float = 0.56489
    inc_deg: float = 57.097
    raan_deg: float = 0.0
    argp_deg: float = 72.625
    ref_time_utc: str = "2024-05-01T00:00:00"
    mean_anomaly_ref_deg: float = 0.0
    moon_mass_kg: float = 7.34767309e22
    g_si: float = 6.67430e-11

    def __post_init__(self) -> None:
        for name in ("a_m", "moon_mass_kg", "g_si"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"must be a positive finite number, got {v!r}", field=name)
        if not (isinstance(self.e, int | float) and 0.0 <= self.e < 1.0):
            raise InputError(f"eccentricity must be in [0, 1), got {self.e!r}", field="e")
        for name in ("inc_deg", "raan_deg", "argp_deg", "mean_anomaly_ref_deg"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise InputError(f"must be a finite angle in degrees, got {v!r}", field=name)
        if self.a_m * (1.0 - self.e) <= 0.0:  # pragma: no cover - guarded above
            raise InputError("periapsis radius must be positive", field="a_m")
        utc_scalar(self.ref_time_utc, "ref_time_utc")

    @property
    def gm_m3_s2(self) -> float:
        """Gravitational parameter ``G M_moon`` [m^3 s^-2]."""
        return self.g_si * self.moon_mass_kg

    @property
    def period_s(self) -> float:
        """Orbital period from Kepler's third law [s]."""
        return 2.0 * math.pi * math.sqrt(self.a_m**3 / self.gm_m3_s2)

    @property
    def mean_motion_rad_s(self) -> float:
        """Mean motion ``2 pi / period`` [rad/s]."""
        return 2.0 * math.pi / self.period_s

    @property
    def ref_et(self) -> float:
        """Reference time as ET (TDB seconds past J2000) [s]."""
        return _ref_et(self.ref_time_utc)

    def orientation(self) -> NDArray[np.float64]:
        """Perifocal-to-inertial rotation ``Rz(RAAN) Rx(i) Rz(argp)``.

        Returns
        -------
        (3, 3) float
            Columns are the perifocal P (to periapsis), Q and W (orbit
            normal) axes in the inertial (``MOON_ME`` at ``t_ref``) frame.
        """
        return (
            _rot_z(math.radians(self.raan_deg))
            @ _rot_x(math.radians(self.inc_deg))
            @ _rot_z(math.radians(self.argp_deg))
        )

    def position_inertial_m(self, dt_s: ArrayLike) -> NDArray[np.float64]:
        """Relay position in the inertial frame (``MOON_ME`` at ``t_ref``).

        Parameters
        ----------
        dt_s : (n,) float [s]
            Time since the reference time.

        Returns
        -------
        (n, 3) float [m]
        """
        dt = np.atleast_1d(np.asarray(dt_s, dtype=float))
        m = math.radians(self.mean_anomaly_ref_deg) + self.mean_motion_rad_s * dt
        m = np.mod(m, 2.0 * math.pi)
        ecc_anom = _solve_kepler(m, self.e)
        x = self.a_m * (np.cos(ecc_anom) - self.e)
        y = self.a_m * math.sqrt(1.0 - self.e**2) * np.sin(ecc_anom)
        pq = self.orientation()[:, :2]
        return np.stack([x, y], axis=-1) @ pq.T


@functools.lru_cache(maxsize=16)
def _ref_et(ref_time_utc: str) -> float:
    t = np.atleast_1d(utc_scalar(ref_time_utc, "ref_time_utc"))
    return float(kernels.et_from_utc(t)[0])


def _rot_z(angle: float) -> NDArray[np.float64]:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x(angle: float) -> NDArray[np.float64]:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _solve_kepler(mean_anom: NDArray[np.float64], e: float) -> NDArray[np.float64]:
    """Eccentric anomaly from ``M = E - e sin E`` by Newton's method, vectorised [rad]."""
    ecc = mean_anom + e * np.sin(mean_anom) if e < 0.8 else np.full_like(mean_anom, math.pi)
    for _ in range(50):
        f = ecc - e * np.sin(ecc) - mean_anom
        step = f / (1.0 - e * np.cos(ecc))
        ecc = ecc - step
        if np.all(np.abs(step) < 1e-13):
            break
    return ecc


def _check_rotation(rotation: str) -> None:
    if rotation not in _ROTATIONS:
        raise InputError(
            f"unknown rotation model {rotation!r}; expected one of {', '.join(_ROTATIONS)}",
            field="rotation",
        )


def _me_from_inertial(
    et: NDArray[np.float64], orbit: RelayOrbit, rotation: str, check: bool = True
) -> NDArray[np.float64]:
    """Rotation matrices inertial (``MOON_ME`` at t_ref) -> ``MOON_ME`` at ``et``, (n, 3, 3).

    ``check`` tests the times against the orientation kernel's coverage
    (callers refining inside an already checked window skip it).
    """
    et_ref = orbit.ref_et
    if rotation == "sidereal":
        theta = -2.0 * math.pi * (et - et_ref) / (SIDEREAL_MONTH_D * 86400.0)
        c, s = np.cos(theta), np.sin(theta)
        out = np.zeros((et.size, 3, 3))
        out[:, 0, 0], out[:, 0, 1] = c, -s
        out[:, 1, 0], out[:, 1, 1] = s, c
        out[:, 2, 2] = 1.0
        return out
    import spiceypy

    kernels.load_kernels()
    if check:
        kernels.check_window(kernels.utc_from_et(np.append(et, et_ref)))
    else:
        kernels.check_window(kernels.utc_from_et(np.array([et_ref])), field="ref_time_utc")
    with kernels.SPICE_LOCK:
        ref = np.asarray(spiceypy.pxform("J2000", kernels.MOON_FRAME, et_ref))
        mats = np.array([spiceypy.pxform("J2000", kernels.MOON_FRAME, float(x)) for x in et])
    return mats.reshape(-1, 3, 3) @ ref.T


def _position_me_et(
    et: NDArray[np.float64], orbit: RelayOrbit, rotation: str, check: bool = True
) -> NDArray[np.float64]:
    r_in = orbit.position_inertial_m(et - orbit.ref_et)
    rot = _me_from_inertial(et, orbit, rotation, check)
    return np.einsum("nij,nj->ni", rot, r_in)


def _elevation_et(
    et: NDArray[np.float64], site: Site, orbit: RelayOrbit, rotation: str, check: bool = True
) -> NDArray[np.float64]:
    d = _position_me_et(et, orbit, rotation, check) - site.position_me_m()
    up = site.enu_axes_me()[2]
    sin_el = (d @ up) / np.linalg.norm(d, axis=1)
    return np.degrees(np.arcsin(np.clip(sin_el, -1.0, 1.0)))


def _checked_inputs(
    times: ArrayLike, orbit: RelayOrbit | None, rotation: Rotation
) -> tuple[NDArray[np.float64], RelayOrbit]:
    """Validated TDB seconds of ``times`` (inside the kernels for ``"spice"``) and the orbit."""
    _check_rotation(rotation)
    t = utc_vector(times)
    if rotation == "spice":
        kernels.check_window(t)
    return kernels.et_from_utc(t), RelayOrbit() if orbit is None else orbit


def relay_position_me_m(
    times: ArrayLike,
    orbit: RelayOrbit | None = None,
    rotation: Rotation = "spice",
) -> NDArray[np.float64]:
    """Relay position relative to the Moon's centre in ``MOON_ME``.

    Parameters
    ----------
    times : (n_t,) datetime64 or ISO strings
        UTC.
    orbit : RelayOrbit, optional
        Default :class:`RelayOrbit()` (the team's elements).
    rotation : {"spice", "sidereal"}
        Moon orientation model (see the module docstring).

    Returns
    -------
    (n_t, 3) float [m]

    Raises
    ------
    InputError
        For unreadable times, an unknown rotation, or (``"spice"``) times
        outside the orientation kernel's coverage.
    """
    et, orbit = _checked_inputs(times, orbit, rotation)
    return _position_me_et(et, orbit, rotation, check=False)


def relay_elevation_deg(
    times: ArrayLike,
    site: Site = DEFAULT_SITE,
    orbit: RelayOrbit | None = None,
    rotation: Rotation = "spice",
) -> NDArray[np.float64]:
    """Elevation of the relay above the site's local horizontal plane.

    Parameters
    ----------
    times : (n_t,) datetime64 or ISO strings
        UTC.
    site : Site
        Observer; default the LuSEE-Night site.
    orbit : RelayOrbit, optional
        Default :class:`RelayOrbit()` (the team's elements).
    rotation : {"spice", "sidereal"}
        Moon orientation model (see the module docstring).

    Returns
    -------
    (n_t,) float [deg]
        In [-90, 90]; geometric, relative to the site's Up (radial) axis.

    Raises
    ------
    InputError
        As :func:`relay_position_me_m`.
    """
    et, orbit = _checked_inputs(times, orbit, rotation)
    return _elevation_et(et, site, orbit, rotation, check=False)


def _empty_passes() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "start_utc": pd.Series([], dtype="datetime64[ns]"),
            "end_utc": pd.Series([], dtype="datetime64[ns]"),
            "duration_h": pd.Series([], dtype=float),
            "max_elevation_deg": pd.Series([], dtype=float),
        }
    )


def relay_passes(
    start: Any,
    stop: Any,
    site: Site = DEFAULT_SITE,
    orbit: RelayOrbit | None = None,
    mask_deg: float = 10.0,
    step: Any = "1min",
    rotation: Rotation = "spice",
) -> pd.DataFrame:
    """Relay passes over the site: intervals with elevation above a mask.

    The elevation is sampled on a regular grid of ``step``; each sign change
    of ``elevation - mask_deg`` is refined by vectorised bisection to better
    than 1 s. Passes already in progress at ``start`` or still in progress at
    ``stop`` are clipped to the window. A pass shorter than ``step`` that
    falls between two samples can be missed (relay passes last hours; the
    default 1 min step is ample).

    Parameters
    ----------
    start, stop : str (ISO 8601), numpy.datetime64 or datetime.datetime
        UTC window.
    site : Site
        Observer; default the LuSEE-Night site.
    orbit : RelayOrbit, optional
        Default :class:`RelayOrbit()`.
    mask_deg : float [deg]
        Elevation mask; a pass is where the elevation exceeds it.
    step : str or timedelta
        Sampling step (see :func:`lusee_geom.sun.parse_step`); default 1 min.
    rotation : {"spice", "sidereal"}
        Moon orientation model.

    Returns
    -------
    pandas.DataFrame
        One row per pass, in time order, columns ``start_utc``, ``end_utc``
        (datetime64[ns], UTC, rounded to the nearest ms), ``duration_h``
        [h] and ``max_elevation_deg`` [deg] (the highest sampled elevation
        in the pass, good to a few thousandths of a degree at 1 min steps).

    Raises
    ------
    InputError
        For a bad window, step or mask, an unknown rotation, or times
        outside the kernels' coverage.
    """
    _check_rotation(rotation)
    orbit = RelayOrbit() if orbit is None else orbit
    if not (isinstance(mask_deg, int | float) and -90.0 <= mask_deg < 90.0):
        raise InputError(f"elevation mask must be in [-90, 90) deg, got {mask_deg!r}",
                         field="mask_deg")  # fmt: skip
    parse_step(step)
    grid = time_grid(start, stop, step)
    t_stop = utc_scalar(stop, "stop")
    if grid[-1] < t_stop:
        grid = np.append(grid, t_stop)
    if rotation == "spice":
        kernels.check_window(grid[[0, -1]], field="start")
    et = kernels.et_from_utc(grid)
    elev = _elevation_et(et, site, orbit, rotation, check=False)
    above = elev > mask_deg
    if not above.any():
        return _empty_passes()

    # Crossings between samples i and i+1.
    change = np.flatnonzero(above[1:] != above[:-1])
    lo, hi = et[change].copy(), et[change + 1].copy()
    rising = ~above[change]  # below at lo, above at hi
    while lo.size and np.max(hi - lo) > _REFINE_TOL_S:
        mid = 0.5 * (lo + hi)
        up = _elevation_et(mid, site, orbit, rotation, check=False) > mask_deg
        # For a rising crossing, "above at mid" moves hi; for a setting one it moves lo.
        move_hi = up == rising
        hi = np.where(move_hi, mid, hi)
        lo = np.where(move_hi, lo, mid)
    cross_et = 0.5 * (lo + hi)

    starts_et = list(cross_et[rising])
    ends_et = list(cross_et[~rising])
    if above[0]:
        starts_et.insert(0, et[0])
    if above[-1]:
        ends_et.append(et[-1])
    starts_et_a, ends_et_a = np.asarray(starts_et), np.asarray(ends_et)

    # Maximum sampled elevation inside each pass.
    idx_start = np.searchsorted(et, starts_et_a, side="left")
    idx_end = np.searchsorted(et, ends_et_a, side="right")
    max_el = np.array(
        [elev[i:j].max() if j > i else mask_deg for i, j in zip(idx_start, idx_end, strict=True)]
    )

    def to_utc(x: NDArray[np.float64]) -> NDArray[np.datetime64]:
        return kernels.utc_from_et(x).astype("datetime64[ns]").astype("datetime64[ms]")

    s_utc = to_utc(starts_et_a).astype("datetime64[ns]")
    e_utc = to_utc(ends_et_a).astype("datetime64[ns]")
    if above[0]:
        s_utc[0] = grid[0]
    if above[-1]:
        e_utc[-1] = grid[-1]
    dur_h = (e_utc - s_utc).astype("timedelta64[ns]").astype(np.int64) / 3.6e12
    return pd.DataFrame(
        {
            "start_utc": s_utc,
            "end_utc": e_utc,
            "duration_h": dur_h,
            "max_elevation_deg": max_el,
        }
    )


def _pass_arrays(
    passes: pd.DataFrame, source: str | None = None
) -> tuple[NDArray[np.datetime64], NDArray[np.datetime64]]:
    """Validated (start, end) arrays of a pass table; rows are 1-based in messages."""
    for col in ("start_utc", "end_utc"):
        if col not in passes.columns:
            header = ", ".join(map(str, passes.columns)) or "nothing"
            raise InputError(
                f"missing column; the header has {header}, expected columns start_utc,end_utc",
                source=source,
                field=col,
            )
    out = []
    for col in ("start_utc", "end_utc"):
        values = passes[col].to_numpy()
        parsed = np.empty(len(values), dtype="datetime64[ns]")
        for i, v in enumerate(values):
            try:
                t = as_utc(v, col, source)
            except InputError as exc:
                raise InputError(
                    f"row {i + 1}: {v!r} is not a readable UTC time (ISO 8601)",
                    source=source,
                    field=col,
                ) from exc
            if t.size != 1 or np.isnat(t.ravel()[0]):
                raise InputError(
                    f"row {i + 1}: {v!r} is not a readable UTC time (ISO 8601)",
                    source=source,
                    field=col,
                )
            parsed[i] = t.ravel()[0]
        out.append(parsed)
    starts, ends = out
    bad = np.flatnonzero(ends < starts)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"row {i + 1}: pass ends ({np.datetime_as_string(ends[i])}) before it starts "
            f"({np.datetime_as_string(starts[i])})",
            source=source,
            field="end_utc",
        )
    if starts.size > 1:
        bad = np.flatnonzero(starts[1:] < starts[:-1])
        if bad.size:
            i = int(bad[0]) + 1
            raise InputError(
                f"row {i + 1}: passes are not sorted by start time "
                f"({np.datetime_as_string(starts[i])} is before the previous row's "
                f"{np.datetime_as_string(starts[i - 1])})",
                source=source,
                field="start_utc",
            )
        bad = np.flatnonzero(starts[1:] < ends[:-1])
        if bad.size:
            i = int(bad[0]) + 1
            raise InputError(
                f"row {i + 1}: pass overlaps the previous one (starts "
                f"{np.datetime_as_string(starts[i])}, previous ends "
                f"{np.datetime_as_string(ends[i - 1])})",
                source=source,
                field="start_utc",
            )
    return starts, ends


def read_pass_file(path: str | PathLike[str]) -> pd.DataFrame:
    """Read a relay pass schedule (CSV with columns ``start_utc,end_utc``).

    Blank lines and lines starting with ``#`` are skipped; other columns are
    ignored. Times are ISO 8601, UTC (an explicit offset is converted).

    Parameters
    ----------
    path : path
        CSV file.

    Returns
    -------
    pandas.DataFrame
        Columns ``start_utc``, ``end_utc`` (datetime64[ns], UTC) and
        ``duration_h`` [h], one row per pass, in file order.

    Raises
    ------
    InputError
        Naming the file, the column and the (1-based) data row: missing or
        unreadable file, missing column, an unreadable time, a pass ending
        before it starts, passes not sorted by start, or overlapping passes.
        A pass may end exactly when the next starts (intervals are
        half-open).
    """
    from lusee_geom.fileio import read_text_csv

    src = str(path)
    frame = read_text_csv(path, "relay pass")
    for col in ("start_utc", "end_utc"):
        if col in frame.columns:
            frame[col] = frame[col].str.strip()
    starts, ends = _pass_arrays(frame, src)
    dur_h = (ends - starts).astype("timedelta64[ns]").astype(np.int64) / 3.6e12
    return pd.DataFrame({"start_utc": starts, "end_utc": ends, "duration_h": dur_h})


def in_pass(times: ArrayLike, passes: pd.DataFrame) -> NDArray[np.bool_]:
    """Whether each time lies inside a relay pass.

    A time ``t`` is in a pass when ``start <= t < end`` for some pass
    (half-open intervals, compared exactly at nanosecond resolution).

    Parameters
    ----------
    times : (n_t,) datetime64 or ISO strings
        UTC.
    passes : pandas.DataFrame
        Columns ``start_utc``, ``end_utc`` (as from :func:`relay_passes` or
        :func:`read_pass_file`), sorted and not overlapping.

    Returns
    -------
    (n_t,) bool

    Raises
    ------
    InputError
        For unreadable times or an invalid pass table (as
        :func:`read_pass_file`).
    """
    t = utc_vector(times)
    starts, ends = _pass_arrays(passes)
    if starts.size == 0:
        return np.zeros(t.shape, dtype=bool)
    k = np.searchsorted(starts, t, side="right") - 1
    ok = k >= 0
    result = np.zeros(t.shape, dtype=bool)
    result[ok] = t[ok] < ends[k[ok]]
    return result


def pass_fraction(step_start: ArrayLike, step: Any, passes: pd.DataFrame) -> NDArray[np.float64]:
    """Fraction of each step ``[t, t + step)`` spent inside a relay pass.

    Exact at nanosecond resolution: the covered time is a difference of the
    cumulative pass time, so a pass file's edges are honoured to the
    nanosecond whatever the step.

    Parameters
    ----------
    step_start : (n_t,) datetime64 or ISO strings
        UTC start of each step.
    step : str or timedelta
        Step length (see :func:`lusee_geom.sun.parse_step`).
    passes : pandas.DataFrame
        Columns ``start_utc``, ``end_utc``, sorted and not overlapping.

    Returns
    -------
    (n_t,) float [-]
        In [0, 1].
    """
    from lusee_geom.sun import parse_step

    t = utc_vector(step_start).astype("datetime64[ns]").astype(np.int64)
    dt = int(parse_step(step))
    starts, ends = _pass_arrays(passes)
    if starts.size == 0:
        return np.zeros(t.shape)
    s = starts.astype("datetime64[ns]").astype(np.int64)
    d = ends.astype("datetime64[ns]").astype(np.int64) - s
    before = np.concatenate([[0], np.cumsum(d)])  # pass time before pass k

    def covered(x: NDArray[np.int64]) -> NDArray[np.int64]:
        k = np.searchsorted(s, x, side="right") - 1
        inside = np.where(k >= 0, np.minimum(x - s[np.maximum(k, 0)], d[np.maximum(k, 0)]), 0)
        return np.where(k >= 0, before[np.maximum(k, 0)] + inside, 0)

    return (covered(t + dt) - covered(t)) / dt
