"""Design margins: what a power engineer reads first.

* :func:`battery_margins`: the energy the night needs against what the battery
  can give above the SOC floor, the shortfall, the nameplate that would carry
  continuous night science, unserved and spilled energy, hours at full charge.
* :func:`daylight_margins`: PV power 1, 6 and 24 h after sunrise and before
  sunset, and the first hour after sunrise at which the PV covers the day load.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["DAYLIGHT_MARK_H", "battery_margins", "daylight_margins"]

#: Hours after sunrise (and before sunset) at which dawn (dusk) power is reported [h].
DAYLIGHT_MARK_H: tuple[float, ...] = (1.0, 6.0, 24.0)


def battery_margins(run, battery) -> dict[str, Any]:
    """Battery margins of the constant-load analysis.

    Parameters
    ----------
    run : lusee_sim.constant_loads.ConstantLoadRun
        Its summary (``night_energy_needed_Wh``, ``usable_energy_Wh``,
        ``min_soc``) and series (``soc``, ``spilled_Wh``, ``unserved_Wh``).
    battery : lusee_sim.battery.BatteryParameters

    Returns
    -------
    dict
        ``night_energy_needed_Wh`` (drawn from the store over the night for
        continuous science), ``usable_energy_Wh`` (between ``soc_max`` and the
        floor), ``shortfall_Wh`` (needed - usable, 0 when it fits),
        ``nameplate_for_continuous_science_Wh`` (the capacity whose usable share
        holds the night), ``unserved_Wh`` and ``spilled_Wh`` over the window,
        ``full_charge_h`` (hours at ``soc_max``) [Wh, h].
    """
    s = run.summary
    needed = float(s["night_energy_needed_Wh"])
    usable = float(s["usable_energy_Wh"])
    share = battery.soc_max - float(s["min_soc"])
    series = run.series
    dt = _step_h(series["time_utc"].to_numpy())
    return {
        "night_energy_needed_Wh": needed,
        "usable_energy_Wh": usable,
        "shortfall_Wh": max(0.0, needed - usable),
        "nameplate_for_continuous_science_Wh": needed / share if share > 0 else float("inf"),
        "unserved_Wh": float(series["unserved_Wh"].sum()),
        "spilled_Wh": float(series["spilled_Wh"].sum()),
        "full_charge_h": float((series["soc"].to_numpy() >= battery.soc_max - 1e-9).sum() * dt),
    }


def daylight_margins(
    power, sunrise_utc, sunset_utc, day_load_W: float, marks_h=DAYLIGHT_MARK_H
) -> dict[str, Any]:
    """Dawn and dusk PV power and the first hour the PV covers the day load.

    Parameters
    ----------
    power : lusee_sim.power.PowerResult
        Time-indexed (``total_power_W`` (n_t,) [W]).
    sunrise_utc, sunset_utc : datetime64
        The lunar day.
    day_load_W : float [W]
        The day load at the bus (margin included).
    marks_h : sequence of float [h]

    Returns
    -------
    dict
        ``dawn_power_W`` and ``dusk_power_W`` (mark in hours -> total PV power at
        the step nearest ``sunrise + h`` / ``sunset - h``), ``first_covering_h``
        (hours after sunrise of the first step with PV >= the day load, None if
        never), ``day_load_W``.
    """
    t = np.asarray(power.index).astype("datetime64[ns]")
    p = np.asarray(power.total_power_W, dtype=float)
    rise = np.datetime64(sunrise_utc, "ns")
    sset = np.datetime64(sunset_utc, "ns")

    def at(when: np.datetime64) -> float | None:
        if when < t[0] or when > t[-1]:
            return None
        return float(p[int(np.argmin(np.abs(t - when)))])

    hour = np.timedelta64(3_600_000_000_000, "ns")
    dawn = {f"{h:g}": at(rise + h * hour) for h in marks_h}
    dusk = {f"{h:g}": at(sset - h * hour) for h in marks_h}
    after = (t >= rise) & (t <= sset) & (p >= day_load_W)
    first = None
    if after.any():
        first = float((t[np.argmax(after)] - rise) / hour)
    return {
        "day_load_W": float(day_load_W),
        "dawn_power_W": dawn,
        "dusk_power_W": dusk,
        "first_covering_h": first,
    }


def _step_h(t: np.ndarray) -> float:
    t = np.asarray(t).astype("datetime64[ns]")
    if t.size < 2:
        return 1.0
    return float(np.median(np.diff(t.astype(np.int64)))) / 3.6e12
