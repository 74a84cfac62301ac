"""Design margins against hand arithmetic on constructed series."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from lusee_sim.battery import BatteryParameters
from lusee_sim.constant_loads import ConstantLoadRun
from lusee_sim.margins import battery_margins, daylight_margins


def test_battery_margins_by_hand():
    t = np.arange("2026-01-01T00", "2026-01-01T10", dtype="datetime64[h]").astype("M8[ns]")
    series = pd.DataFrame(
        {
            "time_utc": t,
            "soc": [0.5, 0.8, 1.0, 1.0, 1.0, 0.9, 0.7, 0.5, 0.3, 0.2],
            "spilled_Wh": [0, 0, 5, 10, 0, 0, 0, 0, 0, 0],
            "unserved_Wh": [0, 0, 0, 0, 0, 0, 0, 0, 1, 2],
        }
    )
    run = ConstantLoadRun(
        series=series,
        summary={"night_energy_needed_Wh": 7476.0, "usable_energy_Wh": 5012.0, "min_soc": 0.3},
        runtime_curve=pd.DataFrame(),
    )
    m = battery_margins(run, BatteryParameters())
    assert m["shortfall_Wh"] == pytest.approx(2464.0)
    assert m["nameplate_for_continuous_science_Wh"] == pytest.approx(7476.0 / 0.7)
    assert m["spilled_Wh"] == 15.0 and m["unserved_Wh"] == 3.0
    assert m["full_charge_h"] == 3.0  # three hourly steps at 100 %


class _Power:
    def __init__(self, t, p):
        self.index, self.total_power_W = t, p


def test_daylight_margins_on_a_ramp():
    rise = np.datetime64("2026-01-10T00:00", "ns")
    t = rise + np.arange(0, 400 * 60, 15).astype("m8[m]").astype("m8[ns]")
    hours = (t - rise) / np.timedelta64(1, "h")
    p = np.minimum(hours * 10.0, 100.0)  # 10 W per hour, capped
    sunset = rise + np.timedelta64(300, "h")
    m = daylight_margins(_Power(t, p), rise, sunset, day_load_W=42.9)
    assert m["dawn_power_W"] == {"1": 10.0, "6": 60.0, "24": 100.0}
    assert m["dusk_power_W"]["1"] == 100.0
    assert m["first_covering_h"] == pytest.approx(4.5)  # first 15-min step >= 42.9 W
    never = daylight_margins(_Power(t, p * 0.0), rise, sunset, day_load_W=42.9)
    assert never["first_covering_h"] is None
