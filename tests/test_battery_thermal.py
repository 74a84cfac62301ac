"""Battery thermal node: exact relaxation, energy balance, thermostat, out-of-range reports."""

from __future__ import annotations

import math

import numpy as np
import pytest
from lusee_sim.battery_thermal import BatteryThermalParameters, battery_temperature

from lusee_geom.errors import InputError

P = BatteryThermalParameters()
TAU = P.heat_capacity_J_K / P.conductance_W_K


@pytest.mark.parametrize("step_s", [60.0, 900.0, 3600.0])
def test_relaxation_is_the_closed_form_for_any_step(step_s):
    n = int(48 * 3600 / step_s)
    r = battery_temperature(
        np.full(n, -10.0), step_s, P, dissipation_W=1.0, heater_enabled=False, t0_C=20.0
    )
    t = np.arange(n + 1) * step_s
    t_eq = -10.0 + 1.0 / P.conductance_W_K
    np.testing.assert_allclose(
        r.temperature_C, t_eq + (20.0 - t_eq) * np.exp(-t / TAU), rtol=0, atol=1e-9
    )
    assert r.heater_Wh == 0.0


def test_energy_balance_with_a_cycling_heater():
    rng = np.random.default_rng(7)
    n = 2000
    t_enc = -10.0 + 3.0 * rng.standard_normal(n).cumsum() / 20.0
    r = battery_temperature(
        t_enc, 900.0, P, current_A=rng.uniform(0, 2, n), resistance_ohm=np.full(n, 0.25), t0_C=3.0
    )
    assert r.heater_Wh > 0.0 and 0.0 < r.heater_power_W.mean() < P.heater_power_W
    balance = r.heater_Wh + r.dissipation_Wh - r.conducted_Wh
    assert balance == pytest.approx(r.stored_Wh, abs=1e-9 * r.heater_Wh)
    np.testing.assert_allclose(r.heater_power_W.sum() * 0.25, r.heater_Wh, rtol=1e-12)


def test_thermostat_switches_at_exact_times_whatever_the_step():
    coarse = battery_temperature(np.full(96, -10.0), 3600.0, P, t0_C=1.0)
    fine = battery_temperature(np.full(96 * 12, -10.0), 300.0, P, t0_C=1.0)
    np.testing.assert_allclose(coarse.temperature_C, fine.temperature_C[::12], rtol=0, atol=1e-9)
    assert coarse.heater_Wh == pytest.approx(fine.heater_Wh, rel=1e-12)
    # hysteresis: it stays between the thresholds once cycling
    cyc = fine.temperature_C[100:]
    assert cyc.min() >= P.heater_on_C - 1e-9 and cyc.max() <= P.heater_off_C + 1e-9


def test_default_heater_keeps_the_battery_in_range_through_a_354_h_night():
    n = 354 * 4
    r = battery_temperature(np.full(n, -10.0), 900.0, P, t0_C=20.0)
    assert r.temperature_C.min() >= -5.0
    assert r.temperature_C.min() >= P.heater_on_C - 1e-9
    assert r.hours_below_min_h == 0.0 and r.out_of_range == []
    # the heater makes up what the enclosure takes: about G (2.5 + 10) K on average
    assert 1000.0 < r.heater_Wh < 2500.0
    print(
        f"night: min {r.temperature_C.min():.3f} C, heater {r.heater_Wh:.0f} Wh, "
        f"mean {r.heater_power_W.mean():.2f} W"
    )


def test_out_of_range_stretches_say_when_and_why():
    n = 200  # 50 h, heater off, enclosure at -10 C from 0 C: below -5 C after tau ln 2
    r = battery_temperature(np.full(n, -10.0), 900.0, P, heater_enabled=False, t0_C=0.0)
    t_cross = TAU * math.log(2.0)
    assert len(r.out_of_range) == 1
    s = r.out_of_range[0]
    assert s.reason == "below_min" and s.start_s == pytest.approx(t_cross, abs=1e-6)
    assert s.start_step == int(t_cross // 900.0) and s.end_step == n - 1
    assert r.hours_below_min_h == pytest.approx((n * 900.0 - t_cross) / 3600.0, abs=1e-9)
    assert s.extreme_C == pytest.approx(r.temperature_C[-1])
    # a hot day: 40 C enclosure from 25 C crosses 30 C at tau ln(15 / 10); back at night
    enc = np.r_[np.full(100, 40.0), np.full(100, 0.0)]
    r = battery_temperature(enc, 900.0, P, heater_enabled=False, t0_C=25.0)
    s = r.out_of_range[0]
    assert s.reason == "above_max"
    assert s.start_s == pytest.approx(TAU * math.log(15.0 / 10.0), abs=1e-6)
    t_top = r.temperature_C[100]
    assert s.end_s == pytest.approx(100 * 900.0 + TAU * math.log(t_top / 30.0), abs=1e-6)
    assert s.extreme_C == pytest.approx(t_top)
    assert r.hours_above_max_h == pytest.approx(s.duration_h, abs=1e-12)


def test_bad_parameters():
    with pytest.raises(InputError, match="heater_off_C"):
        BatteryThermalParameters(heater_on_C=5.0, heater_off_C=5.0)
    with pytest.raises(InputError, match="conductance_W_K"):
        BatteryThermalParameters(conductance_W_K=0.0)
    with pytest.raises(InputError, match="dissipation_W"):
        battery_temperature(np.zeros(3), 900.0, dissipation_W=np.zeros(4))
    with pytest.raises(InputError, match="current_A"):
        battery_temperature(np.zeros(3), 900.0, current_A=np.ones(3))
