"""Lunar surface and PV temperature over the lunar cycle.

The paper takes the PV temperature from the lunar surface temperature curve
measured by LRO Diviner near the site's latitude. This module provides

* an analytic stand-in for that curve (Hurley et al. 2015 [1]_ by day, a
  power-law night cooling fit), :func:`lunar_surface_temperature_K`, and the
  same driven by the ephemeris at a site, :func:`surface_temperature_K`;
* a user table that replaces it, :class:`TemperatureTable` (a time series or
  a curve against local lunar hour);
* :func:`pv_temperature_K`, the model chain's entry point (PV temperature =
  surface temperature, as in the paper);
* an optional steady-state panel energy balance,
  :func:`panel_energy_balance_temperature_K`.

Analytic surface temperature
----------------------------
With ``h`` the local solar hour angle (0 at local noon, +90 deg at local
18:00, 15 deg per lunar hour) and ``lat`` the latitude:

* day (``|h| < 90 deg``): ``T = 262 sqrt(cos h cos lat) + 130 K`` [1]_;
* night: ``T = 121.9 (1 + t)**-0.113 K``, ``t = (h - 90 deg) / 15 deg`` in
  lunar hours (1/24 of the synodic month, 29.530589 d, so one lunar hour is
  29.53 h) after local 18:00; it runs from 121.9 K at dusk (t = 0) to
  91.2 K at dawn (t = 12, h = 270 = -90 deg).

At this site (lat -23.815 deg) this gives 380.6 K at noon, 112.7 K one lunar
hour (29.5 h) after sunset and 91.2 K just before dawn, against Diviner's
about 382, 113 and 91 K. The two formulas do not meet at the terminator: the
day one gives 130 K at ``h = +-90 deg``, the night one 121.9 K at dusk (an
8.1 K step) and 91.2 K at dawn (a 38.8 K step). Hurley et al. note their fit
is least accurate at the terminator. Here the *day* curve's offset is blended
linearly in hour angle over ``blend_deg`` (default 3.75 deg = 0.25 lunar hour
= 7.4 h) next to each terminator, from the night value at the terminator to
130 K, so that the temperature is continuous over the whole cycle, the night
curve (the better fit, about 1 K against Diviner) is untouched and noon is
unchanged. The blend changes the day curve only while the sun is within a few
degrees of the horizon, when the PV output is small anyway; ``blend_deg=0``
gives the raw piecewise formulas with both steps.

The formula depends on the hour angle and latitude only: the subsolar
latitude (within +-1.54 deg of the lunar equator) is neglected, as in [1]_,
so the model's terminator sits at ``h = +-90 deg``, which can differ from the
ephemeris sunrise and sunset (and any horizon profile) by about an hour.

References
----------
.. [1] Hurley, D. M., Sarantos, M., Grava, C., et al. (2015), "An analytic
   function of lunar surface temperature for exospheric modeling", Icarus
   255, 159-163. https://doi.org/10.1016/j.icarus.2014.08.043
.. [2] Williams, J.-P., Paige, D. A., Greenhagen, B. T., Sefton-Nash, E.
   (2017), "The global surface temperatures of the Moon as measured by the
   Diviner Lunar Radiometer Experiment", Icarus 283, 300-325.
   https://doi.org/10.1016/j.icarus.2016.08.012
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError
from lusee_geom.sun import DEFAULT_SITE, Site, SunPosition, sun_position
from lusee_geom.times import utc_vector

__all__ = [
    "DAY_AMPLITUDE_K",
    "DAY_OFFSET_K",
    "DEFAULT_BLEND_DEG",
    "LUNAR_HOUR_H",
    "NIGHT_EXPONENT",
    "NIGHT_T0_K",
    "STEFAN_BOLTZMANN_W_M2_K4",
    "SYNODIC_MONTH_D",
    "TEMPERATURE_CEILING_C",
    "TEMPERATURE_FLOOR_C",
    "TemperatureTable",
    "hour_angle_deg_from_local_hour",
    "local_hour_from_hour_angle_deg",
    "lunar_surface_temperature_K",
    "panel_energy_balance_temperature_K",
    "pv_temperature_K",
    "solar_hour_angle_deg",
    "surface_temperature_K",
]

#: Mean synodic month [d] (new moon to new moon; one lunar solar day).
SYNODIC_MONTH_D: float = 29.530589

#: One lunar hour, 1/24 of the synodic month, in Earth hours [h].
LUNAR_HOUR_H: float = SYNODIC_MONTH_D * 24.0 / 24.0

#: Day formula ``T = A sqrt(cos h cos lat) + B`` [1]_: amplitude A [K].
DAY_AMPLITUDE_K: float = 262.0

#: Day formula offset B [K] (the day curve's value at the terminator).
DAY_OFFSET_K: float = 130.0

#: Night fit ``T = T0 (1 + t)**-p``: T0 [K] at local 18:00.
NIGHT_T0_K: float = 121.9

#: Night fit exponent p.
NIGHT_EXPONENT: float = 0.113

#: Default width of the terminator blend on the day side [deg of hour angle]
#: (0.25 lunar hour, about 7.4 h).
DEFAULT_BLEND_DEG: float = 3.75

#: Lowest temperature a table may hold [C] (absolute zero).
TEMPERATURE_FLOOR_C: float = -273.15

#: Highest temperature a table may hold [C] (the lunar surface peaks near 120 C).
TEMPERATURE_CEILING_C: float = 200.0

#: Stefan-Boltzmann constant [W m-2 K-4] (CODATA 2018, exact).
STEFAN_BOLTZMANN_W_M2_K4: float = 5.670374419e-8

_DEG_PER_LUNAR_HOUR: float = 15.0
_NIGHT_LUNAR_H: float = 12.0  # h from +90 to +270 deg


# ---------------------------------------------------------------------------
# Hour angle and local time
# ---------------------------------------------------------------------------


def _wrap180(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap angles [deg] into [-180, 180)."""
    return np.mod(x + 180.0, 360.0) - 180.0


def local_hour_from_hour_angle_deg(hour_angle_deg: ArrayLike) -> NDArray[np.float64]:
    """Local lunar solar time [lunar h, 0-24, 12 = noon] from the hour angle [deg].

    ``local_hour = (12 + h / 15) mod 24``: 6 at ``h = -90`` (dawn terminator),
    18 at ``h = +90`` (dusk terminator).
    """
    h = np.asarray(hour_angle_deg, dtype=float)
    return np.mod(12.0 + h / _DEG_PER_LUNAR_HOUR, 24.0)


def hour_angle_deg_from_local_hour(local_hour: ArrayLike) -> NDArray[np.float64]:
    """Local solar hour angle [deg, in [-180, 180)] from local lunar time [lunar h]."""
    lh = np.asarray(local_hour, dtype=float)
    return _wrap180((lh - 12.0) * _DEG_PER_LUNAR_HOUR)


def _sun(times: ArrayLike | SunPosition, site: Site) -> SunPosition:
    return times if isinstance(times, SunPosition) else sun_position(times, site)


def solar_hour_angle_deg(
    times: ArrayLike | SunPosition, site: Site = DEFAULT_SITE
) -> NDArray[np.float64]:
    """Local solar hour angle of the sun at a site [deg].

    The topocentric sun direction (site ENU) is rotated back into the
    Moon-fixed ``MOON_ME`` frame and its longitude ``lon_sun`` taken; the hour
    angle is ``h = lon_site - lon_sun`` wrapped to [-180, 180): 0 at local
    noon, positive in the afternoon (the subsolar point moves west), +-180 at
    local midnight. This is the hour angle in the Moon's equatorial frame;
    it is independent of the horizon profile.

    Parameters
    ----------
    times : (n_t,) datetime64 or ISO strings, or a SunPosition
        UTC times (a :class:`~lusee_geom.sun.SunPosition` is used as is and
        ``site`` is then taken from it).
    site : Site

    Returns
    -------
    (n_t,) float [deg]

    Notes
    -----
    The topocentric direction differs from the selenocentric one by the
    solar parallax (at most 2.4 arcsec), far below anything that matters
    here.
    """
    pos = _sun(times, site)
    s = pos.site if isinstance(times, SunPosition) else site
    me = pos.enu @ s.enu_axes_me()  # rows of enu_axes_me are E, N, U in MOON_ME
    lon_sun = np.rad2deg(np.arctan2(me[:, 1], me[:, 0]))
    return _wrap180(s.lon_deg - lon_sun)


# ---------------------------------------------------------------------------
# Analytic surface temperature
# ---------------------------------------------------------------------------


def _night_K(t_lunar_h: NDArray[np.float64]) -> NDArray[np.float64]:
    return NIGHT_T0_K * (1.0 + t_lunar_h) ** (-NIGHT_EXPONENT)


def lunar_surface_temperature_K(
    hour_angle_deg: ArrayLike,
    lat_deg: ArrayLike,
    *,
    blend_deg: float = DEFAULT_BLEND_DEG,
) -> NDArray[np.float64]:
    """Analytic lunar surface temperature [K] against hour angle and latitude.

    Day, ``|h| < 90 deg``: ``T = 262 sqrt(cos h cos lat) + B(h)`` with
    ``B = 130 K`` except within ``blend_deg`` of the terminator, where ``B``
    runs linearly in ``h`` to the night value at that terminator (121.9 K at
    dusk, 91.2 K at dawn), so ``T`` is continuous. Night: ``T = 121.9 (1 +
    t)**-0.113 K``, ``t = (h - 90) / 15`` lunar hours after local 18:00, in
    [0, 12). See the module notes and Hurley et al. (2015) [1]_.

    Parameters
    ----------
    hour_angle_deg : (n_t,) or (...) float [deg]
        Local solar hour angle, 0 at noon, positive after noon (any real
        value, taken modulo 360). Use :func:`hour_angle_deg_from_local_hour`
        for local time.
    lat_deg : float or (...) float [deg]
        Latitude in [-90, 90] (broadcast against ``hour_angle_deg``).
    blend_deg : float [deg]
        Width of the day-side terminator blend, in [0, 45]; 0 keeps the raw
        formulas (steps of 8.1 K at dusk and 38.8 K at dawn).

    Returns
    -------
    (...) float [K]
        Broadcast shape of the inputs.

    Raises
    ------
    InputError
        For non-finite inputs, a latitude outside [-90, 90] or a blend width
        outside [0, 45].
    """
    h = np.asarray(hour_angle_deg, dtype=float)
    lat = np.asarray(lat_deg, dtype=float)
    if not np.all(np.isfinite(h)):
        raise InputError("expected finite hour angles", field="hour_angle_deg")
    if not np.all(np.isfinite(lat)) or np.any(np.abs(lat) > 90.0):
        raise InputError("expected finite latitudes in [-90, 90]", field="lat_deg")
    blend = float(blend_deg)
    if not (np.isfinite(blend) and 0.0 <= blend <= 45.0):
        raise InputError(f"blend width {blend_deg!r} outside [0, 45] deg", field="blend_deg")
    h, lat = np.broadcast_arrays(_wrap180(h), lat)

    day = np.abs(h) < 90.0
    # Night: lunar hours since local 18:00 (h = +90), in [0, 12).
    t_night = np.mod(h - 90.0, 360.0) / _DEG_PER_LUNAR_HOUR
    night_T = _night_K(np.where(day, 0.0, t_night))

    cos_term = np.clip(np.cos(np.deg2rad(h)) * np.cos(np.deg2rad(lat)), 0.0, None)
    offset = np.full(h.shape, DAY_OFFSET_K)
    if blend > 0.0:
        # Night value at the nearer terminator: dusk (t = 0) after noon, dawn (t = 12) before.
        end_K = np.where(h >= 0.0, NIGHT_T0_K, float(_night_K(np.asarray(_NIGHT_LUNAR_H))))
        w = np.clip((90.0 - np.abs(h)) / blend, 0.0, 1.0)
        offset = end_K + (DAY_OFFSET_K - end_K) * w
    day_T = DAY_AMPLITUDE_K * np.sqrt(cos_term) + offset
    return np.where(day, day_T, night_T)


def surface_temperature_K(
    times: ArrayLike | SunPosition,
    site: Site = DEFAULT_SITE,
    *,
    blend_deg: float = DEFAULT_BLEND_DEG,
) -> NDArray[np.float64]:
    """Analytic lunar surface temperature at a site over time [K].

    :func:`lunar_surface_temperature_K` at the sun's hour angle from the
    ephemeris (:func:`solar_hour_angle_deg`) and the site's latitude.

    Parameters
    ----------
    times : (n_t,) datetime64 or ISO strings, or a SunPosition
        UTC times (a SunPosition is used as is, with its own site).
    site : Site
    blend_deg : float [deg]
        Terminator blend width (see :func:`lunar_surface_temperature_K`).

    Returns
    -------
    (n_t,) float [K]
    """
    s = times.site if isinstance(times, SunPosition) else site
    h = solar_hour_angle_deg(times, site)
    return lunar_surface_temperature_K(h, s.lat_deg, blend_deg=blend_deg)


# ---------------------------------------------------------------------------
# User table
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TemperatureTable:
    """A user temperature curve that replaces the analytic surface model.

    Two kinds:

    * ``"time"``: a time series, columns ``time_utc,temperature_C``,
      interpolated linearly in time. Times outside the table are an error
      (never extrapolated or clamped silently).
    * ``"local_hour"``: a curve against local lunar solar time, columns
      ``local_hour,temperature_C`` (0-24, 12 = noon, 18 = the dusk
      terminator), interpolated linearly and periodically (24 wraps to 0);
      the ephemeris sets the local hour at each time
      (:func:`solar_hour_angle_deg`). 0 and 24 may both appear only with the
      same temperature.

    Parameters
    ----------
    kind : {"time", "local_hour"}
    x : (k,) datetime64[ns] or float
        Times (``"time"``) or local hours (``"local_hour"``), strictly
        increasing.
    temperature_C : (k,) float [C]
        In [-273.15, 200].
    source : str, optional
        File name, for error messages.

    Raises
    ------
    InputError
        Naming the source and the column: fewer than 2 rows, non-finite or
        out-of-range values, times or hours not strictly increasing, a 0/24 h
        pair with different temperatures.
    """

    kind: Literal["time", "local_hour"]
    x: NDArray
    temperature_C: NDArray[np.float64]
    source: str | None = field(default=None)

    def __post_init__(self) -> None:
        src = self.source
        if self.kind not in ("time", "local_hour"):
            raise InputError(
                f"kind must be 'time' or 'local_hour', got {self.kind!r}", source=src, field="kind"
            )
        xname = "time_utc" if self.kind == "time" else "local_hour"
        temp = np.asarray(self.temperature_C, dtype=float).ravel()
        if self.kind == "time":
            x = utc_vector(np.ravel(self.x), xname, src)
        else:
            x = np.asarray(self.x, dtype=float).ravel()
        if x.shape != temp.shape:
            raise InputError(
                f"{x.size} {xname} values but {temp.size} temperatures",
                source=src,
                field="temperature_C",
            )
        if temp.size < 2:
            raise InputError(
                f"need at least 2 rows, got {temp.size}", source=src, field="temperature_C"
            )
        bad = ~np.isfinite(temp) | (temp < TEMPERATURE_FLOOR_C) | (temp > TEMPERATURE_CEILING_C)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"row {i + 1}: {temp[i]!r} outside "
                f"[{TEMPERATURE_FLOOR_C:g}, {TEMPERATURE_CEILING_C:g}] C",
                source=src,
                field="temperature_C",
            )
        if self.kind == "local_hour":
            bad = ~np.isfinite(x) | (x < 0.0) | (x > 24.0)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise InputError(
                    f"row {i + 1}: {x[i]!r} outside [0, 24] lunar hours", source=src, field=xname
                )
        step = np.diff(x)
        not_up = step <= (np.timedelta64(0, "ns") if self.kind == "time" else 0.0)
        if not_up.any():
            i = int(np.flatnonzero(not_up)[0])
            raise InputError(
                f"row {i + 2}: {x[i + 1]!s} does not follow row {i + 1} ({x[i]!s}); "
                "expected strictly increasing values",
                source=src,
                field=xname,
            )
        if self.kind == "local_hour" and x[0] == 0.0 and x[-1] == 24.0:
            if temp[0] != temp[-1]:
                raise InputError(
                    f"row {x.size}: 24 h is 0 h; temperatures differ "
                    f"({temp[0]!r} C and {temp[-1]!r} C)",
                    source=src,
                    field="temperature_C",
                )
            x, temp = x[:-1], temp[:-1]
            if x.size < 2:
                raise InputError(
                    "need at least 2 distinct local hours", source=src, field="local_hour"
                )
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "temperature_C", temp)

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str]) -> TemperatureTable:
        """Read a table with columns ``time_utc,temperature_C`` or ``local_hour,temperature_C``.

        Other columns are ignored; blank lines and ``#`` comment lines are
        skipped. A file with both ``time_utc`` and ``local_hour`` is refused
        (ambiguous).

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        TemperatureTable

        Raises
        ------
        InputError
            Naming the file and the column (and the row where there is
            one): unreadable file, missing columns, values that are not
            numbers or times, out-of-range temperatures, non-monotonic times
            or hours, fewer than 2 rows.
        """
        import pandas as pd

        from lusee_geom.fileio import read_csv_columns

        src = str(Path(path))
        try:
            frame = pd.read_csv(
                path, comment="#", skip_blank_lines=True, dtype=str, keep_default_na=False
            )
        except FileNotFoundError:
            raise InputError("cannot read the temperature file: not found", source=src) from None
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
            raise InputError(f"cannot read temperature CSV: {e}", source=src) from None
        cols = [str(c).strip() for c in frame.columns]
        frame.columns = cols
        has_time, has_hour = "time_utc" in cols, "local_hour" in cols
        if has_time and has_hour:
            raise InputError(
                "has both time_utc and local_hour columns; keep one",
                source=src,
                field="local_hour",
            )
        if not (has_time or has_hour):
            raise InputError(
                f"missing column; the header has {', '.join(cols) or 'nothing'}, expected "
                "time_utc,temperature_C or local_hour,temperature_C",
                source=src,
                field="time_utc/local_hour",
            )
        limits = (TEMPERATURE_FLOOR_C, TEMPERATURE_CEILING_C)
        if has_hour:
            v = read_csv_columns(
                path, {"local_hour": (0.0, 24.0), "temperature_C": limits}, what="temperature"
            )
            return cls("local_hour", v["local_hour"], v["temperature_C"], source=src)
        v = read_csv_columns(path, {"temperature_C": limits}, what="temperature")
        times = utc_vector(np.ravel(frame["time_utc"].to_numpy()), "time_utc", src)
        return cls("time", times, v["temperature_C"], source=src)

    def to_frame(self):  # -> pandas.DataFrame
        """The table as a DataFrame with the CSV column names."""
        import pandas as pd

        xname = "time_utc" if self.kind == "time" else "local_hour"
        return pd.DataFrame({xname: self.x, "temperature_C": self.temperature_C})

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the table as CSV (atomically); :meth:`from_csv` reads it back."""
        from lusee_geom.fileio import write_table

        frame = self.to_frame()
        if self.kind == "time":
            frame["time_utc"] = np.datetime_as_string(self.x, unit="ns")
        return write_table(frame, path, field="path")

    def at_local_hour(self, local_hour: ArrayLike) -> NDArray[np.float64]:
        """Temperature [C] at local lunar hours (``"local_hour"`` tables only).

        Parameters
        ----------
        local_hour : (...) float [lunar h]
            Any real value (taken modulo 24).

        Returns
        -------
        (...) float [C]
            Periodic linear interpolation.
        """
        if self.kind != "local_hour":
            raise InputError(
                "this table is a time series; use temperature_C_at(times)",
                source=self.source,
                field="local_hour",
            )
        lh = np.mod(np.asarray(local_hour, dtype=float), 24.0)
        return np.interp(lh, self.x, self.temperature_C, period=24.0)

    def temperature_C_at(
        self, times: ArrayLike | SunPosition, site: Site = DEFAULT_SITE
    ) -> NDArray[np.float64]:
        """Temperature [C] at UTC times.

        Parameters
        ----------
        times : (n_t,) datetime64 or ISO strings, or a SunPosition
        site : Site
            Sets the local hour for ``"local_hour"`` tables.

        Returns
        -------
        (n_t,) float [C]

        Raises
        ------
        InputError
            For a time-series table that does not cover all the times
            (field ``time_utc``).
        """
        if self.kind == "local_hour":
            h = solar_hour_angle_deg(times, site)
            return self.at_local_hour(local_hour_from_hour_angle_deg(h))
        t = (
            times.time_utc
            if isinstance(times, SunPosition)
            else utc_vector(np.ravel(np.atleast_1d(np.asarray(times))), "time_utc", None)
        )
        lo, hi = self.x[0], self.x[-1]
        outside = (t < lo) | (t > hi)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise InputError(
                f"time {t[i]!s} outside the table's span {lo!s} to {hi!s}",
                source=self.source,
                field="time_utc",
            )
        ref = self.x[0]
        xs = (self.x - ref) / np.timedelta64(1, "s")
        ts = (t - ref) / np.timedelta64(1, "s")
        return np.interp(ts, xs, self.temperature_C)

    def temperature_K(
        self, times: ArrayLike | SunPosition, site: Site = DEFAULT_SITE
    ) -> NDArray[np.float64]:
        """Temperature [K] at UTC times (:meth:`temperature_C_at` + 273.15)."""
        return self.temperature_C_at(times, site) + 273.15


# ---------------------------------------------------------------------------
# PV temperature
# ---------------------------------------------------------------------------


def pv_temperature_K(
    times: ArrayLike | SunPosition,
    site: Site = DEFAULT_SITE,
    *,
    table: TemperatureTable | None = None,
    blend_deg: float = DEFAULT_BLEND_DEG,
) -> NDArray[np.float64]:
    """PV temperature over time [K]: the lunar surface temperature (the paper's choice).

    Parameters
    ----------
    times : (n_t,) datetime64 or ISO strings, or a SunPosition
    site : Site
    table : TemperatureTable, optional
        A user curve; without one the analytic model
        (:func:`surface_temperature_K`) is used.
    blend_deg : float [deg]
        Terminator blend of the analytic model.

    Returns
    -------
    (n_t,) float [K]
        Same for every cell. For a per-cell estimate from the cell's own
        irradiance see :func:`panel_energy_balance_temperature_K`.
    """
    if table is not None:
        return table.temperature_K(times, site)
    return surface_temperature_K(times, site, blend_deg=blend_deg)


def panel_energy_balance_temperature_K(
    irradiance_W_m2: ArrayLike,
    absorptance: float = 0.9,
    emittance_front: float = 0.85,
    emittance_back: float = 0.85,
    view_factor_sky: float = 0.5,
    surface_temperature_K: ArrayLike = 0.0,
    efficiency: ArrayLike = 0.0,
) -> NDArray[np.float64]:
    """Steady-state temperature of a thin panel from a radiative balance [K].

    Per unit panel area, with ``E`` the plane-of-array irradiance, ``eta``
    the electrical efficiency, ``eps = emittance_front + emittance_back``,
    ``F`` the view factor to the sky (at 0 K) and ``1 - F`` to the regolith
    (a black body at ``T_s``):

    ``(absorptance - eta) E + eps (1 - F) sigma T_s**4 = eps sigma T**4``,

    so ``T = [((absorptance - eta) E / sigma + eps (1 - F) T_s**4) / eps]**(1/4)``
    (closed form, vectorised). The panel is isothermal through its thickness;
    conduction to the enclosure, the lander's own infrared and reflected
    sunlight are neglected. For a free-standing flat plate at any tilt the
    front sees the sky over ``(1 + cos beta) / 2`` and the back over
    ``(1 - cos beta) / 2``, so with equal emittances ``F = 0.5`` (the
    default) is exact; panels mounted on the enclosure see it instead of the
    regolith and are not modelled by this.

    Parameters
    ----------
    irradiance_W_m2 : (n_t, n_cells) or (...) float [W m-2]
        Absorbed-side irradiance (>= 0).
    absorptance : float
        Solar absorptance of the front, in [0, 1].
    emittance_front, emittance_back : float
        Hemispherical infrared emittances, in [0, 1], not both 0.
    view_factor_sky : float
        Emittance-weighted view factor of the panel to the sky, in [0, 1].
    surface_temperature_K : (n_t,) or (...) float [K]
        Regolith temperature; an (n_t,) vector is broadcast over cells.
    efficiency : float or (...) float
        Electrical efficiency at the operating point (0 for open circuit),
        in [0, absorptance].

    Returns
    -------
    (...) float [K]
        Broadcast shape of ``irradiance_W_m2`` and the other inputs.

    Raises
    ------
    InputError
        For values out of range.
    """
    e = np.asarray(irradiance_W_m2, dtype=float)
    ts = np.asarray(surface_temperature_K, dtype=float)
    eta = np.asarray(efficiency, dtype=float)
    a, ef, eb, fs = (
        float(v) for v in (absorptance, emittance_front, emittance_back, view_factor_sky)
    )
    for name, v in (
        ("absorptance", a),
        ("emittance_front", ef),
        ("emittance_back", eb),
        ("view_factor_sky", fs),
    ):
        if not (np.isfinite(v) and 0.0 <= v <= 1.0):
            raise InputError(f"{v!r} outside [0, 1]", field=name)
    eps = ef + eb
    if eps <= 0.0:
        raise InputError("the emittances must not both be 0", field="emittance_front")
    if not np.all(np.isfinite(e)) or np.any(e < 0.0):
        raise InputError("expected finite irradiance >= 0 W m-2", field="irradiance_W_m2")
    if not np.all(np.isfinite(ts)) or np.any(ts < 0.0):
        raise InputError("expected finite temperatures >= 0 K", field="surface_temperature_K")
    if not np.all(np.isfinite(eta)) or np.any((eta < 0.0) | (eta > a)):
        raise InputError(f"expected efficiencies in [0, absorptance={a:g}]", field="efficiency")
    if ts.ndim == 1 and e.ndim == 2 and ts.shape[0] == e.shape[0]:
        ts = ts[:, None]  # one regolith temperature per time, broadcast over cells
    t4 = ((a - eta) * e / STEFAN_BOLTZMANN_W_M2_K4 + eps * (1.0 - fs) * ts**4) / eps
    return np.asarray(t4**0.25, dtype=float)
