"""The paper's constant-load power balance on a PV power series.

Night loads and day loads are constant (:func:`lusee_sim.loads.constant_loads`,
10 % margin included); the night length comes from the ephemeris (the first
complete night in the scenario's window) unless given (the paper's 328 h, say);
the PV power comes from the power model (:func:`lusee_sim.power.run_power`). The run
answers the paper's questions (battery draw, whether continuous night science
is possible, runtime to a minimum SOC, the runtime curve, daytime recharge
hours) and integrates the SOC over the window with the constant loads: the
sun up (disk fraction above 0) means day loads, otherwise night loads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from lusee_sim.battery import SOC_FLOOR
from numpy.typing import NDArray

__all__ = ["ConstantLoadRun", "constant_load_run"]


@dataclass(frozen=True)
class ConstantLoadRun:
    """Result of :func:`constant_load_run`.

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

    def save(self, directory: str | Path, stem: str = "soc", suffix: str = ".parquet") -> dict:
        """Write ``STEM.SUFFIX`` (the series) and ``STEM.runtime.SUFFIX`` (the curve).

        Returns
        -------
        dict
            ``series``, ``runtime_curve`` -> Path.
        """
        from lusee_geom.fileio import write_table

        d = Path(directory)
        return {
            "series": write_table(self.series, d / f"{stem}{suffix}"),
            "runtime_curve": write_table(self.runtime_curve, d / f"{stem}.runtime{suffix}"),
        }


def constant_load_run(
    power,
    *,
    sun_up: NDArray[np.bool_],
    loads: dict[str, float],
    battery,
    night_hours: float,
    night_length_source: str = "given",
    min_soc: float = SOC_FLOOR,
    day_window: tuple[np.datetime64, np.datetime64] | None = None,
) -> ConstantLoadRun:
    """The constant-load analysis on a PV power series.

    Parameters
    ----------
    power : lusee_sim.power.PowerResult
        PV power over the window (``total_power_W`` (n_t,) [W], ``step_h`` [h]).
    sun_up : (n_t,) bool
        Day loads where True, night loads elsewhere.
    loads : dict
        :func:`lusee_sim.loads.constant_loads` (``night_load_W``, ``day_load_W`` [W], margin
        included).
    battery : lusee_sim.battery.BatteryParameters
    night_hours : float [h]
        Night length for the runtime analysis.
    night_length_source : str
        Where ``night_hours`` came from (``"ephemeris"`` or ``"given"``), for the summary.
    min_soc : float [-]
        SOC floor for the runtime (0.3 is the ConOps floor, 0.08 the paper's 24 V limit).
    day_window : (2,) datetime64, optional
        Sunrise and sunset of the lunar day whose PV recharges the battery.

    Returns
    -------
    ConstantLoadRun
    """
    from lusee_sim.battery import constant_load_analysis, integrate_soc

    day = np.asarray(sun_up, dtype=bool)
    load = np.where(day, loads["day_load_W"], loads["night_load_W"])
    pv = power.total_power_W
    soc = integrate_soc(pv - load, power.step_h, battery)
    pv_day = None
    if day_window is not None:
        t = power.index
        pv_day = pv[(t >= day_window[0]) & (t <= day_window[1])]
    analysis = constant_load_analysis(
        night_hours,
        min_soc=min_soc,
        params=battery,
        loads=loads,
        pv_power_W=pv_day,
        step_h=power.step_h,
    )
    curve = analysis.pop("runtime_curve")(np.round(np.arange(0.0, 0.951, 0.05), 2))
    summary = {
        k: (None if v is None else (float(v) if isinstance(v, float | np.floating) else v))
        for k, v in analysis.items()
    }
    summary["night_length_source"] = night_length_source
    summary["pv_energy_Wh"] = float(pv.sum() * power.step_h)
    summary["min_soc_over_window"] = float(soc.soc.min())
    summary["unserved_Wh"] = float(soc.unserved_Wh.sum())
    series = pd.DataFrame(
        {
            "time_utc": power.index,
            "pv_power_W": pv,
            "load_W": load,
            "net_power_W": pv - load,
            "soc": soc.soc[1:],
            "bus_voltage_V": soc.bus_voltage_V,
            "spilled_Wh": soc.spilled_Wh,
            "unserved_Wh": soc.unserved_Wh,
        }
    )
    return ConstantLoadRun(series=series, summary=summary, runtime_curve=curve)
