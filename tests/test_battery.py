"""Battery model, constant loads and the paper's constant-load analysis."""

from __future__ import annotations

import math

import numpy as np
import pytest
from lusee_sim.battery import (
    OCV_TABLE,
    BatteryParameters,
    bus_voltage_V,
    constant_load_analysis,
    discharge_current_A,
    integrate_soc,
    internal_resistance_ohm,
    ocv_V,
    soc_at_voltage,
)
from lusee_sim.loads import COMPONENT_POWER_W, DAY_COMPONENTS, NIGHT_COMPONENTS, constant_loads

from lusee_geom.errors import InputError

NO_SD = BatteryParameters(self_discharge_per_day=0.0)


# --- loads -------------------------------------------------------------------


def test_constant_loads_hand_arithmetic():
    ld = constant_loads()
    assert ld["night_load_W"] == pytest.approx(1.1 * (0.1 + 6 + 2 + 9.25 + 0.86), rel=1e-12)
    assert ld["night_load_W"] == pytest.approx(20.031, rel=1e-12)
    assert ld["day_load_W"] == pytest.approx(1.1 * (18.21 + 1.8 + 5.3 + 13.7), rel=1e-12)
    assert ld["day_load_W"] == pytest.approx(42.911, rel=1e-12)
    assert constant_loads(0.0)["night_load_W"] == pytest.approx(18.21)
    assert set(DAY_COMPONENTS) == set(NIGHT_COMPONENTS) | {"PPT", "RF_RX", "RF_TX"}
    assert sum(COMPONENT_POWER_W.values()) == pytest.approx(39.01)


def test_constant_loads_bad_margin():
    with pytest.raises(InputError) as exc:
        constant_loads(-0.1)
    assert exc.value.field == "margin"


# --- voltage -----------------------------------------------------------------


def test_ocv_table_and_interpolation():
    for soc, v in OCV_TABLE.items():
        assert ocv_V(soc) == pytest.approx(v)
    assert ocv_V(0.25) == pytest.approx(0.5 * (27.69 + 28.52))
    assert np.asarray(ocv_V([0.0, 1.0])).tolist() == [20.0, 33.6]
    assert internal_resistance_ohm(0.08) == pytest.approx(0.96)
    assert internal_resistance_ohm(0.0) == pytest.approx(0.96)  # clamped
    assert internal_resistance_ohm(1.0) == pytest.approx(0.06)  # clamped
    assert internal_resistance_ohm(0.4) == pytest.approx(0.185)
    assert bus_voltage_V(0.5, 2.0) == pytest.approx(29.55 - 2.0 * 0.12)
    assert bus_voltage_V(0.5, -2.0) == pytest.approx(29.55 + 2.0 * 0.12)  # charging
    with pytest.raises(InputError):
        ocv_V(1.2)


def test_soc_at_voltage_inverse():
    socs = np.linspace(0.0, 1.0, 41)
    assert np.allclose(soc_at_voltage(ocv_V(socs)), socs, atol=1e-4)
    # Open-circuit 24 V is ~3.7 % with this table (between 0 % 20 V and 5 % 25.37 V).
    assert soc_at_voltage(24.0) == pytest.approx(0.05 * 4.0 / 5.37, abs=1e-4)


def test_24V_minimum_bus_near_8_percent_under_load():
    """The paper's "24 V at 8 % SOC" is the loaded bus at the daytime peak draw."""
    peak_draw_W = constant_loads()["day_load_W"] / 0.95
    i_A = discharge_current_A(0.08, peak_draw_W)
    v = bus_voltage_V(0.08, i_A)
    assert v * i_A == pytest.approx(peak_draw_W, rel=1e-9)
    assert v == pytest.approx(24.0, rel=0.01)
    assert soc_at_voltage(24.0, peak_draw_W / 24.0) == pytest.approx(0.08, abs=0.01)


# --- integration ---------------------------------------------------------------


def _balance(res, params):
    t = res.totals()
    lhs = (
        t["energy_in_Wh"] * params.charge_efficiency
        - t["energy_out_Wh"] / params.discharge_efficiency
        - t["self_discharge_Wh"]
    )
    return lhs, t["delta_stored_Wh"], t


def test_energy_conservation_random_10_cycles():
    rng = np.random.default_rng(1234)
    step_h = 0.25
    n_per_cycle = round(708.7 / step_h)
    t_h = np.arange(10 * n_per_cycle) * step_h
    day = np.sin(2 * np.pi * t_h / 708.7) > 0
    pv = np.where(day, 150.0 * rng.random(t_h.size), 0.0)
    load = np.where(day, 42.911, 20.031) * (1 + 0.5 * rng.standard_normal(t_h.size))
    params = BatteryParameters(soc_min=0.05)
    res = integrate_soc(pv - load, step_h, params, soc0=0.6)
    lhs, rhs, t = _balance(res, params)
    scale = t["energy_in_Wh"] + t["energy_out_Wh"]
    assert abs(lhs - rhs) <= 1e-9 * scale
    # per-step balance, and bus-side balance: in - out = stored change + losses + sd
    step = (
        res.energy_in_Wh * params.charge_efficiency
        - res.energy_out_Wh / params.discharge_efficiency
        - res.self_discharge_Wh
    )
    assert np.allclose(step, np.diff(res.stored_Wh), rtol=0, atol=1e-9 * params.capacity_Wh)
    bus = t["energy_in_Wh"] - t["energy_out_Wh"]
    assert bus == pytest.approx(rhs + t["losses_Wh"] + t["self_discharge_Wh"], rel=1e-9)
    # the random series both fills and empties the battery
    assert t["spilled_Wh"] > 0 and t["unserved_Wh"] > 0
    assert res.soc.min() >= params.soc_min - 1e-12 and res.soc.max() <= params.soc_max + 1e-12
    assert res.soc.shape == (t_h.size + 1,) and res.bus_voltage_V.shape == (t_h.size,)


def test_clamp_spill_and_unserved_bookkeeping():
    p = NO_SD
    # 10 h of +100 W from 90 %: room 716 Wh; stored = 0.95 P dt until full.
    res = integrate_soc(np.full(10, 100.0), 1.0, p, soc0=0.9)
    assert res.soc[-1] == pytest.approx(1.0)
    assert res.energy_in_Wh.sum() == pytest.approx(716.0 / 0.95)
    assert res.spilled_Wh.sum() == pytest.approx(1000.0 - 716.0 / 0.95)
    assert res.losses_Wh.sum() == pytest.approx(716.0 / 0.95 * 0.05)
    assert res.unserved_Wh.sum() == 0.0
    # first step fully taken, no spill
    assert res.energy_in_Wh[0] == pytest.approx(100.0) and res.spilled_Wh[0] == 0.0

    # discharge to the hard floor soc_min = 0.1: available 0.1 x 7160 = 716 Wh drawn.
    p2 = BatteryParameters(soc_min=0.1, self_discharge_per_day=0.0)
    res = integrate_soc(np.full(10, -100.0), 1.0, p2, soc0=0.2)
    assert res.soc[-1] == pytest.approx(0.1)
    assert res.energy_out_Wh.sum() == pytest.approx(716.0 * 0.95)
    assert res.unserved_Wh.sum() == pytest.approx(1000.0 - 716.0 * 0.95)
    assert res.spilled_Wh.sum() == 0.0
    assert res.energy_out_Wh[0] == pytest.approx(100.0)
    assert res.stored_Wh[1] == pytest.approx(0.2 * 7160 - 100.0 / 0.95)


def test_self_discharge_one_percent_in_28_days():
    res = integrate_soc(np.zeros(28 * 24 * 4), 0.25, BatteryParameters(), soc0=1.0)
    lost = 1.0 - res.soc[-1]
    assert lost == pytest.approx(0.01, rel=0.01)
    assert res.self_discharge_Wh.sum() == pytest.approx(7160.0 * lost)
    assert res.energy_in_Wh.sum() == 0.0 and res.energy_out_Wh.sum() == 0.0


def test_bus_voltage_series():
    rng = np.random.default_rng(0)
    res = integrate_soc(rng.normal(0.0, 50.0, 35_000), 0.25, soc0=0.5)  # timed in bench/conops.py
    assert np.all(np.isfinite(res.bus_voltage_V))
    rest = integrate_soc(np.zeros(3), 1.0, NO_SD, soc0=0.5)
    assert np.allclose(rest.bus_voltage_V, 29.55)


# --- the paper's constant-load analysis ---------------------------------------------


def test_constant_load_analysis_30_percent():
    a = constant_load_analysis(354.0, min_soc=0.30)
    assert a["night_load_W"] == pytest.approx(20.031)
    assert a["battery_draw_W"] == pytest.approx(20.031 / 0.95)
    assert a["battery_draw_W"] == pytest.approx(21.085, abs=5e-4)
    assert a["usable_energy_Wh"] == pytest.approx(5012.0)
    assert a["runtime_h_to_min_soc"] == pytest.approx(237.7, abs=0.05)
    assert a["continuous_night_feasible"] is False
    assert a["recharge_h"] is None


def test_constant_load_analysis_8_percent_paper_night():
    a = constant_load_analysis(328.0, min_soc=0.08)
    assert a["usable_energy_Wh"] == pytest.approx(0.92 * 7160)
    assert a["runtime_h_to_min_soc"] == pytest.approx(312.4, abs=0.05)
    assert a["continuous_night_feasible"] is False  # "not able to operate continuously"
    assert a["soc_at_dawn"] == pytest.approx(0.08)
    # a short night is feasible and ends above the floor
    b = constant_load_analysis(100.0, min_soc=0.30)
    assert b["continuous_night_feasible"] is True
    assert b["soc_at_dawn"] == pytest.approx(1.0 - 100.0 * 20.031 / 0.95 / 7160)


def test_runtime_curve():
    a = constant_load_analysis(328.0)
    df = a["runtime_curve"](np.array([0.08, 0.3, 0.5]))
    assert list(df.columns[:3]) == ["min_soc", "runtime_h", "bus_voltage_V"]
    assert df["runtime_h"].to_numpy() == pytest.approx([312.41, 237.70, 169.79], abs=0.01)
    assert np.all(np.diff(df["runtime_h"]) < 0) and np.all(np.diff(df["bus_voltage_V"]) > 0)
    assert np.all(df["bus_voltage_V"] < df["ocv_V"])


def test_recharge_hours():
    surplus_W = 100.0
    day_h = 354.0
    pv = np.full(int(day_h / 0.25), constant_loads()["day_load_W"] + surplus_W)
    a = constant_load_analysis(354.0, min_soc=0.30, pv_power_W=pv, step_h=0.25, params=NO_SD)
    expect_h = 0.7 * 7160 / (0.95 * surplus_W)
    assert a["recharge_h"] == pytest.approx(expect_h, abs=0.25)
    assert a["charging_h"] == pytest.approx(a["recharge_h"])
    assert a["soc_end_of_day"] == pytest.approx(1.0)
    weak = constant_load_analysis(354.0, pv_power_W=np.full(10, 50.0), step_h=1.0)
    assert math.isinf(weak["recharge_h"])


# --- bad input -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"soc_min": 0.5, "soc_max": 0.5}, "soc_min"),
        ({"soc_min": 0.6, "soc_max": 0.4}, "soc_min"),
        ({"charge_efficiency": 0.0}, "charge_efficiency"),
        ({"charge_efficiency": 1.2}, "charge_efficiency"),
        ({"discharge_efficiency": -0.1}, "discharge_efficiency"),
        ({"capacity_Wh": 0.0}, "capacity_Wh"),
        ({"capacity_Wh": -5.0}, "capacity_Wh"),
        ({"capacity_Wh": float("nan")}, "capacity_Wh"),
        ({"soc_max": 1.5}, "soc_max"),
        ({"self_discharge_per_day": -0.1}, "self_discharge_per_day"),
        ({"operating_range_C": (30, -5)}, "operating_range_C"),
    ],
)
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(InputError) as exc:
        BatteryParameters(**kwargs)
    assert exc.value.field == field
    assert field in str(exc.value)


def test_bad_integration_inputs():
    with pytest.raises(InputError, match="soc0"):
        integrate_soc(np.zeros(3), 1.0, BatteryParameters(soc_min=0.3), soc0=0.1)
    with pytest.raises(InputError, match="step_h"):
        integrate_soc(np.zeros(3), 0.0)
    with pytest.raises(InputError, match="net_power_W"):
        integrate_soc(np.zeros((2, 2)), 1.0)
    with pytest.raises(InputError, match="net_power_W"):
        integrate_soc(np.array([1.0, np.nan]), 1.0)
    with pytest.raises(InputError, match="min_soc"):
        constant_load_analysis(328.0, min_soc=1.0)
    with pytest.raises(InputError, match="night_hours"):
        constant_load_analysis(-1.0)


def test_temperature_input_blocks_cold_charging_and_flags_range() -> None:
    from lusee_sim.battery import BatteryParameters, integrate_soc

    p = BatteryParameters(self_discharge_per_day=0.0)
    net = np.array([100.0, 100.0, -50.0, 100.0])
    temp = np.array([-10.0, 10.0, 35.0, -5.0])
    r = integrate_soc(net, 1.0, p, soc0=0.5, temperature_C=temp)
    # step 0 too cold: nothing stored, all spilled; step 3 at the limit charges
    assert r.energy_in_Wh[0] == 0.0 and r.spilled_Wh[0] == pytest.approx(100.0)
    assert r.energy_in_Wh[1] == pytest.approx(100.0) and r.energy_in_Wh[3] == pytest.approx(100.0)
    np.testing.assert_array_equal(r.out_of_range, [True, False, True, False])
    t = r.totals()
    lhs = 0.95 * t["energy_in_Wh"] - t["energy_out_Wh"] / 0.95 - t["self_discharge_Wh"]
    assert lhs == pytest.approx(t["delta_stored_Wh"], abs=1e-9)
    no_limit = BatteryParameters(self_discharge_per_day=0.0, charge_min_C=None)
    free = integrate_soc(net, 1.0, no_limit, soc0=0.5, temperature_C=temp)
    assert free.energy_in_Wh[0] == pytest.approx(100.0)
    assert integrate_soc(net, 1.0, p, soc0=0.5).out_of_range is None
