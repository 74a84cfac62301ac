"""Transient panel temperature against closed forms and a tight ODE solver."""

from __future__ import annotations

import numpy as np
import pytest
from lusee_sim.panel_thermal import (
    PanelThermalParameters,
    face_view_factors,
    panel_steady_temperature_K,
    panel_temperature_K,
    panel_time_constant_s,
)
from lusee_sim.temperature import STEFAN_BOLTZMANN_W_M2_K4 as SIGMA
from lusee_sim.temperature import panel_energy_balance_temperature_K
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from lusee_geom.errors import InputError

S = 1361.0
ETA = 0.28  # electrical efficiency at the operating point (3G30C at about 30-90 C)
INSULATED = PanelThermalParameters()
RADIATING = PanelThermalParameters(back="radiating")
ENCLOSURE = PanelThermalParameters(back="enclosure", back_conductance_W_m2_K=3.0)


def _hold(t_end_s: float, irradiance: float, regolith_K: float, params, elev: float, **kw):
    """Constant forcing for t_end_s: the final temperature."""
    t = np.linspace(0.0, t_end_s, 41)
    e = np.full((t.size, 1), irradiance)
    out = panel_temperature_K(t, e, regolith_K, [elev], [params], **kw)
    return out[-1, 0]


def test_view_factors_of_an_infinite_plane():
    g, s = face_view_factors([90.0, 0.0, -90.0, 30.0])
    np.testing.assert_allclose(g, [0.0, 0.5, 1.0, 0.25])
    np.testing.assert_allclose(g + s, 1.0)


@pytest.mark.parametrize("elev", [0.0, 35.0, 90.0])
@pytest.mark.parametrize(("irr", "reg_K"), [(1361.0, 100.0), (700.0, 380.0), (0.0, 95.0)])
def test_radiating_steady_state_is_the_existing_closed_form(elev, irr, reg_K):
    # black regolith and a 0 K sky: the existing panel_energy_balance_temperature_K (F_sky = 0.5
    # emittance-weighted holds for any tilt with equal emittances)
    p = PanelThermalParameters(back="radiating", regolith_emittance=1.0, space_temperature_K=0.0)
    want = panel_energy_balance_temperature_K(
        irr, 0.91, 0.85, 0.85, 0.5, reg_K, efficiency=ETA if irr else 0.0
    )
    el = ETA * irr
    steady = panel_steady_temperature_K(irr, reg_K, elev, p, electrical_power_W_m2=el)
    assert steady == pytest.approx(want, abs=1e-6)
    # and the transient model settles there (at 80 K the time constant is about 11 h)
    got = _hold(
        30 * 86400.0, irr, reg_K, p, elev, electrical_power_W_m2=el, initial_temperature_K=250.0
    )
    assert abs(got - want) < 0.5  # K, the requirement; it is ~1e-6 K


def test_insulated_and_enclosure_steady_states_by_root_finding():
    irr, reg, elev = 1200.0, 250.0, 20.0
    f_g = (1 - np.sin(np.radians(elev))) / 2
    q_ins = (
        (0.91 - ETA) * irr + 0.85 * f_g * 0.95 * SIGMA * reg**4 + 0.85 * (1 - f_g) * SIGMA * 3.0**4
    )
    want_ins = (q_ins / (0.85 * SIGMA)) ** 0.25  # closed form
    t_enc = 280.0
    want_enc = brentq(
        lambda t: q_ins + 3.0 * (t_enc - t) - 0.85 * SIGMA * t**4, 1.0, 1000.0, xtol=1e-12
    )
    el = ETA * irr
    for p, want in ((INSULATED, want_ins), (ENCLOSURE, want_enc)):
        st = panel_steady_temperature_K(
            irr, reg, elev, p, electrical_power_W_m2=el, enclosure_temperature_K=t_enc
        )
        assert st == pytest.approx(want, abs=1e-6)
        got = _hold(
            12 * 3600.0,
            irr,
            reg,
            p,
            elev,
            electrical_power_W_m2=el,
            enclosure_temperature_K=t_enc,
            initial_temperature_K=120.0,
        )
        assert abs(got - want) < 0.5


def _ivp_reference(t, irr, reg_K, params, elev, el, t0):
    """solve_ivp (Radau, rtol 1e-10) of the same balance with piecewise-linear forcing."""
    f_g = (1 - np.sin(np.radians(elev))) / 2
    eps_b = params.emittance_back if params.back == "radiating" else 0.0
    ground = SIGMA * params.regolith_emittance * (params.emittance_front * f_g + eps_b * (1 - f_g))
    sky = (
        SIGMA * params.space_temperature_K**4 * (params.emittance_front * (1 - f_g) + eps_b * f_g)
    )
    rad = SIGMA * (params.emittance_front + eps_b)

    def rhs(time, y):
        e = np.interp(time, t, irr)
        p = np.interp(time, t, el)
        g = np.interp(time, t, reg_K)
        q = params.absorptance * e - p + ground * g**4 + sky
        return [(q - rad * y[0] ** 4) / params.areal_heat_capacity_J_m2_K]

    sol = solve_ivp(
        rhs, (t[0], t[-1]), [t0], method="Radau", t_eval=t, rtol=1e-10, atol=1e-8, max_step=60.0
    )
    return sol.y[0]


@pytest.mark.parametrize("params", [INSULATED, RADIATING], ids=["insulated", "radiating"])
def test_dawn_transient_against_solve_ivp(params):
    # 15-min samples: the sun comes up over 30 min, stays, and dims for an hour; the regolith warms
    t = np.arange(0.0, 6 * 3600.0 + 1, 900.0)
    irr = np.clip((t - 900.0) / 1800.0, 0.0, 1.0) * S
    irr[t > 4 * 3600] *= 0.3
    reg = 95.0 + 150.0 * np.clip(t / 21600.0, 0, 1)
    el = ETA * irr
    got = panel_temperature_K(
        t,
        irr[:, None],
        reg,
        [0.0],
        [params],
        electrical_power_W_m2=el[:, None],
        initial_temperature_K=100.0,
    )[:, 0]
    ref = _ivp_reference(t, irr, reg, params, 0.0, el, 100.0)
    assert np.max(np.abs(got - ref)) < 0.1  # K (measured about 0.02 K)
    assert got[-1] > got[0] + 100.0  # it did warm up


def test_time_constant_near_15_min_and_small_signal_relaxation():
    for params, want_C in ((RADIATING, 34.0), (INSULATED, 92.0)):
        t_ss = panel_steady_temperature_K(S, 100.0, 0.0, params, electrical_power_W_m2=ETA * S)
        assert t_ss - 273.15 == pytest.approx(want_C, abs=1.5)
        tau = float(panel_time_constant_s(t_ss, params))
        assert 10 * 60 < tau < 16 * 60
        # a 0.2 K disturbance decays by e after tau (linear regime, to 1 %)
        got = _hold(
            tau,
            S,
            100.0,
            params,
            0.0,
            electrical_power_W_m2=ETA * S,
            initial_temperature_K=t_ss + 0.2,
        )
        assert (got - t_ss) == pytest.approx(0.2 / np.e, rel=0.01)


def test_dawn_values_of_a_sun_facing_panel():
    # from the night steady state (regolith 95 K) the sun steps on, normal to the panel
    t = np.arange(0.0, 3 * 3600.0 + 1, 300.0)
    irr = np.where(t > 0, S, 0.0)[:, None] * np.ones(2)
    out = (
        panel_temperature_K(
            t, irr, 95.0, [0.0, 0.0], [RADIATING, INSULATED], electrical_power_W_m2=ETA * irr
        )
        - 273.15
    )
    assert out[0, 0] < -180 and out[0, 1] < -180  # night
    i_1h, i_90 = np.searchsorted(t, 3600.0), np.searchsorted(t, 5400.0)
    # tens of minutes: above 0 C within an hour, within a few K of +35 / +95 C by 90 min
    assert out[i_1h, 0] > 20.0 and out[i_1h, 1] > 60.0
    assert out[i_90, 0] == pytest.approx(34.0, abs=2.0)
    assert out[i_90, 1] == pytest.approx(92.0, abs=4.0)


def test_per_panel_parameters_and_callable_electrical_power():
    t = np.arange(0.0, 7200.0 + 1, 900.0)
    irr = np.outer(np.linspace(0, 1, t.size), [S, 0.5 * S, S])
    params = [INSULATED, RADIATING, ENCLOSURE]
    elev = [90.0, 0.0, 0.0]
    el = ETA * irr
    a = panel_temperature_K(
        t, irr, 250.0, elev, params, electrical_power_W_m2=el, enclosure_temperature_K=290.0
    )
    b = panel_temperature_K(
        t,
        irr,
        250.0,
        elev,
        params,
        electrical_power_W_m2=lambda temp, i: el[i],
        enclosure_temperature_K=290.0,
    )
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    # each column equals the panel run alone
    for k in range(3):
        alone = panel_temperature_K(
            t,
            irr[:, k],
            250.0,
            elev[k],
            params[k],
            electrical_power_W_m2=el[:, k],
            enclosure_temperature_K=290.0,
        )
        np.testing.assert_allclose(a[:, k], alone, rtol=0, atol=0.01)  # substeps differ
    # datetime64 times give the same result
    times = np.datetime64("2026-01-01T00:00") + (t * 1e3).astype("timedelta64[ms]")
    c = panel_temperature_K(
        times, irr, 250.0, elev, params, electrical_power_W_m2=el, enclosure_temperature_K=290.0
    )
    np.testing.assert_allclose(a, c, rtol=0, atol=1e-12)


def test_bad_inputs_name_the_field():
    t = np.arange(3) * 900.0
    with pytest.raises(InputError, match="back"):
        PanelThermalParameters(back="mli")
    with pytest.raises(InputError, match="areal_heat_capacity_J_m2_K"):
        PanelThermalParameters(areal_heat_capacity_J_m2_K=0.0)
    with pytest.raises(InputError, match="irradiance_W_m2"):
        panel_temperature_K(t, [[-1.0], [0], [0]], 100.0, [0.0])
    with pytest.raises(InputError, match="time_s"):
        panel_temperature_K([0, 0, 1], np.zeros((3, 1)), 100.0, [0.0])
    with pytest.raises(InputError, match="regolith_temperature_K"):
        panel_temperature_K(t, np.zeros((3, 2)), np.ones(4), [0.0, 0.0])
    with pytest.raises(InputError, match="normal_elevation_deg"):
        panel_temperature_K(t, np.zeros((3, 1)), 100.0, [95.0])
