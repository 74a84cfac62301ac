"""The paper's constant-load power balance as a whole run on a scenario.

Night loads and day loads are constant (:func:`sim.loads.constant_loads`,
10 % margin included); the night length comes from the ephemeris (the first
complete night in the scenario's window) unless given (the paper's 328 h, say);
the PV power comes from the power model (:func:`sim.power.run_power`). The run
answers the paper's questions (battery draw, whether continuous night science
is possible, runtime to a minimum SOC, the runtime curve, daytime recharge
hours) and integrates the SOC over the window with the constant loads: the
sun up (disk fraction above 0) means day loads, otherwise night loads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from lusee_geom.errors import InputError

__all__ = ["ConstantLoadRun", "run_constant_loads"]


@dataclass(frozen=True)
class ConstantLoadRun:
    """Result of :func:`run_constant_loads`.

    Attributes
    ----------
    series : pandas.DataFrame
        One row per step: ``time_utc``, ``pv_power_W``, ``load_W``,
        ``net_power_W``, ``soc``, ``bus_voltage_V``, ``spilled_Wh``,
        ``unserved_Wh``.
    summary : dict
        The analysis (``night_length_h``, ``night_load_W``, ``battery_draw_W``,
        ``usable_energy_Wh``, ``runtime_h_to_min_soc``,
        ``continuous_night_feasible``, ``recharge_h``, ...), JSON-ready.
    runtime_curve : pandas.DataFrame
        ``min_soc``, ``runtime_h``, ``bus_voltage_V``, ``ocv_V``.
    """

    series: pd.DataFrame
    summary: dict[str, Any]
    runtime_curve: pd.DataFrame


def run_constant_loads(
    scenario, *, min_soc: float = 0.30, night_hours: float | None = None, table=None
) -> ConstantLoadRun:
    """Run the constant-load analysis on a scenario.

    Parameters
    ----------
    scenario : lusee_geom.scenario.Scenario
    min_soc : float
        SOC floor for the runtime [-] (0.3 is the ConOps floor, 0.08 the
        paper's 24 V limit).
    night_hours : float, optional [h]
        Night length; default: the first complete night of the window from
        the ephemeris.
    table : lusee_geom.tables.ShadingTable, optional
        A shading table (default: computed or cached for the scenario).

    Raises
    ------
    InputError
        No complete night in the window and no ``night_hours``; bad ``min_soc``.
    """
    from lusee_geom import pipeline
    from lusee_geom.sun import lunar_days, lunar_nights
    from sim.battery import BatteryParameters, constant_load_analysis, integrate_soc
    from sim.loads import constant_loads
    from sim.power import PVConfig, run_power

    site = scenario.site()
    start, stop = scenario["time.start"], scenario["time.stop"]
    source = "ephemeris"
    if night_hours is None:
        nights = lunar_nights(start, stop, site)
        if nights.empty:
            raise InputError(
                f"no complete lunar night between {start} and {stop}: widen the window "
                "or give the night length",
                field="night_hours",
            )
        night_hours = float(nights["night_h"].iloc[0])
    else:
        source = "given"
    if table is None:
        table, _ = pipeline.shading_table(scenario, progress=False)
    power = run_power(table, scenario.layout(), PVConfig.from_scenario(scenario), site=site)
    loads = constant_loads(scenario["loads.margin"], scenario["loads.component_power_W"])
    params = BatteryParameters.from_scenario(scenario)
    day = table.disk_fraction > 0
    load = np.where(day, loads["day_load_W"], loads["night_load_W"])
    pv = power.total_power_W
    battery = integrate_soc(pv - load, power.step_h, params)
    # PV over the first complete lunar day of the window, for the recharge time
    days = lunar_days(start, stop, site)
    pv_day = None
    if not days.empty:
        rise = np.datetime64(days["sunrise_utc"].iloc[0], "ns")
        sunset = np.datetime64(days["sunset_utc"].iloc[0], "ns")
        pv_day = pv[(table.index >= rise) & (table.index <= sunset)]
    analysis = constant_load_analysis(
        night_hours,
        min_soc=min_soc,
        params=params,
        loads=loads,
        pv_power_W=pv_day,
        step_h=power.step_h,
    )
    curve = analysis.pop("runtime_curve")(np.round(np.arange(0.0, 0.951, 0.05), 2))
    summary = {
        k: (None if v is None else (float(v) if isinstance(v, float | np.floating) else v))
        for k, v in analysis.items()
    }
    summary["night_length_source"] = source
    summary["pv_energy_Wh"] = float(pv.sum() * power.step_h)
    summary["min_soc_over_window"] = float(battery.soc.min())
    summary["unserved_Wh"] = float(battery.unserved_Wh.sum())
    series = pd.DataFrame(
        {
            "time_utc": table.index,
            "pv_power_W": pv,
            "load_W": load,
            "net_power_W": pv - load,
            "soc": battery.soc[1:],
            "bus_voltage_V": battery.bus_voltage_V,
            "spilled_Wh": battery.spilled_Wh,
            "unserved_Wh": battery.unserved_Wh,
        }
    )
    return ConstantLoadRun(series=series, summary=summary, runtime_curve=curve)
