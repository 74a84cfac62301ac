"""Battery thermal node: heat capacity, conductance to the enclosure, a thermostat heater.

The battery (50 kg of the instrument's 128 kg, design brief) is one
isothermal node coupled to the enclosure (:mod:`lusee_sim.thermal`) through a
conductance ``G``::

    C dT/dt = P_heater + P_diss - G (T - T_enc)

with ``P_diss`` its internal dissipation (``I**2 R`` or a given loss) and the
heater switched by a thermostat with hysteresis: on when ``T`` falls to
``heater_on_C``, off when it rises to ``heater_off_C``, only while enabled
(e.g. in Powersave). Within a step the inputs are constant and the solution
is the exact exponential relaxation toward ``T_eq = T_enc + (P_h + P_d) / G``
with time constant ``tau = C / G``; a thermostat switch inside a step is
placed at its exact time, so the result does not depend on the step size
(as :func:`lusee_sim.thermal.enclosure_temperature_C`). Out-of-range time (below
``min_C`` or above ``max_C``) is measured exactly inside each exponential
segment.

Defaults (:class:`BatteryThermalParameters`): heat capacity 50 kg x
1000 J kg-1 K-1 (Li-ion cells measure 0.8-1.1 J g-1 K-1, Maleki et al. 1999
[1]_); conductance 0.5 W/K, a placeholder for a battery on isolating mounts
inside the enclosure (tau = 27.8 h); heater 8 W, on below 0 C and off above
5 C, so with the enclosure at its 0 W night equilibrium (-10 C,
:mod:`lusee_sim.thermal`) the heater can hold ``-10 + 8 / 0.5 = +6 C`` and cycles;
operating range -5 to 30 C (the paper).

References
----------
.. [1] Maleki, H., Al Hallaj, S., Selman, J. R., Dinwiddie, R. B., Wang, H.
   (1999), "Thermal properties of lithium-ion battery and components",
   J. Electrochem. Soc. 146(3), 947-954. https://doi.org/10.1149/1.1391704
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError

__all__ = [
    "BatteryThermalParameters",
    "BatteryThermalResult",
    "OutOfRange",
    "RangeTracker",
    "battery_temperature",
    "battery_thermal_step",
]


@dataclass(frozen=True)
class BatteryThermalParameters:
    """Battery thermal node and its heater.

    Parameters
    ----------
    heat_capacity_J_K : float [J/K]
        > 0. Default 50 000 (50 kg x 1.0 J g-1 K-1 [1]_).
    conductance_W_K : float [W/K]
        To the enclosure, > 0. Default 0.5 (placeholder, see the module notes).
    heater_power_W : float [W]
        >= 0. Default 8.0.
    heater_on_C, heater_off_C : float [C]
        Thermostat: on at or below ``heater_on_C``, off at or above
        ``heater_off_C`` (``heater_on_C < heater_off_C``). Defaults 0 and 5 C.
    min_C, max_C : float [C]
        Operating range. Defaults -5 and 30 C (the paper).
    """

    heat_capacity_J_K: float = 50_000.0
    conductance_W_K: float = 0.5
    heater_power_W: float = 8.0
    heater_on_C: float = 0.0
    heater_off_C: float = 5.0
    min_C: float = -5.0
    max_C: float = 30.0

    def __post_init__(self) -> None:
        for name in ("heat_capacity_J_K", "conductance_W_K"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise InputError(f"expected a finite value > 0, got {v!r}", field=name)
        if not (math.isfinite(self.heater_power_W) and self.heater_power_W >= 0.0):
            raise InputError("expected a finite value >= 0", field="heater_power_W")
        if not (self.heater_on_C < self.heater_off_C):
            raise InputError("expected heater_on_C < heater_off_C", field="heater_off_C")
        if not (self.min_C < self.max_C):
            raise InputError("expected min_C < max_C", field="max_C")

    @property
    def time_constant_s(self) -> float:
        """``C / G`` [s]."""
        return self.heat_capacity_J_K / self.conductance_W_K


@dataclass(frozen=True)
class OutOfRange:
    """One stretch outside the operating range.

    Attributes
    ----------
    reason : {"below_min", "above_max"}
    start_s, end_s : float [s]
        From the start of the series (exact crossing times).
    start_step, end_step : int
        Steps in which it starts and ends.
    duration_h : float [h]
    extreme_C : float [C]
        Lowest (below) or highest (above) temperature reached.
    """

    reason: str
    start_s: float
    end_s: float
    start_step: int
    end_step: int
    duration_h: float
    extreme_C: float


@dataclass(frozen=True)
class BatteryThermalResult:
    """Battery temperature, heater and heat flows.

    Attributes
    ----------
    temperature_C : (n_t + 1,) float [C]
        At the start of each step and the end of the last.
    heater_power_W : (n_t,) float [W]
        Mean heater power over each step (on-time fraction x power).
    heater_on_end : (n_t,) bool
        Thermostat state at the end of each step.
    heater_Wh, dissipation_Wh, conducted_Wh : float [Wh]
        Heater energy, internal dissipation, heat conducted to the enclosure.
    stored_Wh : float [Wh]
        ``C (T_end - T_0)``; equals heater + dissipation - conducted.
    hours_below_min_h, hours_above_max_h : float [h]
    out_of_range : list of OutOfRange
        Each stretch, when and why.
    """

    temperature_C: NDArray[np.float64]
    heater_power_W: NDArray[np.float64]
    heater_on_end: NDArray[np.bool_]
    heater_Wh: float
    dissipation_Wh: float
    conducted_Wh: float
    stored_Wh: float
    hours_below_min_h: float
    hours_above_max_h: float
    out_of_range: list[OutOfRange]


def _per_step(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise InputError(f"expected a finite scalar or ({n},) values", field=name)
    return a


def _time_to_reach(t0: float, t_eq: float, target: float, tau: float) -> float:
    """Time for ``T = t_eq + (t0 - t_eq) exp(-t / tau)`` to reach ``target`` (inf if never)."""
    if t0 == target:
        return 0.0
    a, b = t0 - t_eq, target - t_eq
    if a == 0.0 or b == 0.0 or (a > 0) != (b > 0) or abs(b) > abs(a):
        return math.inf
    return tau * math.log(a / b)


class RangeTracker:
    """Out-of-range stretches of a temperature made of exponential segments, exact in time.

    Feed it every segment in order (:meth:`track`), then :meth:`close`.

    Parameters
    ----------
    min_C, max_C : float [C]
        The operating range.
    tau_s : float [s]
        Time constant of the segments.
    """

    def __init__(self, min_C: float, max_C: float, tau_s: float) -> None:
        self.min_C, self.max_C, self.tau_s = float(min_C), float(max_C), float(tau_s)
        self.below_s = 0.0
        self.above_s = 0.0
        self.stretches: list[OutOfRange] = []
        self._open: dict | None = None

    def track(
        self, t_start_s: float, t_a: float, t_b: float, t_eq: float, dt_s: float, step: int
    ) -> None:
        """One monotone segment from ``t_a`` to ``t_b`` [C] relaxing toward ``t_eq`` [C]
        over ``dt_s`` [s] from ``t_start_s`` [s], in step ``step``."""
        if self.min_C <= t_a <= self.max_C and self.min_C <= t_b <= self.max_C:
            if self._open is not None:
                self._close()
            return
        for reason, lim in (("below_min", self.min_C), ("above_max", self.max_C)):
            below = reason == "below_min"
            a_out = t_a < lim if below else t_a > lim
            b_out = t_b < lim if below else t_b > lim
            if not (a_out or b_out):
                continue
            cross = min(_time_to_reach(t_a, t_eq, lim, self.tau_s), dt_s)
            if a_out and b_out:
                s0, s1 = 0.0, dt_s
            elif a_out:
                s0, s1 = 0.0, cross
            else:
                s0, s1 = cross, dt_s
            if below:
                self.below_s += s1 - s0
            else:
                self.above_s += s1 - s0
            extreme = min(t_a, t_b) if below else max(t_a, t_b)
            cur = self._open
            if cur is None or cur["reason"] != reason:
                if cur is not None:
                    self._close()
                cur = self._open = {
                    "reason": reason,
                    "start_s": t_start_s + s0,
                    "start_step": step,
                    "extreme": extreme,
                }
            else:
                cur["extreme"] = (
                    min(cur["extreme"], extreme) if below else max(cur["extreme"], extreme)
                )
            cur["end_s"], cur["end_step"] = t_start_s + s1, step
            if s1 < dt_s or not b_out:  # it ended inside this segment
                self._close()

    def _close(self) -> None:
        cur = self._open
        if cur is not None:
            self.stretches.append(
                OutOfRange(
                    cur["reason"],
                    cur["start_s"],
                    cur["end_s"],
                    cur["start_step"],
                    cur["end_step"],
                    (cur["end_s"] - cur["start_s"]) / 3600.0,
                    cur["extreme"],
                )
            )
            self._open = None

    def close(self) -> list[OutOfRange]:
        """Close an open stretch; every stretch so far."""
        self._close()
        return self.stretches


def battery_thermal_step(
    temperature_C: float,
    heater_on: bool,
    enclosure_C: float,
    dissipation_W: float,
    heater_enabled: bool,
    step_s: float,
    params: BatteryThermalParameters,
) -> tuple[float, bool, float, list[tuple[float, float, float, float, float]]]:
    """One step of the battery node (the per-step kernel of :func:`battery_temperature`).

    Parameters
    ----------
    temperature_C : float [C]
        Battery temperature at the step's start.
    heater_on : bool
        Thermostat state at the step's start.
    enclosure_C : float [C]
        Enclosure temperature held over the step.
    dissipation_W : float [W]
        Internal loss power held over the step.
    heater_enabled : bool
        Whether the thermostat may switch the heater on in this step.
    step_s : float [s]
    params : BatteryThermalParameters

    Returns
    -------
    temperature_C : float [C]
        At the step's end.
    heater_on : bool
        Thermostat state at the step's end.
    on_time_s : float [s]
        Time the heater was on within the step.
    segments : list of (heater_W, t_start_C, t_end_C, t_eq_C, duration_s)
        The exponential segments between thermostat switches.
    """
    pr = params
    tau, g = pr.time_constant_s, pr.conductance_W_K
    cycling = heater_enabled and pr.heater_power_W > 0.0
    on = bool(heater_on) and heater_enabled
    temp = float(temperature_C)
    left = float(step_s)
    on_time = 0.0
    segments: list[tuple[float, float, float, float, float]] = []
    while left > 0.0:
        p_h = pr.heater_power_W if on else 0.0
        t_eq = enclosure_C + (p_h + dissipation_W) / g
        if cycling:  # time to the next thermostat switch inside this step
            target = pr.heater_off_C if on else pr.heater_on_C
            if (on and temp >= target) or (not on and temp <= target):
                on = not on
                continue
            dt = min(_time_to_reach(temp, t_eq, target, tau), left)
        else:
            dt = left
        t_new = t_eq + (temp - t_eq) * math.exp(-dt / tau)
        segments.append((p_h, temp, t_new, t_eq, dt))
        on_time += dt if on else 0.0
        temp = t_new
        left -= dt
        if cycling and left > 0.0:
            on = not on  # the segment ended on a switch
    return temp, on, on_time, segments


def battery_temperature(
    enclosure_temperature_C: ArrayLike,
    step_s: float,
    params: BatteryThermalParameters = BatteryThermalParameters(),
    *,
    dissipation_W: ArrayLike = 0.0,
    current_A: ArrayLike | None = None,
    resistance_ohm: ArrayLike | None = None,
    heater_enabled: ArrayLike = True,
    t0_C: float | None = None,
    heater_on0: bool | None = None,
) -> BatteryThermalResult:
    """Battery temperature over time, exact per step (exponential segments).

    Parameters
    ----------
    enclosure_temperature_C : (n_t,) float [C]
        Enclosure temperature held over each step (e.g. the first ``n_t``
        values of :func:`lusee_sim.thermal.enclosure_temperature_C`).
    step_s : float [s]
        Step length, > 0.
    params : BatteryThermalParameters
    dissipation_W : float or (n_t,) float [W]
        Internal loss power, >= 0 (added to ``I**2 R`` when both are given).
    current_A, resistance_ohm : (n_t,) float [A], [ohm], optional
        Battery current and internal resistance (e.g.
        :func:`lusee_sim.battery.internal_resistance_ohm` of the SOC) for
        ``I**2 R``.
    heater_enabled : bool or (n_t,) bool
        Whether the thermostat may switch the heater on (e.g. Powersave).
    t0_C : float [C], optional
        Initial temperature; default the first enclosure temperature.
    heater_on0 : bool, optional
        Initial heater state; default on if ``t0_C <= heater_on_C``.

    Returns
    -------
    BatteryThermalResult
    """
    t_enc = np.asarray(enclosure_temperature_C, dtype=float).ravel()
    n = t_enc.size
    if n < 1 or not np.all(np.isfinite(t_enc)):
        raise InputError("expected finite temperatures", field="enclosure_temperature_C")
    if not (math.isfinite(step_s) and step_s > 0.0):
        raise InputError("expected a positive step", field="step_s")
    p_d = _per_step("dissipation_W", dissipation_W, n)
    if current_A is not None or resistance_ohm is not None:
        if current_A is None or resistance_ohm is None:
            raise InputError("give both current_A and resistance_ohm", field="current_A")
        i = _per_step("current_A", current_A, n)
        r = _per_step("resistance_ohm", resistance_ohm, n)
        if np.any(r < 0.0):
            raise InputError("expected resistances >= 0", field="resistance_ohm")
        p_d = p_d + i * i * r
    if np.any(p_d < 0.0):
        raise InputError("expected dissipation >= 0", field="dissipation_W")
    enabled = np.broadcast_to(np.asarray(heater_enabled, dtype=bool), (n,))
    pr = params
    tau, c = pr.time_constant_s, pr.heat_capacity_J_K
    temp = float(t_enc[0]) if t0_C is None else float(t0_C)
    on = (temp <= pr.heater_on_C) if heater_on0 is None else bool(heater_on0)
    out_t = np.empty(n + 1)
    out_t[0] = temp
    heater_w = np.zeros(n)
    on_end = np.zeros(n, dtype=bool)
    heater_j = diss_j = cond_j = 0.0
    tracker = RangeTracker(pr.min_C, pr.max_C, tau)

    for k in range(n):
        t_clock = k * step_s
        temp, on, on_time, segments = battery_thermal_step(
            temp, on, float(t_enc[k]), float(p_d[k]), bool(enabled[k]), step_s, pr
        )
        for p_h, t_a, t_b, t_eq, dt in segments:
            # energy over the segment: conducted = integral of G (T - T_enc)
            heater_j += p_h * dt
            diss_j += p_d[k] * dt
            cond_j += (p_h + p_d[k]) * dt + c * (t_a - t_b)
            tracker.track(t_clock, t_a, t_b, t_eq, dt, k)
            t_clock += dt
        out_t[k + 1] = temp
        heater_w[k] = pr.heater_power_W * on_time / step_s
        on_end[k] = on
    stretches = tracker.close()
    return BatteryThermalResult(
        temperature_C=out_t,
        heater_power_W=heater_w,
        heater_on_end=on_end,
        heater_Wh=heater_j / 3600.0,
        dissipation_Wh=diss_j / 3600.0,
        conducted_Wh=cond_j / 3600.0,
        stored_Wh=c * (out_t[-1] - out_t[0]) / 3600.0,
        hours_below_min_h=tracker.below_s / 3600.0,
        hours_above_max_h=tracker.above_s / 3600.0,
        out_of_range=stretches,
    )
