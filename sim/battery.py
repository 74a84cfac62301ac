"""Battery model: open-circuit voltage, energy-counting SOC, and the constant-load analysis.

The battery (7160 Wh nameplate, 8 Li-ion cells in series) is modelled by
energy counting, as in the paper: charging at bus power ``P`` for ``dt``
stores ``eta_c P dt``; discharging delivers ``P dt`` to the bus and draws
``P dt / eta_d`` from the store. Self-discharge removes a fixed fraction of
the stored energy per day. The stored energy is clamped between
``soc_min x capacity`` (a hard floor: the deficit is *unserved*) and
``soc_max x capacity`` (the surplus is *spilled*, not stored).

The voltages (:func:`ocv_V`, :func:`bus_voltage_V`) are for reporting and
checks (24 V minimum bus); they do not feed back into the energy count.

Sign convention: net power at the bus is positive when it charges the battery;
battery current is positive when it discharges.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from lusee_sim.loads import constant_loads
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError

__all__ = [
    "OCV_TABLE",
    "RESISTANCE_TABLE",
    "SOC_FLOOR",
    "BatteryParameters",
    "BatteryResult",
    "battery_step",
    "bus_voltage_V",
    "constant_load_analysis",
    "discharge_current_A",
    "integrate_soc",
    "internal_resistance_ohm",
    "loaded_bus_voltage_V",
    "ocv_V",
    "self_discharge_fraction",
    "soc_at_voltage",
]

#: Open-circuit voltage of the pack at 20 C against state of charge
#: (SOC fraction [-] -> OCV [V]).
OCV_TABLE: dict[float, float] = {
    0.00: 20.00,
    0.05: 25.37,
    0.08: 26.02,
    0.10: 26.44,
    0.20: 27.69,
    0.30: 28.52,
    0.40: 29.04,
    0.50: 29.55,
    0.60: 30.45,
    0.70: 31.23,
    0.80: 31.98,
    0.90: 32.67,
    1.00: 33.60,
}

#: The operations' SOC floor [-]: about 28 V at the bus (the paper's ConOps keeps
#: the battery above 30 %); the default of every SOC floor (ConOps rules, runtime).
SOC_FLOOR: float = 0.30

#: Pack internal resistance against SOC (SOC fraction [-] -> [ohm]); linear
#: interpolation in between, clamped to the end values outside 8-90 %.
RESISTANCE_TABLE: dict[float, float] = {0.08: 0.96, 0.30: 0.25, 0.50: 0.12, 0.90: 0.06}

_OCV_SOC = np.array(list(OCV_TABLE.keys()))
_OCV_V = np.array(list(OCV_TABLE.values()))
_R_SOC = np.array(list(RESISTANCE_TABLE.keys()))
_R_OHM = np.array(list(RESISTANCE_TABLE.values()))


def _soc_array(soc: ArrayLike, name: str = "soc") -> NDArray[np.float64]:
    s = np.asarray(soc, dtype=float)
    if not np.all(np.isfinite(s)) or np.any(s < 0.0) or np.any(s > 1.0):
        raise InputError("must be finite and in [0, 1]", field=name)
    return s


def _out(x: NDArray[np.float64]) -> Any:
    return float(x) if x.ndim == 0 else x


def ocv_V(soc: ArrayLike) -> Any:
    """Open-circuit voltage at 20 C, linear in :data:`OCV_TABLE`.

    Parameters
    ----------
    soc : float or array_like, shape (...)
        State of charge [-], in [0, 1].

    Returns
    -------
    float or ndarray, shape (...)
        Open-circuit voltage [V].
    """
    return _out(np.interp(_soc_array(soc), _OCV_SOC, _OCV_V))


def internal_resistance_ohm(soc: ArrayLike) -> Any:
    """Pack internal resistance, linear in :data:`RESISTANCE_TABLE`, clamped.

    Parameters
    ----------
    soc : float or array_like, shape (...)
        State of charge [-], in [0, 1].

    Returns
    -------
    float or ndarray, shape (...)
        Internal resistance [ohm] (0.96 below 8 %, 0.06 above 90 %).
    """
    return _out(np.interp(_soc_array(soc), _R_SOC, _R_OHM))


def bus_voltage_V(soc: ArrayLike, current_A: ArrayLike = 0.0) -> Any:
    """Loaded terminal (bus) voltage ``OCV(soc) - I R(soc)``.

    Parameters
    ----------
    soc : float or array_like, shape (...)
        State of charge [-].
    current_A : float or array_like, broadcastable with ``soc``
        Battery current [A], positive on discharge (negative on charge).

    Returns
    -------
    float or ndarray
        Bus voltage [V].
    """
    s = _soc_array(soc)
    i = np.asarray(current_A, dtype=float)
    if not np.all(np.isfinite(i)):
        raise InputError("must be finite", field="current_A")
    return _out(np.interp(s, _OCV_SOC, _OCV_V) - i * np.interp(s, _R_SOC, _R_OHM))


def discharge_current_A(soc: ArrayLike, power_W: ArrayLike) -> Any:
    """Battery current that delivers terminal power ``power_W`` at ``soc``.

    Solves ``P = (OCV - I R) I`` for the low-current root,
    ``I = (OCV - sqrt(OCV^2 - 4 R P)) / (2 R)``. Negative ``P`` (charging)
    gives negative ``I``. If ``P`` exceeds the pack's maximum power
    ``OCV^2 / (4 R)`` the current is clamped at the maximum-power current
    ``OCV / (2 R)`` (bus at ``OCV / 2``).

    Parameters
    ----------
    soc : float or array_like, shape (...)
        State of charge [-].
    power_W : float or array_like, broadcastable with ``soc``
        Power at the battery terminals [W], positive on discharge.

    Returns
    -------
    float or ndarray
        Current [A], positive on discharge.
    """
    s = _soc_array(soc)
    p = np.asarray(power_W, dtype=float)
    if not np.all(np.isfinite(p)):
        raise InputError("must be finite", field="power_W")
    v0 = np.interp(s, _OCV_SOC, _OCV_V)
    r = np.interp(s, _R_SOC, _R_OHM)
    disc = np.maximum(v0 * v0 - 4.0 * r * p, 0.0)
    return _out((v0 - np.sqrt(disc)) / (2.0 * r))


def soc_at_voltage(v_V: ArrayLike, current_A: ArrayLike = 0.0) -> Any:
    """State of charge at which the bus reads ``v_V`` at a given current.

    The inverse of :func:`bus_voltage_V` (``current_A = 0``: the inverse of
    :func:`ocv_V`). The loaded voltage is strictly increasing in SOC for the
    currents of interest, so the inverse is found on a fine SOC grid and
    linearly interpolated. Voltages outside the table clamp to SOC 0 or 1.

    Parameters
    ----------
    v_V : float or array_like, shape (...)
        Bus voltage [V].
    current_A : float, optional
        Battery current [A], positive on discharge (scalar).

    Returns
    -------
    float or ndarray, shape (...)
        State of charge [-].

    Notes
    -----
    With the 20 C table the *open-circuit* 24 V point is SOC ~3.7 %; the
    paper's "24 V at 8 % SOC" holds for the loaded bus (about 2 V of
    ``I R`` at 0.96 ohm, i.e. ~2 A, the daytime peak draw).
    """
    v = np.asarray(v_V, dtype=float)
    if not np.all(np.isfinite(v)):
        raise InputError("must be finite", field="v_V")
    i = float(current_A)
    if not math.isfinite(i):
        raise InputError("must be finite", field="current_A")
    grid = np.linspace(0.0, 1.0, 10001)
    vg = np.interp(grid, _OCV_SOC, _OCV_V) - i * np.interp(grid, _R_SOC, _R_OHM)
    if np.any(np.diff(vg) < 0.0):
        raise InputError(
            f"bus voltage is not monotonic in SOC at {i} A; cannot invert", field="current_A"
        )
    return _out(np.interp(v, vg, grid))


@dataclass(frozen=True)
class BatteryParameters:
    """Battery pack parameters (paper / DESIGN.md values as defaults).

    Attributes
    ----------
    capacity_Wh : float
        Nameplate energy capacity [Wh].
    charge_efficiency : float
        Fraction of bus energy stored on charge [-], in (0, 1].
    discharge_efficiency : float
        Fraction of drawn energy delivered to the bus [-], in (0, 1].
    soc_min : float
        Hard floor of the state of charge [-]: stored energy never goes below.
    soc_max : float
        Ceiling of the state of charge [-]: surplus is spilled.
    self_discharge_per_day : float
        Fraction of the stored energy lost per day at rest [-/day]
        (default 1 % per 28 days).
    operating_range_C : tuple of float
        Operating temperature range (low, high) [C]: steps outside it are
        flagged when a temperature is given.
    charge_min_C : float or None
        Charging is blocked below this temperature [C] (Li-ion cells must not
        be charged cold); None for no limit. Default the low end of the
        operating range.

    Raises
    ------
    InputError
        On construction, naming the bad field.
    """

    capacity_Wh: float = 7160.0
    charge_efficiency: float = 0.95
    discharge_efficiency: float = 0.95
    soc_min: float = 0.0
    soc_max: float = 1.0
    self_discharge_per_day: float = 0.01 / 28.0  # DESIGN: about 1 % per 28 days
    operating_range_C: tuple[float, float] = field(
        default=(
            -5.0,
            30.0,
        )
    )
    charge_min_C: float | None = -5.0

    def __post_init__(self) -> None:
        def num(name: str) -> float:
            x = getattr(self, name)
            try:
                x = float(x)
            except (TypeError, ValueError):
                raise InputError(f"must be a number, got {x!r}", field=name) from None
            if not math.isfinite(x):
                raise InputError(f"must be finite, got {x!r}", field=name)
            return x

        if num("capacity_Wh") <= 0.0:
            raise InputError(f"must be > 0, got {self.capacity_Wh!r}", field="capacity_Wh")
        for name in ("charge_efficiency", "discharge_efficiency"):
            x = num(name)
            if not 0.0 < x <= 1.0:
                raise InputError(f"must be in (0, 1], got {x!r}", field=name)
        lo, hi = num("soc_min"), num("soc_max")
        if lo < 0.0:
            raise InputError(f"must be >= 0, got {lo!r}", field="soc_min")
        if hi > 1.0:
            raise InputError(f"must be <= 1, got {hi!r}", field="soc_max")
        if lo >= hi:
            raise InputError(f"soc_min ({lo!r}) must be below soc_max ({hi!r})", field="soc_min")
        sd = num("self_discharge_per_day")
        if not 0.0 <= sd < 1.0:
            raise InputError(f"must be in [0, 1), got {sd!r}", field="self_discharge_per_day")
        rng = self.operating_range_C
        try:
            t_lo, t_hi = (float(t) for t in rng)
        except (TypeError, ValueError):
            raise InputError(
                f"must be a (low, high) pair in C, got {rng!r}", field="operating_range_C"
            ) from None
        if not (math.isfinite(t_lo) and math.isfinite(t_hi) and t_lo < t_hi):
            raise InputError(
                f"must be finite with low < high, got {rng!r}", field="operating_range_C"
            )


@dataclass(frozen=True)
class BatteryResult:
    """Output of :func:`integrate_soc`.

    State arrays have ``n_t + 1`` entries (index 0 is the initial state, entry
    ``k + 1`` the state at the end of step ``k``); flow arrays have ``n_t``
    entries (energy per step, all >= 0).

    Attributes
    ----------
    step_h : float
        Time step [h].
    soc : ndarray, shape (n_t + 1,)
        State of charge [-].
    stored_Wh : ndarray, shape (n_t + 1,)
        Stored energy [Wh] (``soc x capacity``).
    energy_in_Wh : ndarray, shape (n_t,)
        Energy taken from the bus to charge [Wh].
    energy_out_Wh : ndarray, shape (n_t,)
        Energy delivered to the bus on discharge [Wh].
    losses_Wh : ndarray, shape (n_t,)
        Charge plus discharge conversion losses [Wh].
    self_discharge_Wh : ndarray, shape (n_t,)
        Self-discharge [Wh].
    spilled_Wh : ndarray, shape (n_t,)
        Surplus bus energy not taken because the battery was full [Wh].
    unserved_Wh : ndarray, shape (n_t,)
        Load energy not delivered because the battery hit ``soc_min`` [Wh].
    bus_voltage_V : ndarray, shape (n_t,)
        Loaded bus voltage during the step [V]: at the start-of-step SOC, with
        the current that moves the store at the step's rate (drawn energy on
        discharge, stored energy on charge; see :func:`discharge_current_A`).
    out_of_range : ndarray of bool, shape (n_t,), or None
        The battery temperature was outside ``operating_range_C`` (only when a
        temperature was given).
    """

    step_h: float
    soc: NDArray[np.float64]
    stored_Wh: NDArray[np.float64]
    energy_in_Wh: NDArray[np.float64]
    energy_out_Wh: NDArray[np.float64]
    losses_Wh: NDArray[np.float64]
    self_discharge_Wh: NDArray[np.float64]
    spilled_Wh: NDArray[np.float64]
    unserved_Wh: NDArray[np.float64]
    bus_voltage_V: NDArray[np.float64]
    out_of_range: NDArray[np.bool_] | None = None

    def totals(self) -> dict[str, float]:
        """Sums of the flow arrays [Wh] and the change in stored energy [Wh]."""
        names = (
            "energy_in_Wh",
            "energy_out_Wh",
            "losses_Wh",
            "self_discharge_Wh",
            "spilled_Wh",
            "unserved_Wh",
        )
        out = {n: math.fsum(getattr(self, n)) for n in names}
        out["delta_stored_Wh"] = float(self.stored_Wh[-1] - self.stored_Wh[0])
        return out


def battery_step(
    e_Wh: float,
    net_Wh: float,
    e_min_Wh: float,
    e_max_Wh: float,
    eta_c: float,
    eta_d: float,
    sd_frac: float,
) -> tuple[float, float, float, float, float, float, float, float]:
    """One energy-counting step of the battery (scalar; the rule of :func:`integrate_soc`).

    Parameters
    ----------
    e_Wh : float [Wh]
        Stored energy at the start of the step.
    net_Wh : float [Wh]
        Net bus energy over the step (surplus > 0, deficit < 0).
    e_min_Wh, e_max_Wh : float [Wh]
        Floor and ceiling of the stored energy.
    eta_c, eta_d : float [-]
        Charge and discharge efficiencies.
    sd_frac : float [-]
        Fraction of the stored energy self-discharged over the step.

    Returns
    -------
    tuple of float [Wh]
        ``(e_end, self_discharge, energy_in, energy_out, losses, spilled,
        unserved, moved)``; ``moved`` is the store's change from the flow
        (stored > 0, drawn < 0).
    """
    sd = min(e_Wh * sd_frac, max(e_Wh - e_min_Wh, 0.0))
    e = e_Wh - sd
    if net_Wh > 0.0:
        put = min(eta_c * net_Wh, max(e_max_Wh - e, 0.0))
        taken = put / eta_c
        return e + put, sd, taken, 0.0, taken - put, max(net_Wh - taken, 0.0), 0.0, put
    if net_Wh < 0.0:
        demand = -net_Wh
        draw = min(demand / eta_d, max(e - e_min_Wh, 0.0))
        delivered = draw * eta_d
        unserved = max(demand - delivered, 0.0)
        return e - draw, sd, 0.0, delivered, draw - delivered, 0.0, unserved, -draw
    return e, sd, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


def self_discharge_fraction(params: BatteryParameters, step_h: float) -> float:
    """Fraction of the stored energy lost to self-discharge over one step [-]."""
    return 1.0 - (1.0 - float(params.self_discharge_per_day)) ** (step_h / 24.0)


def loaded_bus_voltage_V(
    soc_start: ArrayLike, moved_Wh: ArrayLike, step_h: float
) -> NDArray[np.float64]:
    """Loaded bus voltage per step from the start SOC and the energy moved.

    Parameters
    ----------
    soc_start : (n_t,) float [-]
        SOC at the start of each step.
    moved_Wh : (n_t,) float [Wh]
        Energy into (> 0) or out of (< 0) the store over each step.
    step_h : float [h]

    Returns
    -------
    (n_t,) float [V]
    """
    soc = np.clip(np.asarray(soc_start, dtype=float), 0.0, 1.0)
    if soc.size == 0:
        return np.zeros(0)
    current = discharge_current_A(soc, -np.asarray(moved_Wh, dtype=float) / step_h)
    return np.asarray(bus_voltage_V(soc, current), dtype=float)


def integrate_soc(
    net_power_W: ArrayLike,
    step_h: float,
    params: BatteryParameters | None = None,
    soc0: float = 1.0,
    temperature_C: ArrayLike | None = None,
) -> BatteryResult:
    """Energy-counting state of charge for a net bus power series.

    Each step, in order: self-discharge (``stored x (1 - (1 - r)^(dt / 24 h))``,
    never below the floor), then the flow. Positive net power ``P`` (surplus at
    the bus) stores ``min(eta_c P dt, room)``; the bus energy not taken is
    spilled. Negative ``P`` (deficit) draws ``min(|P| dt / eta_d, available)``
    and delivers ``eta_d x`` that; the rest of the load is unserved.
    By construction, per step,
    ``eta_c energy_in - energy_out / eta_d - self_discharge = delta stored``.

    Parameters
    ----------
    net_power_W : array_like, shape (n_t,)
        Net power at the bus [W] (generation minus load), held over each step.
    step_h : float
        Step length [h].
    params : BatteryParameters, optional
        Defaults to ``BatteryParameters()``.
    soc0 : float, optional
        Initial state of charge [-], in ``[soc_min, soc_max]``.
    temperature_C : array_like, shape (n_t,) or scalar, optional
        Battery temperature [C] over each step: below ``charge_min_C`` the
        surplus is spilled instead of stored; steps outside the operating
        range are flagged in ``out_of_range``.

    Returns
    -------
    BatteryResult
        State arrays of shape (n_t + 1,), flows of shape (n_t,).

    Raises
    ------
    InputError
        Non-1-D or non-finite power, non-positive step, ``soc0`` out of range.
    """
    p = params if params is not None else BatteryParameters()
    power = np.asarray(net_power_W, dtype=float)
    if power.ndim != 1:
        raise InputError(f"must be 1-D, got shape {power.shape}", field="net_power_W")
    if not np.all(np.isfinite(power)):
        raise InputError("must be finite", field="net_power_W")
    dt = float(step_h)
    if not (math.isfinite(dt) and dt > 0.0):
        raise InputError(f"must be a finite number > 0, got {step_h!r}", field="step_h")
    s0 = float(soc0)
    if not (math.isfinite(s0) and p.soc_min <= s0 <= p.soc_max):
        raise InputError(
            f"must be in [soc_min, soc_max] = [{p.soc_min}, {p.soc_max}], got {soc0!r}",
            field="soc0",
        )

    cap = float(p.capacity_Wh)
    e_min, e_max = p.soc_min * cap, p.soc_max * cap
    eta_c, eta_d = float(p.charge_efficiency), float(p.discharge_efficiency)
    sd_frac = self_discharge_fraction(p, dt)
    n = power.size
    pdt = (power * dt).tolist()
    out_of_range = None
    cold = [False] * n
    if temperature_C is not None:
        temp = np.broadcast_to(np.asarray(temperature_C, dtype=float), power.shape)
        if not np.all(np.isfinite(temp)):
            raise InputError("must be finite", field="temperature_C")
        lo_C, hi_C = p.operating_range_C
        out_of_range = (temp < lo_C) | (temp > hi_C)
        if p.charge_min_C is not None:
            cold = (temp < p.charge_min_C).tolist()

    stored = np.empty(n + 1)
    e_in = np.zeros(n)
    e_out = np.zeros(n)
    loss = np.zeros(n)
    sdis = np.zeros(n)
    spill = np.zeros(n)
    unserved = np.zeros(n)
    moved = np.zeros(n)  # energy moved in (+, stored) or out (-, drawn) of the store

    e = s0 * cap
    stored[0] = e
    for k, x in enumerate(pdt):
        top = min(e, e_max) if cold[k] else e_max  # no charging while too cold
        e, sdis[k], e_in[k], e_out[k], loss[k], spill[k], unserved[k], moved[k] = battery_step(
            e, x, e_min, top, eta_c, eta_d, sd_frac
        )
        stored[k + 1] = e

    soc = stored / cap
    vbus = loaded_bus_voltage_V(soc[:-1], moved, dt)
    return BatteryResult(
        step_h=dt,
        soc=soc,
        stored_Wh=stored,
        energy_in_Wh=e_in,
        energy_out_Wh=e_out,
        losses_Wh=loss,
        self_discharge_Wh=sdis,
        spilled_Wh=spill,
        unserved_Wh=unserved,
        bus_voltage_V=vbus,
        out_of_range=out_of_range,
    )


def constant_load_analysis(
    night_hours: float,
    min_soc: float = SOC_FLOOR,
    params: BatteryParameters | None = None,
    loads: dict[str, float] | None = None,
    pv_power_W: ArrayLike | None = None,
    step_h: float = 0.25,
) -> dict[str, Any]:
    """The paper's constant-load night runtime and day recharge analysis.

    The battery starts the night full (``soc_max``) and discharges at a
    constant rate ``night_load_W / eta_d``; the night is feasible if the
    runtime to ``min_soc`` covers it. Self-discharge is neglected here (as in
    the paper; ~0.5 Wh/h against a ~21 W draw).

    Parameters
    ----------
    night_hours : float
        Length of the lunar night [h] (paper: 328 h; half a synodic month
        is ~354 h).
    min_soc : float, optional
        Minimum allowed state of charge [-] (ConOps 0.30; the 24 V bus limit
        is ~0.08).
    params : BatteryParameters, optional
        Defaults to ``BatteryParameters()``.
    loads : dict, optional
        ``night_load_W`` and ``day_load_W`` at the bus, margin included [W];
        defaults to :func:`lusee_sim.loads.constant_loads`.
    pv_power_W : array_like, shape (n_t,), optional
        PV power at the bus over the lunar day [W], starting at the time
        charging can begin (dawn), one value per ``step_h``.
    step_h : float, optional
        Step of ``pv_power_W`` [h].

    Returns
    -------
    dict
        ``night_length_h`` [h], ``night_load_W``, ``day_load_W`` [W],
        ``battery_draw_W`` (``night_load_W / eta_d``) [W], ``min_soc`` [-],
        ``usable_energy_Wh`` (``capacity x (soc_max - min_soc)``) [Wh],
        ``runtime_h_to_min_soc`` [h], ``continuous_night_feasible`` (bool),
        ``night_energy_needed_Wh`` (``draw x night``) [Wh],
        ``soc_at_dawn`` [-] (``max(min_soc, soc_max - draw x night / capacity)``:
        a short night ends above the floor, a long one is duty-cycled down to
        it), ``bus_voltage_at_min_soc_V`` [V] (loaded, night draw),
        ``recharge_h`` [h] (time from the start of ``pv_power_W`` until the
        battery, charged by ``PV - day_load`` from ``soc_at_dawn``, reaches
        ``soc_max``; ``inf`` if it never does; ``None`` without PV),
        ``charging_h`` [h] (hours with surplus power up to then; ``None``
        without PV), ``soc_end_of_day`` [-] (``None`` without PV), and
        ``runtime_curve``: a callable ``min_soc array -> DataFrame`` with
        columns ``min_soc``, ``runtime_h``, ``bus_voltage_V`` (loaded at the
        night draw) and ``ocv_V`` (the paper's runtime figure).
    """
    p = params if params is not None else BatteryParameters()
    ld = loads if loads is not None else constant_loads()
    night = float(night_hours)
    if not (math.isfinite(night) and night > 0.0):
        raise InputError(f"must be a finite number > 0, got {night_hours!r}", field="night_hours")
    ms = float(min_soc)
    if not (math.isfinite(ms) and p.soc_min <= ms < p.soc_max):
        raise InputError(
            f"must be in [soc_min, soc_max) = [{p.soc_min}, {p.soc_max}), got {min_soc!r}",
            field="min_soc",
        )
    for key in ("night_load_W", "day_load_W"):
        if key not in ld:
            raise InputError("missing key", source="loads", field=key)
        val = float(ld[key])
        if not (math.isfinite(val) and val >= 0.0):
            raise InputError(f"must be finite and >= 0, got {val!r}", source="loads", field=key)
    night_load_W = float(ld["night_load_W"])
    day_load_W = float(ld["day_load_W"])
    cap = float(p.capacity_Wh)
    draw_W = night_load_W / p.discharge_efficiency

    def runtime_h(soc_floor: NDArray[np.float64]) -> NDArray[np.float64]:
        usable = cap * (p.soc_max - np.asarray(soc_floor, dtype=float))
        if draw_W == 0.0:
            return np.full(usable.shape, np.inf)
        return usable / draw_W

    usable_Wh = cap * (p.soc_max - ms)
    runtime = float(runtime_h(np.asarray(ms)))
    need_Wh = draw_W * night
    soc_dawn = max(ms, p.soc_max - need_Wh / cap)

    def bus_at(soc: NDArray[np.float64]) -> NDArray[np.float64]:
        cur = discharge_current_A(soc, np.full(soc.shape, draw_W))
        return np.asarray(bus_voltage_V(soc, cur), dtype=float)

    def runtime_curve(min_soc_values: ArrayLike) -> pd.DataFrame:
        """Runtime to ``min_soc`` and bus voltage there, for the paper's figure.

        Parameters
        ----------
        min_soc_values : array_like, shape (m,)
            Minimum SOC values [-], in [0, soc_max].

        Returns
        -------
        pandas.DataFrame, shape (m, 4)
            ``min_soc`` [-], ``runtime_h`` [h], ``bus_voltage_V`` [V] (loaded
            at the night battery draw), ``ocv_V`` [V].
        """
        s = np.atleast_1d(_soc_array(min_soc_values, "min_soc")).astype(float)
        if s.ndim != 1 or np.any(s > p.soc_max):
            raise InputError("must be 1-D and <= soc_max", field="min_soc")
        return pd.DataFrame(
            {
                "min_soc": s,
                "runtime_h": runtime_h(s),
                "bus_voltage_V": bus_at(s),
                "ocv_V": np.asarray(ocv_V(s), dtype=float),
            }
        )

    out: dict[str, Any] = {
        "night_length_h": night,
        "night_load_W": night_load_W,
        "day_load_W": day_load_W,
        "battery_draw_W": draw_W,
        "min_soc": ms,
        "usable_energy_Wh": usable_Wh,
        "runtime_h_to_min_soc": runtime,
        "continuous_night_feasible": bool(runtime >= night),
        "night_energy_needed_Wh": need_Wh,
        "soc_at_dawn": soc_dawn,
        "bus_voltage_at_min_soc_V": float(bus_at(np.asarray(ms))),
        "recharge_h": None,
        "charging_h": None,
        "soc_end_of_day": None,
        "runtime_curve": runtime_curve,
    }
    if pv_power_W is not None:
        pv = np.asarray(pv_power_W, dtype=float)
        if pv.ndim != 1 or not np.all(np.isfinite(pv)):
            raise InputError("must be a finite 1-D series", field="pv_power_W")
        net = pv - day_load_W
        res = integrate_soc(net, step_h, p, soc0=soc_dawn)
        full = np.flatnonzero(res.stored_Wh[1:] >= p.soc_max * cap * (1.0 - 1e-12))
        if full.size:
            k = int(full[0])
            out["recharge_h"] = (k + 1) * res.step_h
            out["charging_h"] = float(np.count_nonzero(net[: k + 1] > 0.0)) * res.step_h
        else:
            out["recharge_h"] = math.inf
            out["charging_h"] = float(np.count_nonzero(net > 0.0)) * res.step_h
        out["soc_end_of_day"] = float(res.soc[-1])
    return out
