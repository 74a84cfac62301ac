"""Transient temperature of each PV panel from its own energy balance.

The paper takes the PV temperature from the regolith; a sun-facing panel in
vacuum is instead set by its own radiative balance and reaches tens of
degrees C within tens of minutes of dawn (design brief, Sun facts). Per unit
panel area, for an isothermal panel (cells, coverglass and substrate at one
temperature ``T``)::

    C dT/dt = alpha E - P_el
              + eps_f sigma (F_fg eps_g T_g**4 + F_fs T_sp**4 - T**4)      front
              + back(T)

with ``E`` the plane-of-array irradiance after incidence losses
(:func:`lusee_sim.iam.iam`), ``alpha`` the solar absorptance, ``P_el`` the
electrical power taken out [W m-2], ``T_g`` the regolith temperature
(:func:`lusee_sim.temperature.lunar_surface_temperature_K`), ``eps_g`` its infrared
emittance, ``T_sp`` the sky (space) temperature and ``C`` the areal heat
capacity [J m-2 K-1]. The back side is one of

* ``"insulated"``: ``back = 0`` (e.g. under a multilayer blanket);
* ``"radiating"``: ``eps_b sigma (F_bg eps_g T_g**4 + F_bs T_sp**4 - T**4)``;
* ``"enclosure"``: ``h_b (T_enc - T)``, a linear conductance [W m-2 K-1] to a
  given enclosure temperature (radiation and conduction lumped).

View factors
------------
A face whose outward normal has elevation ``e`` above the local horizontal
sees an infinite flat ground with ``F_g = (1 - sin e) / 2`` and the sky with
``F_s = (1 + sin e) / 2`` (Howell et al., catalogue configuration of a
tilted plane and an infinite plane [1]_; ``sin e = cos(tilt)``, the
``(1 - cos beta) / 2`` of :func:`lusee_sim.irradiance.ground_view_factor`). The back
face has elevation ``-e``. Assumptions: the regolith is an infinite plane at
one temperature (the lander's own shadow on the ground, the lander's
structure and its infrared are not seen), the ground is grey with emittance
``eps_g`` and its reflection of the panel's and the sky's infrared is
neglected; the panel is isothermal through its thickness and uniform over its
area (shadowed cells of a panel share the panel temperature; call per cell
with per-cell irradiance where that matters).

Integration
-----------
Forcing is taken at the sample times and varies linearly in time between
them. Each interval is split into substeps so that the predicted change per
substep stays below ``max_change_K``; each substep is one exponential
Rosenbrock-Euler step (Hochbruck and Ostermann 2010 [2]_)::

    T+ = T + h phi1(h J) f(t, T) + h**2 phi2(h J) df/dt,
    J = df/dT = -(4 sigma (eps_f + eps_b) T**3 + h_b) / C,

exact for the linearised balance with linearly varying forcing, second order
for the quartic, and stable for any step (``h J <= 0``). The tests check it
against the steady-state closed form and against ``scipy`` ``solve_ivp``
(Radau, rtol 1e-10).

Defaults and sources
--------------------
See :class:`PanelThermalParameters`. With them a sun-facing panel at 1 au
reaches about +33 C with both faces radiating and +92 C with the back
insulated (0.28 of the light extracted as electricity), and its linearised
time constant there is 12-14 min: the design brief's "+35 to +95 C within
tens of minutes of dawn, time constant of order 15 min".

References
----------
.. [1] Howell, J. R., Menguc, M. P., Daun, K., Siegel, R. (2020), *Thermal
   Radiation Heat Transfer*, 7th ed., CRC Press, ch. 4 and appendix C
   (configuration factors). https://doi.org/10.1201/9780429327308
.. [2] Hochbruck, M. and Ostermann, A. (2010), "Exponential integrators",
   Acta Numerica 19, 209-286. https://doi.org/10.1017/S0962492910000048
.. [3] Vasavada, A. R., Bandfield, J. L., Greenhagen, B. T., et al. (2012),
   "Lunar equatorial surface temperatures and regolith properties from the
   Diviner Lunar Radiometer Experiment", J. Geophys. Res. 117, E00H18
   (regolith emissivity 0.95). https://doi.org/10.1029/2011JE003987
.. [4] AZUR SPACE, "30% Triple Junction GaAs Solar Cell, Type 3G30C-Advanced"
   data sheet: solar absorptance about 0.91 and hemispherical emittance
   about 0.85 of the CIC with its AR-coated coverglass (class values; no DOI).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from lusee_sim.temperature import STEFAN_BOLTZMANN_W_M2_K4
from numpy.typing import ArrayLike, NDArray

from lusee_geom.compiled import writable as _writable
from lusee_geom.errors import InputError

__all__ = [
    "BACK_SIDES",
    "PanelThermalParameters",
    "cell_temperature_C",
    "compile_integrator",
    "face_view_factors",
    "panel_steady_temperature_K",
    "panel_temperature_K",
    "panel_time_constant_s",
]

BackSide = Literal["insulated", "radiating", "enclosure"]

#: Allowed back-side couplings.
BACK_SIDES: tuple[str, ...] = ("insulated", "radiating", "enclosure")

_SIGMA = STEFAN_BOLTZMANN_W_M2_K4

ElectricalPower = ArrayLike | Callable[[NDArray[np.float64], int], ArrayLike]


@dataclass(frozen=True)
class PanelThermalParameters:
    """Thermo-optical and thermal parameters of one panel (per unit area).

    Parameters
    ----------
    absorptance : float [-]
        Solar absorptance of the front (cells with coverglass), in (0, 1].
        Default 0.91, the 3G30C CIC class value [4]_.
    emittance_front : float [-]
        Hemispherical infrared emittance of the front, in (0, 1]. Default
        0.85, AR-coated ceria-doped coverglass [4]_.
    emittance_back : float [-]
        Infrared emittance of the back, in [0, 1], used with
        ``back="radiating"``. Default 0.85 (black-painted or CFRP back sheet).
    back : {"insulated", "radiating", "enclosure"}
        Back-side coupling. Default ``"insulated"``: the panels are mounted
        on the faces of the thermally insulated enclosure, and the hot
        (insulated) bound is the conservative one for power.
    back_conductance_W_m2_K : float [W m-2 K-1]
        Conductance of the back to the enclosure, per panel area, used with
        ``back="enclosure"``, >= 0. Default 1.0: a placeholder (through a
        multilayer blanket of effective emittance 0.03 the radiative part is
        about 0.15 W m-2 K-1 near 300 K; bolted standoffs add to it); set it
        from the enclosure's thermal model.
    areal_heat_capacity_J_m2_K : float [J m-2 K-1]
        Heat capacity per panel area, > 0. Default 8000: CICs (140 um Ge,
        100 um coverglass, adhesive: about 0.6 kJ m-2 K-1) on a 3 mm
        aluminium substrate (8.1 kg m-2 x 900 J kg-1 K-1 = 7.3 kJ m-2 K-1);
        it gives the brief's time constant of about 15 min (12-14 min at
        the dawn steady states, :func:`panel_time_constant_s`).
    regolith_emittance : float [-]
        Infrared emittance of the regolith, in (0, 1]. Default 0.95
        (Diviner, Vasavada et al. 2012 [3]_).
    space_temperature_K : float [K]
        Sky temperature, >= 0. Default 3.0 (the cosmic background, 2.7 K;
        negligible either way).

    Raises
    ------
    InputError
        For a value out of range or an unknown ``back`` (naming the field).
    """

    absorptance: float = 0.91
    emittance_front: float = 0.85
    emittance_back: float = 0.85
    back: BackSide = "insulated"
    back_conductance_W_m2_K: float = 1.0
    areal_heat_capacity_J_m2_K: float = 8000.0
    regolith_emittance: float = 0.95
    space_temperature_K: float = 3.0

    def __post_init__(self) -> None:
        if self.back not in BACK_SIDES:
            raise InputError(f"expected one of {BACK_SIDES}, got {self.back!r}", field="back")
        ranges = {
            "absorptance": (0.0, 1.0, False),
            "emittance_front": (0.0, 1.0, False),
            "emittance_back": (0.0, 1.0, True),
            "regolith_emittance": (0.0, 1.0, False),
        }
        for name, (lo, hi, lo_ok) in ranges.items():
            v = getattr(self, name)
            ok = np.isfinite(v) and (v >= lo if lo_ok else v > lo) and v <= hi
            if not ok:
                bracket = "[" if lo_ok else "("
                raise InputError(f"{v!r} outside {bracket}{lo:g}, {hi:g}]", field=name)
        for name in ("back_conductance_W_m2_K", "space_temperature_K"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise InputError(f"expected a finite value >= 0, got {v!r}", field=name)
        c = self.areal_heat_capacity_J_m2_K
        if not (np.isfinite(c) and c > 0.0):
            raise InputError(
                f"expected a finite value > 0, got {c!r}", field="areal_heat_capacity_J_m2_K"
            )

    @property
    def back_emittance_radiating(self) -> float:
        """Back emittance that radiates (0 unless ``back == "radiating"``) [-]."""
        return self.emittance_back if self.back == "radiating" else 0.0

    @property
    def back_conductance(self) -> float:
        """Back conductance in use (0 unless ``back == "enclosure"``) [W m-2 K-1]."""
        return self.back_conductance_W_m2_K if self.back == "enclosure" else 0.0


def face_view_factors(normal_elevation_deg: ArrayLike) -> tuple[NDArray, NDArray]:
    """View factors of a face to an infinite flat ground and to the sky.

    Parameters
    ----------
    normal_elevation_deg : (...) float [deg]
        Elevation of the face's outward normal above the horizontal, in
        [-90, 90]: 90 for an upward top panel, 0 for a vertical side panel.

    Returns
    -------
    ground, sky : (...) float [-]
        ``(1 - sin e) / 2`` and ``(1 + sin e) / 2`` (they sum to 1).
    """
    e = np.asarray(normal_elevation_deg, dtype=float)
    if not np.all(np.isfinite(e)) or np.any(np.abs(e) > 90.0):
        raise InputError("expected elevations in [-90, 90] deg", field="normal_elevation_deg")
    s = np.sin(np.deg2rad(e))
    return (1.0 - s) / 2.0, (1.0 + s) / 2.0


# --------------------------------------------------------------------------- coefficients


@dataclass(frozen=True)
class _Coefficients:
    """Per-panel constants, each (n_p,) or broadcastable to the trailing shape."""

    alpha: NDArray[np.float64]
    rad: NDArray[np.float64]  # sigma (eps_f + eps_b_rad)       [W m-2 K-4]
    h_b: NDArray[np.float64]  # back conductance                [W m-2 K-1]
    cap: NDArray[np.float64]  # areal heat capacity             [J m-2 K-1]
    ground: NDArray[np.float64]  # sigma eps_g (eps_f F_fg + eps_b F_bg) [W m-2 K-4]
    sky_W_m2: NDArray[np.float64]  # sigma T_sp^4 (eps_f F_fs + eps_b F_bs) [W m-2]


def _coefficients(
    params: PanelThermalParameters | Sequence[PanelThermalParameters],
    normal_elevation_deg: ArrayLike,
) -> _Coefficients:
    plist = [params] if isinstance(params, PanelThermalParameters) else list(params)
    if not plist or not all(isinstance(p, PanelThermalParameters) for p in plist):
        raise InputError(
            "expected PanelThermalParameters or a sequence of them (one per panel)",
            field="params",
        )

    def arr(fn: Callable[[PanelThermalParameters], float]) -> NDArray[np.float64]:
        v = np.array([fn(p) for p in plist], dtype=float)
        return v if isinstance(params, Sequence) else v.reshape(())

    eps_f = arr(lambda p: p.emittance_front)
    eps_b = arr(lambda p: p.back_emittance_radiating)
    eps_g = arr(lambda p: p.regolith_emittance)
    t_sp = arr(lambda p: p.space_temperature_K)
    f_fg, f_fs = face_view_factors(normal_elevation_deg)
    f_bg, f_bs = f_fs, f_fg  # the back faces the other way
    return _Coefficients(
        alpha=arr(lambda p: p.absorptance),
        rad=_SIGMA * (eps_f + eps_b),
        h_b=arr(lambda p: p.back_conductance),
        cap=arr(lambda p: p.areal_heat_capacity_J_m2_K),
        ground=_SIGMA * eps_g * (eps_f * f_fg + eps_b * f_bg),
        sky_W_m2=_SIGMA * t_sp**4 * (eps_f * f_fs + eps_b * f_bs),
    )


def _finite(name: str, value: ArrayLike, nonneg: bool = True) -> NDArray[np.float64]:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected numbers: {exc}", field=name) from exc
    if not np.all(np.isfinite(a)) or (nonneg and np.any(a < 0.0)):
        raise InputError(f"expected finite values{' >= 0' if nonneg else ''}", field=name)
    return a


def _per_time(name: str, value: ArrayLike, n_t: int, ndim: int) -> NDArray[np.float64]:
    """A per-time input: scalar, (n_t,) broadcast over trailing axes, or full."""
    a = _finite(name, value)
    if a.ndim == 1 and ndim > 1:
        if a.shape[0] != n_t:
            raise InputError(f"expected ({n_t},) or the irradiance's shape", field=name)
        a = a.reshape((n_t,) + (1,) * (ndim - 1))
    return a


def _forcing_W_m2(
    co: _Coefficients,
    irradiance: NDArray[np.float64],
    regolith_K: NDArray[np.float64],
    electrical: NDArray[np.float64],
    enclosure_K: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The temperature-independent part ``Q`` of ``C dT/dt = Q - rad T^4 - h_b T``."""
    return (
        co.alpha * irradiance
        - electrical
        + co.ground * regolith_K**4
        + co.sky_W_m2
        + co.h_b * enclosure_K
    )


def _steady(q: NDArray[np.float64], rad: NDArray, h_b: NDArray) -> NDArray[np.float64]:
    """Positive root of ``q = rad T^4 + h_b T`` (Newton from above, monotone)."""
    q = np.maximum(q, 0.0)
    rad, h_b = np.broadcast_arrays(rad, h_b)
    rad_safe = np.where(rad > 0.0, rad, 1.0)
    t = np.where(rad > 0.0, (q / rad_safe) ** 0.25, q / np.where(h_b > 0, h_b, 1.0))
    t = np.broadcast_to(t, np.broadcast_shapes(q.shape, rad.shape)).copy()
    for _ in range(60):
        g = rad * t**4 + h_b * t - q
        dg = 4.0 * rad * t**3 + h_b
        step = np.where(dg > 0.0, g / np.where(dg > 0.0, dg, 1.0), 0.0)
        t = t - step
        if np.all(np.abs(step) <= 1e-12 * (1.0 + t)):
            break
    return np.maximum(t, 0.0)


def panel_steady_temperature_K(
    irradiance_W_m2: ArrayLike,
    regolith_temperature_K: ArrayLike,
    normal_elevation_deg: ArrayLike,
    params: PanelThermalParameters | Sequence[PanelThermalParameters] = PanelThermalParameters(),
    *,
    electrical_power_W_m2: ArrayLike = 0.0,
    enclosure_temperature_K: ArrayLike = 293.15,
) -> NDArray[np.float64]:
    """Steady-state panel temperature of the same balance [K] (no heat capacity).

    The positive root of ``Q = sigma (eps_f + eps_b) T**4 + h_b T`` (closed
    form without a back conductance, Newton otherwise).

    Parameters
    ----------
    irradiance_W_m2 : (...) float [W m-2]
        Plane-of-array irradiance after incidence losses, >= 0.
    regolith_temperature_K : (...) float [K]
        Broadcast against the irradiance (numpy rules).
    normal_elevation_deg : (n_p,) or (...) float [deg]
        Elevation of the front normal above the horizontal.
    params : PanelThermalParameters or sequence of them (one per panel, last axis)
    electrical_power_W_m2 : (...) float [W m-2]
        Electrical power taken out per panel area (``efficiency x E``).
    enclosure_temperature_K : (...) float [K]
        Used with ``back="enclosure"`` only.

    Returns
    -------
    (...) float [K]
    """
    co = _coefficients(params, normal_elevation_deg)
    q = _forcing_W_m2(
        co,
        _finite("irradiance_W_m2", irradiance_W_m2),
        _finite("regolith_temperature_K", regolith_temperature_K),
        _finite("electrical_power_W_m2", electrical_power_W_m2),
        _finite("enclosure_temperature_K", enclosure_temperature_K),
    )
    return _steady(q, co.rad, co.h_b)


def panel_time_constant_s(
    temperature_K: ArrayLike,
    params: PanelThermalParameters | Sequence[PanelThermalParameters] = PanelThermalParameters(),
) -> NDArray[np.float64]:
    """Linearised thermal time constant at a temperature [s].

    ``tau = C / (4 sigma (eps_f + eps_b) T**3 + h_b)``: the e-folding time of
    a small disturbance about ``T``.

    Parameters
    ----------
    temperature_K : (...) float [K]
    params : PanelThermalParameters or sequence of them (last axis)

    Returns
    -------
    (...) float [s]
    """
    co = _coefficients(params, 0.0)
    t = _finite("temperature_K", temperature_K)
    return co.cap / (4.0 * co.rad * t**3 + co.h_b)


def _phi12(z: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``phi1 = (e^z - 1) / z`` and ``phi2 = (e^z - 1 - z) / z^2`` for z <= 0."""
    small = np.abs(z) < _PHI_SMALL
    zs = np.where(small, -1.0, z)
    em1 = np.expm1(zs)
    phi1 = np.where(small, 1.0 + z / 2.0 + z * z / 6.0, em1 / zs)
    phi2 = np.where(small, 0.5 + z / 6.0 + z * z / 24.0, (em1 - zs) / (zs * zs))
    return phi1, phi2


#: A small |h J| below which phi1 and phi2 are their Taylor series (expm1 loses
#: digits there).
_PHI_SMALL = 1e-3


def _build_integrator(jit: Callable) -> Callable:
    """The substep loop of :func:`panel_temperature_K` (array electrical power) as one
    scalar kernel: nodes flattened to ``m``; ``q0``, ``el`` (n_t, m) [W m-2], ``rad``,
    ``h_b``, ``cap`` (m,), ``temp`` (m,) [K] the first sample, into ``out`` (n_t, m)."""

    @jit
    def integrate(t, q0, el, rad, h_b, cap, temp, max_change, max_sub, out):  # pragma: no cover
        n_t, m = q0.shape
        q_a = np.empty(m)
        q_b = np.empty(m)
        dq = np.empty(m)
        for j in range(m):
            out[0, j] = temp[j]
            q_a[j] = q0[0, j] - el[0, j]
        for i in range(n_t - 1):
            dt = t[i + 1] - t[i]
            rate = 0.0
            for j in range(m):
                q_b[j] = q0[i + 1, j] - el[i + 1, j]
                dq[j] = (q_b[j] - q_a[j]) / dt
                x = temp[j]
                loss = rad[j] * x**4 + h_b[j] * x
                rate = max(rate, abs(q_a[j] - loss) / cap[j], abs(q_b[j] - loss) / cap[j])
            n_sub = max(math.ceil(rate * dt / max_change), math.ceil(dt / max_sub), 1)
            h = dt / n_sub
            for k in range(n_sub):
                for j in range(m):
                    x = temp[j]
                    f = (q_a[j] + dq[j] * (k * h) - rad[j] * x**4 - h_b[j] * x) / cap[j]
                    z = h * (-(4.0 * rad[j] * x**3 + h_b[j]) / cap[j])
                    if abs(z) < _PHI_SMALL:
                        phi1 = 1.0 + z / 2.0 + z * z / 6.0
                        phi2 = 0.5 + z / 6.0 + z * z / 24.0
                    else:
                        em1 = math.expm1(z)
                        phi1 = em1 / z
                        phi2 = (em1 - z) / (z * z)
                    temp[j] = max(x + h * phi1 * f + h * h * phi2 * (dq[j] / cap[j]), 0.0)
            for j in range(m):
                out[i + 1, j] = temp[j]
                q_a[j] = q_b[j]
        return out

    return integrate


def _integrator() -> Callable | None:
    """The compiled substep loop, or None (``lusee_geom.compiled.numba_jit`` is None)."""
    from lusee_geom.compiled import compiled_once

    return compiled_once("lusee_sim.panel_thermal.integrator", _build_integrator)


def compile_integrator() -> bool:
    """Compile the panel temperature integrator now (in this process), if it is used.

    Returns
    -------
    bool
        Whether the compiled integrator is in use (``lusee_geom.compiled.numba_jit``).
    """
    if _integrator() is None:
        return False
    panel_temperature_K([0.0, 60.0], np.ones((2, 1)), 200.0, 90.0, electrical_power_W_m2=0.0)
    return True


def _seconds(time_s: ArrayLike) -> NDArray[np.float64]:
    t = np.asarray(time_s)
    if t.dtype.kind == "M":
        t = (t - t[0]) / np.timedelta64(1, "s")
    t = _finite("time_s", t, nonneg=False).ravel()
    if t.size < 1 or np.any(np.diff(t) <= 0.0):
        raise InputError("expected strictly increasing times", field="time_s")
    return t


def panel_temperature_K(
    time_s: ArrayLike,
    irradiance_W_m2: ArrayLike,
    regolith_temperature_K: ArrayLike,
    normal_elevation_deg: ArrayLike,
    params: PanelThermalParameters | Sequence[PanelThermalParameters] = PanelThermalParameters(),
    *,
    electrical_power_W_m2: ElectricalPower = 0.0,
    enclosure_temperature_K: ArrayLike = 293.15,
    initial_temperature_K: ArrayLike | None = None,
    max_change_K: float = 1.0,
    max_substep_s: float = 900.0,
) -> NDArray[np.float64]:
    """Panel temperature over time from the transient energy balance [K].

    Parameters
    ----------
    time_s : (n_t,) float [s] or datetime64
        Sample times, strictly increasing (any origin; datetime64 is
        converted to seconds). Steps may be uneven.
    irradiance_W_m2 : (n_t, n_p) or (n_t, ...) float [W m-2]
        Plane-of-array irradiance on each panel after incidence losses
        (shading x disk x cos x IAM x S/r^2, plus any ground-reflected term),
        >= 0. Sets the output shape.
    regolith_temperature_K : (n_t,) or (n_t, n_p) float [K]
        Regolith temperature seen by the panels (e.g.
        :func:`lusee_sim.temperature.surface_temperature_K`); an (n_t,) vector is
        broadcast over the panels.
    normal_elevation_deg : float or (n_p,) float [deg]
        Elevation of each panel's front normal above the local horizontal:
        90 for the top panel, 0 for vertical side panels (trailing axis).
    params : PanelThermalParameters or sequence of them
        One for all panels, or one per panel (last axis): the back side may
        differ between panels.
    electrical_power_W_m2 : (n_t, n_p) float [W m-2] or callable, optional
        Electrical power extracted per panel area (``efficiency x E``),
        default 0 (open circuit). A callable ``f(temperature_K, i)`` gets the
        panel temperatures at sample ``i`` (shape of one sample) and returns
        the power at that sample; it is evaluated as the integration reaches
        each sample (the electrical model then sees this model's own
        temperature, explicitly coupled).
    enclosure_temperature_K : float, (n_t,) or (n_t, n_p) float [K]
        Enclosure temperature for ``back="enclosure"`` panels (default 20 C;
        ignored by the others).
    initial_temperature_K : float or (n_p,) float [K], optional
        Temperature at the first sample; default the steady state of the
        first sample's forcing.
    max_change_K : float [K]
        Substeps are chosen so that the predicted change per substep stays
        below this (the accuracy knob; 1 K gives < 0.05 K against a tight
        ODE solver on a dawn step).
    max_substep_s : float [s]
        Upper bound of a substep.

    Returns
    -------
    (n_t, n_p) or (n_t, ...) float [K]
        Temperature at each sample time.

    Raises
    ------
    InputError
        For negative or non-finite inputs, shapes that do not broadcast or
        times not strictly increasing (naming the argument).
    """
    t = _seconds(time_s)
    n_t = t.size
    e = _finite("irradiance_W_m2", irradiance_W_m2)
    if e.ndim == 0 or e.shape[0] != n_t:
        raise InputError(f"expected time ({n_t}) on the first axis", field="irradiance_W_m2")
    nd = e.ndim
    t_g = _per_time("regolith_temperature_K", regolith_temperature_K, n_t, nd)
    t_enc = _per_time("enclosure_temperature_K", enclosure_temperature_K, n_t, nd)
    co = _coefficients(params, normal_elevation_deg)
    if not (np.isfinite(max_change_K) and max_change_K > 0.0):
        raise InputError("expected a positive value", field="max_change_K")
    if not (np.isfinite(max_substep_s) and max_substep_s > 0.0):
        raise InputError("expected a positive value", field="max_substep_s")
    shape = np.broadcast_shapes(e.shape, t_g.shape, t_enc.shape, co.rad.shape)
    if shape[0] != n_t:
        raise InputError("shapes do not broadcast over time", field="irradiance_W_m2")
    callable_el = callable(electrical_power_W_m2)
    # Q without the electrical term, at every sample.
    q0 = np.broadcast_to(_forcing_W_m2(co, e, t_g, np.zeros(()), t_enc), shape)
    if callable_el:
        el_fn = electrical_power_W_m2
    else:
        el_all = np.broadcast_to(_finite("electrical_power_W_m2", electrical_power_W_m2), shape)

        def el_fn(_temp: NDArray[np.float64], i: int) -> NDArray[np.float64]:
            return el_all[i]

    def el_at(temp: NDArray[np.float64], i: int) -> NDArray[np.float64]:
        v = np.broadcast_to(np.asarray(el_fn(temp, i), dtype=float), shape[1:])
        if not np.all(np.isfinite(v)) or np.any(v < 0.0):
            raise InputError("expected finite values >= 0", field="electrical_power_W_m2")
        return v

    rad = np.broadcast_to(co.rad, shape[1:])
    h_b = np.broadcast_to(co.h_b, shape[1:])
    cap = np.broadcast_to(co.cap, shape[1:])
    out = np.empty(shape)
    if initial_temperature_K is None:
        # steady state of the first sample (with its electrical power, iterated once)
        guess = _steady(q0[0], rad, h_b)
        temp = _steady(q0[0] - el_at(guess, 0), rad, h_b)
    else:
        temp = np.broadcast_to(_finite("initial_temperature_K", initial_temperature_K), shape[1:])
        temp = temp.astype(float, copy=True)
    kernel = None if callable_el else _integrator()
    if kernel is not None:
        if not np.all(np.isfinite(el_all)) or np.any(el_all < 0.0):
            raise InputError("expected finite values >= 0", field="electrical_power_W_m2")
        flat = (n_t, int(np.prod(shape[1:], dtype=int)))
        kernel(
            t,
            # writable C float64 arrays, copied only when needed: one array type for
            # numba (the read-only flag is part of it), the one compile_integrator makes
            *(_writable(np.broadcast_to(x, shape)).reshape(flat) for x in (q0, el_all)),
            *(_writable(np.broadcast_to(x, shape[1:])).ravel() for x in (rad, h_b, cap)),
            np.array(temp, dtype=float).ravel(),
            float(max_change_K),
            float(max_substep_s),
            out.reshape(flat),
        )
        return out
    out[0] = temp
    q_a = q0[0] - el_at(temp, 0)
    for i in range(n_t - 1):
        dt = t[i + 1] - t[i]
        q_b = q0[i + 1] - el_at(temp, i + 1)  # electrical power at the next sample
        dq_dt = (q_b - q_a) / dt  # forcing slope over the interval [W m-2 s-1]
        # substeps from the predicted change at both ends of the interval
        f_a = np.abs(q_a - rad * temp**4 - h_b * temp) / cap
        f_b = np.abs(q_b - rad * temp**4 - h_b * temp) / cap
        rate = float(np.max(np.maximum(f_a, f_b)))
        n_sub = max(int(np.ceil(rate * dt / max_change_K)), int(np.ceil(dt / max_substep_s)), 1)
        h = dt / n_sub
        for k in range(n_sub):
            q = q_a + dq_dt * (k * h)
            f = (q - rad * temp**4 - h_b * temp) / cap
            jac = -(4.0 * rad * temp**3 + h_b) / cap
            phi1, phi2 = _phi12(h * jac)
            temp = temp + h * phi1 * f + h * h * phi2 * (dq_dt / cap)
            temp = np.maximum(temp, 0.0)
        out[i + 1] = temp
        q_a = q_b
    return out


def cell_temperature_C(
    times: ArrayLike,
    irradiance_W_m2: ArrayLike,
    panel: ArrayLike,
    normal_elevation_deg: ArrayLike,
    regolith_temperature_K: ArrayLike,
    *,
    area_m2: ArrayLike | None = None,
    back: Mapping[str, str] | None = None,
    efficiency: float = 0.28,
    params: PanelThermalParameters = PanelThermalParameters(),
) -> NDArray[np.float64]:
    """PV cell temperature [C] from each panel's transient energy balance.

    Every panel (the cells sharing a ``panel`` name) is one isothermal node
    (:func:`panel_temperature_K`) driven by its area-weighted mean irradiance;
    its cells take its temperature.

    Parameters
    ----------
    times : (n_t,) datetime64 or float [s]
    irradiance_W_m2 : (n_t, n_cells) float [W m-2]
        Plane-of-array irradiance on each cell after shading and incidence losses.
    panel : (n_cells,) str
    normal_elevation_deg : (n_cells,) float [deg]
        Elevation of each cell's normal above the local horizontal (site frame).
    regolith_temperature_K : (n_t,) float [K]
    area_m2 : (n_cells,) float [m2], optional
        Cell areas for the panel mean (default equal).
    back : mapping of panel name to {"insulated", "radiating", "enclosure"}, optional
        Back-side coupling per panel; default ``params.back`` for every panel.
    efficiency : float [-]
        Fraction of the absorbed irradiance taken out as electrical power
        (default 0.28, a 3G30C-class cell at its operating point; the panel
        temperature moves by about 1.3 K per 0.01 of it).
    params : PanelThermalParameters
        The thermo-optical parameters of every panel.

    Returns
    -------
    (n_t, n_cells) float [C]
    """
    import dataclasses

    e = np.asarray(irradiance_W_m2, dtype=float)
    names = np.asarray(panel).astype(str)
    elev = np.broadcast_to(np.asarray(normal_elevation_deg, dtype=float), names.shape)
    area = np.ones(names.shape) if area_m2 is None else np.asarray(area_m2, dtype=float)
    panels = list(dict.fromkeys(names.tolist()))
    e_panel = np.empty((e.shape[0], len(panels)))
    elev_panel = np.empty(len(panels))
    per_panel = []
    for j, p in enumerate(panels):
        sel = names == p
        w = area[sel] / area[sel].sum()
        e_panel[:, j] = e[:, sel] @ w
        elev_panel[j] = float(np.degrees(np.arcsin(np.clip(
            np.mean(np.sin(np.radians(elev[sel]))), -1.0, 1.0))))  # fmt: skip
        kind = (back or {}).get(p, params.back)
        per_panel.append(dataclasses.replace(params, back=kind))
    t_k = panel_temperature_K(
        times,
        e_panel,
        regolith_temperature_K,
        elev_panel,
        per_panel,
        electrical_power_W_m2=efficiency * e_panel,
    )
    where = {p: j for j, p in enumerate(panels)}
    index = np.array([where[p] for p in names.tolist()], dtype=np.intp)
    return t_k[:, index] - 273.15
