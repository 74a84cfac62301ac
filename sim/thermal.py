"""Lumped enclosure thermal model and onboard data volume.

Enclosure temperature relaxes toward an equilibrium set by the internal
power, with one time constant (DESIGN: about 5000 s). The equilibria come from
the team's model: by day (radiator thermal switch closed) internal power
{0, 10, 20, 40} W gives {10, 20, 30, 50} C; by night (switch open)
{0, 10, 20, 30} W gives {-10, 5, 10, 15} C; linear interpolation between the
points and linear extrapolation beyond the last two. The update over a step is
the exact solution of ``dT/dt = (T_eq - T) / tau`` for an equilibrium held
constant over the step, so the result does not depend on the step size for
piecewise-constant power.

Data volume: the SSD fills at the spectrometer rate while it runs plus the
housekeeping rate, and empties at the downlink rate during relay passes,
between 0 and its capacity; what does not fit is counted as lost.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError

__all__ = [
    "DataRates",
    "DataVolumeResult",
    "EnclosureThermal",
    "data_volume",
    "enclosure_temperature_C",
    "storage_step",
]


def _interp_extrap(x: NDArray[np.float64], xp: NDArray[np.float64], fp: NDArray[np.float64]):
    y = np.interp(x, xp, fp)
    hi = x > xp[-1]
    slope = (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    return np.where(hi, fp[-1] + slope * (x - xp[-1]), y)


@dataclass(frozen=True)
class EnclosureThermal:
    """Equilibrium tables and time constant of the lumped enclosure model.

    Attributes
    ----------
    day_power_W, day_temperature_C : tuple of float
        Equilibrium points with the radiator switch closed (day).
    night_power_W, night_temperature_C : tuple of float
        Equilibrium points with the switch open (night).
    time_constant_s : float [s]
    """

    day_power_W: tuple[float, ...] = (0.0, 10.0, 20.0, 40.0)
    day_temperature_C: tuple[float, ...] = (10.0, 20.0, 30.0, 50.0)
    night_power_W: tuple[float, ...] = (0.0, 10.0, 20.0, 30.0)
    night_temperature_C: tuple[float, ...] = (-10.0, 5.0, 10.0, 15.0)
    time_constant_s: float = 5000.0

    def __post_init__(self) -> None:
        for name in ("day", "night"):
            p = np.asarray(getattr(self, f"{name}_power_W"), dtype=float)
            t = np.asarray(getattr(self, f"{name}_temperature_C"), dtype=float)
            if p.shape != t.shape or p.size < 2:
                raise InputError(
                    "expected at least two (power, temperature) points of equal count",
                    field=f"{name}_power_W",
                )
            if not (np.all(np.isfinite(p)) and np.all(np.diff(p) > 0)):
                raise InputError("powers must be finite and increasing", field=f"{name}_power_W")
        if not (np.isfinite(self.time_constant_s) and self.time_constant_s > 0):
            raise InputError("expected a positive time constant", field="time_constant_s")

    def equilibrium_at_C(self, power_W: float, day: bool) -> float:
        """:meth:`equilibrium_C` for one power and phase, as a float (for step loops)."""
        xp, fp = (
            (self.day_power_W, self.day_temperature_C)
            if day
            else (self.night_power_W, self.night_temperature_C)
        )
        if power_W > xp[-1]:
            slope = (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
            return float(fp[-1] + slope * (power_W - xp[-1]))
        if power_W <= xp[0]:
            return float(fp[0])
        k = bisect.bisect_right(xp, power_W) - 1  # plain floats: no array per call
        if k >= len(xp) - 1:
            return float(fp[-1])
        w = (power_W - xp[k]) / (xp[k + 1] - xp[k])
        return float(fp[k] + w * (fp[k + 1] - fp[k]))

    def equilibrium_C(self, power_W: ArrayLike, day: ArrayLike) -> NDArray[np.float64]:
        """Equilibrium temperature [C] for internal power [W], day (True) or night."""
        p = np.asarray(power_W, dtype=float)
        d = np.broadcast_to(np.asarray(day, dtype=bool), p.shape)
        t_day = _interp_extrap(p, np.array(self.day_power_W), np.array(self.day_temperature_C))
        t_night = _interp_extrap(
            p, np.array(self.night_power_W), np.array(self.night_temperature_C)
        )
        return np.where(d, t_day, t_night)


def enclosure_temperature_C(
    power_W: ArrayLike,
    day: ArrayLike,
    step_s: float,
    model: EnclosureThermal | None = None,
    t0_C: float | None = None,
) -> NDArray[np.float64]:
    """Enclosure temperature over time from the internal power.

    Parameters
    ----------
    power_W : (n_t,) float [W]
        Internal power dissipated in each step (held over the step).
    day : (n_t,) bool
        Radiator switch closed (day) in each step.
    step_s : float [s]
    model : EnclosureThermal, optional
    t0_C : float, optional [C]
        Temperature at the start; default the equilibrium of the first step.

    Returns
    -------
    (n_t + 1,) float [C]
        Temperature at the start of each step and at the end of the last.
    """
    m = model or EnclosureThermal()
    eq = m.equilibrium_C(power_W, day)
    if not (np.isfinite(step_s) and step_s > 0):
        raise InputError("expected a positive step", field="step_s")
    decay = np.exp(-step_s / m.time_constant_s)
    out = np.empty(eq.size + 1)
    out[0] = eq[0] if t0_C is None else float(t0_C)
    for i, target in enumerate(eq):  # exact exponential update per step
        out[i + 1] = target + (out[i] - target) * decay
    return out


@dataclass(frozen=True)
class DataVolumeResult:
    """Onboard storage over time.

    Attributes
    ----------
    stored_GB : (n_t + 1,) float [GB]
        At the start of each step and the end of the last.
    downlinked_GB, lost_GB : (n_t,) float [GB]
        Sent during each step; not stored because the disk was full.
    """

    stored_GB: NDArray[np.float64]
    downlinked_GB: NDArray[np.float64]
    lost_GB: NDArray[np.float64]


@dataclass(frozen=True)
class DataRates:
    """SSD rates and capacity (DESIGN.md: about 5 kB/s while the spectrometer runs,
    0.1 kB/s housekeeping, about 20 kB/s downlink in a relay pass, a 32 GB SSD).

    Attributes
    ----------
    spectrometer_kB_s, housekeeping_kB_s, downlink_kB_s : float [kB/s]
    capacity_GB, initial_GB : float [GB]
    """

    spectrometer_kB_s: float = 5.0
    housekeeping_kB_s: float = 0.1
    downlink_kB_s: float = 20.0
    capacity_GB: float = 32.0
    initial_GB: float = 0.0


_DATA = DataRates()


def data_volume(
    spectrometer_on: ArrayLike,
    in_pass: ArrayLike,
    step_s: float,
    *,
    spectrometer_kB_s: float = _DATA.spectrometer_kB_s,
    housekeeping_kB_s: float = _DATA.housekeeping_kB_s,
    downlink_kB_s: float = _DATA.downlink_kB_s,
    capacity_GB: float = _DATA.capacity_GB,
    stored0_GB: float = _DATA.initial_GB,
) -> DataVolumeResult:
    """Data on the SSD: produced by the spectrometer and housekeeping, sent in passes.

    Parameters
    ----------
    spectrometer_on, in_pass : (n_t,) bool
    step_s : float [s]
    spectrometer_kB_s, housekeeping_kB_s, downlink_kB_s : float [kB/s]
        DESIGN: about 5, 0.1 and 20 kB/s.
    capacity_GB : float [GB]
    stored0_GB : float [GB]

    Returns
    -------
    DataVolumeResult
        Per step, data in first (clamped at capacity, excess lost), then the
        downlink (at most what is stored). ``stored[-1] - stored[0] ==
        produced - lost - downlinked`` exactly.
    """
    on = np.asarray(spectrometer_on, dtype=bool)
    passes = np.broadcast_to(np.asarray(in_pass, dtype=bool), on.shape)
    if capacity_GB <= 0 or not (0 <= stored0_GB <= capacity_GB):
        raise InputError(
            "expected 0 <= stored0_GB <= capacity_GB, capacity > 0", field="capacity_GB"
        )
    produced = (on * spectrometer_kB_s + housekeeping_kB_s) * step_s / 1e6  # GB
    send = passes * downlink_kB_s * step_s / 1e6
    stored = np.empty(on.size + 1)
    stored[0] = stored0_GB
    down = np.zeros(on.size)
    lost = np.zeros(on.size)
    for i in range(on.size):
        stored[i + 1], down[i], lost[i] = storage_step(
            stored[i], produced[i], send[i], capacity_GB
        )
    return DataVolumeResult(stored_GB=stored, downlinked_GB=down, lost_GB=lost)


def storage_step(
    stored_GB: float, produced_GB: float, send_GB: float, capacity_GB: float
) -> tuple[float, float, float]:
    """One step of the SSD: data in first (excess lost at capacity), then the downlink.

    Returns
    -------
    tuple of float [GB]
        ``(stored_end, downlinked, lost)``.
    """
    s = stored_GB + produced_GB
    lost = max(0.0, s - capacity_GB)
    s -= lost
    down = min(s, send_GB)
    return s - down, down, lost
