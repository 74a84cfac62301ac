"""Single-diode model of one space triple-junction solar cell (CIC).

A GaInP/GaAs/Ge triple-junction coverglass-interconnected cell (CIC, e.g. the
AZUR SPACE 3G30C) is modelled as ONE equivalent diode: the three junctions are
in series and carry the same current, so their diode voltages add and the stack
behaves like a single diode with the modified ideality factor
``nNsVth = n * n_junctions * k T / q`` (``n`` the per-junction ideality) and one
effective saturation current. Current mismatch between the sub-cells (spectral
effects) is not modelled; AM0 sunlight is assumed throughout.

The chain is

1. :class:`CellParameters`: datasheet values at the reference conditions
   (AM0, 1361 W/m2, 28 C) plus the reverse-bias (breakdown) description;
2. :func:`fit_single_diode`: the five single-diode parameters at the reference
   (photocurrent, saturation current, series and shunt resistance, ``nNsVth``)
   that reproduce Voc, Isc and the maximum power point (Vmp, Imp, dP/dV = 0)
   exactly, and an effective band gap that reproduces dVoc/dT;
3. :func:`diode_parameters_at`: DeSoto-style translation to any irradiance and
   cell temperature, vectorised over arrays;
4. :func:`cell_iv` / :func:`cell_voltage_from_current`: current at a voltage and
   voltage at a current, forward and reverse bias, on the Bishop (1988) equation
   used by :func:`pvlib.singlediode.bishop88`.

The diode equation (pvlib's ``bishop88`` with ``d2mutau = 0``) is, with the
diode voltage ``Vd = V + I Rs``::

    I = IL - I0 (exp(Vd / nNsVth) - 1) - Vd / Rsh
           - a (Vd / Rsh) (1 - Vd / Vbr) ** -m

The last term is Bishop's avalanche breakdown: ``a`` the breakdown factor,
``Vbr`` the breakdown voltage (negative), ``m`` the breakdown exponent. The
current diverges as ``Vd`` approaches ``Vbr`` from above, so a reverse-biased
cell's voltage never goes much below ``Vbr``.

Notes
-----
*Why the inverse is solved here and not by pvlib.* In pvlib 0.16.1,
``bishop88(..., gradients=True)`` drops the ``1/Vbr`` factor in the derivative
of the breakdown term (the returned dI/dVd is off by a factor ``|Vbr|`` near
breakdown), and ``bishop88_v_from_i`` / ``bishop88_i_from_v`` do not converge in
reverse bias once ``breakdown_factor > 0`` (pvlib issue #1757: Newton returns
voltages far below ``Vbr`` or wrong currents; ``brentq`` raises). This module
therefore evaluates the same equation with its own exact derivative and solves
it with a bracketed, safeguarded Newton iteration, vectorised over any array
shape. The test suite checks every evaluation against
:func:`pvlib.singlediode.bishop88` itself.

*Reverse breakdown of triple-junction cells* is poorly specified by vendors and
varies from cell to cell, from a few volts (shunted Ge bottom junction) to tens
of volts; that is why space arrays put one bypass diode on every cell. The
default ``breakdown_voltage_V = -5.0`` is a deliberately soft (low-end) choice,
close to pvlib's default -5.5 V; the shape parameters ``breakdown_factor =
2e-3`` and ``breakdown_exp = 3.0`` are those of pvlib's partial-shading example
(after Bishop 1988). Without bypass diodes the result depends on this value: a
shaded cell that breaks down at -5 V costs about a quarter of a 13-cell string,
one that holds -30 V costs about half (see ``tests/test_electrical.py``).

References
----------
.. [1] J. W. Bishop, "Computer simulation of the effects of electrical
   mismatches in photovoltaic cell interconnection circuits", Solar Cells 25
   (1988) 73-89. https://doi.org/10.1016/0379-6787(88)90059-2
.. [2] W. De Soto, S. A. Klein, W. A. Beckman, "Improvement and validation of a
   model for photovoltaic array performance", Solar Energy 80 (2006) 78-88.
   https://doi.org/10.1016/j.solener.2005.06.010
.. [3] AZUR SPACE, "30% Triple Junction GaAs Solar Cell, Type 3G30C-Advanced"
   datasheet (80 x 40 mm, 30.18 cm2; Voc 2.700 V, Isc 0.520 A, Vmp 2.409 V,
   Imp 0.503 A at AM0, 28 C); the toolkit takes the reference irradiance as
   1361 W/m2.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from scipy.optimize import brentq

from lusee_geom.errors import InputError

__all__ = [
    "BOLTZMANN_EV_K",
    "CellParameters",
    "DiodeState",
    "SingleDiodeParameters",
    "cell_iv",
    "cell_voltage_from_current",
    "diode_parameters_at",
    "fit_single_diode",
]

#: Boltzmann constant over the elementary charge [eV/K] = [V/K] (CODATA 2018, exact).
BOLTZMANN_EV_K: float = 8.617333262e-5

#: Kelvin offset of the Celsius scale [K].
_ZERO_C_K: float = 273.15

#: Default lower bound on the irradiance used for the shunt-resistance law [W/m2]:
#: ``Rsh = Rsh_ref * G_ref / max(G, floor)``. DeSoto's law sends Rsh to infinity in
#: the dark, which would switch off Bishop's breakdown term (it scales with 1/Rsh);
#: a dark cell keeps the shunt of a cell at 1 % of the reference irradiance.
SHUNT_IRRADIANCE_FLOOR_W_M2: float = 13.61

_SOURCE = "[pv.cell]"


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class CellParameters:
    """Datasheet description of one cell at the reference conditions.

    The defaults are the AZUR SPACE 3G30C triple-junction CIC (30.18 cm2) at
    beginning of life, AM0. Field names are the keys of the scenario table
    ``[pv.cell]``.

    Parameters
    ----------
    voc_V : float
        Open-circuit voltage at the reference [V].
    isc_A : float
        Short-circuit current at the reference, for ``area_m2`` [A].
    vmp_V : float
        Voltage at the maximum power point [V].
    imp_A : float
        Current at the maximum power point [A].
    t_ref_C : float
        Reference cell temperature [C].
    irradiance_ref_W_m2 : float
        Reference irradiance [W/m2] (AM0 solar constant).
    dvoc_dT_V_K : float
        Temperature coefficient of Voc [V/K] (negative).
    disc_dT_A_K : float
        Temperature coefficient of Isc [A/K], for ``area_m2``
        (10 uA/cm2/K x 30.18 cm2 by default).
    area_m2 : float
        Cell area the currents refer to [m2].
    breakdown_voltage_V : float
        Reverse breakdown voltage ``Vbr`` of Bishop's avalanche term [V] (negative).
        See the module notes for the choice of -5 V.
    breakdown_factor : float
        Fraction ``a`` of the ohmic current involved in avalanche breakdown [-]
        (0 disables the breakdown term: the reverse branch is then purely ohmic).
    breakdown_exp : float
        Avalanche breakdown exponent ``m`` [-].
    n_junctions : int
        Number of series junctions represented by the one equivalent diode [-].
    ideality_factor : float
        Diode ideality ``n`` per junction [-]; with four datasheet points the single
        diode model has one free parameter, and fixing ``n`` closes it. ``n = 1``
        (diffusion-limited junctions, as for high-quality III-V material) fits the
        3G30C with a positive shunt; the fit reports the largest ideality the
        datasheet fill factor admits when the value is too large.
    eg_rel_tempco_per_K : float
        Relative temperature coefficient of the effective band gap [1/K]:
        ``Eg(T) = Eg_ref (1 + c (T - T_ref))`` as in DeSoto's model. The default
        -3.0e-4 /K is the sum of the GaInP, GaAs and Ge coefficients (about
        -1.2 meV/K) over the summed band gaps (about 3.9 eV). The effective band
        gap ``Eg_ref`` itself is fitted to ``dvoc_dT_V_K``.
    source : str, optional
        Where the values came from (a scenario file), used in error messages.

    Raises
    ------
    InputError
        If a value is not finite, has the wrong sign, or ``vmp_V >= voc_V`` or
        ``imp_A >= isc_A``; the error names the field.
    """

    voc_V: float = 2.70
    isc_A: float = 0.520
    vmp_V: float = 2.409
    imp_A: float = 0.503
    t_ref_C: float = 28.0
    irradiance_ref_W_m2: float = 1361.0
    dvoc_dT_V_K: float = -0.0060
    disc_dT_A_K: float = 10e-6 * 30.18
    area_m2: float = 30.18e-4
    breakdown_voltage_V: float = -5.0
    breakdown_factor: float = 2e-3
    breakdown_exp: float = 3.0
    n_junctions: int = 3
    ideality_factor: float = 1.0
    eg_rel_tempco_per_K: float = -3.0e-4
    source: str | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        src = self.source or _SOURCE
        for f in fields(self):
            if f.name == "source":
                continue
            value = getattr(self, f.name)
            if f.name == "n_junctions":
                if isinstance(value, bool) or not isinstance(value, int | np.integer):
                    raise InputError(
                        f"expected a positive integer, got {value!r}", source=src, field=f.name
                    )
                if value < 1:
                    raise InputError(f"must be >= 1, got {value}", source=src, field=f.name)
                continue
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise InputError(f"expected a number, got {value!r}", source=src, field=f.name)
            if not math.isfinite(float(value)):
                raise InputError(f"must be finite, got {value!r}", source=src, field=f.name)
        positive = (
            "voc_V",
            "isc_A",
            "vmp_V",
            "imp_A",
            "irradiance_ref_W_m2",
            "area_m2",
            "breakdown_exp",
            "ideality_factor",
        )
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise InputError(
                    f"must be > 0, got {getattr(self, name)!r}", source=src, field=name
                )
        if self.t_ref_C <= -_ZERO_C_K:
            raise InputError(
                f"must be above absolute zero (-273.15 C), got {self.t_ref_C!r}",
                source=src,
                field="t_ref_C",
            )
        if self.dvoc_dT_V_K >= 0.0:
            raise InputError(
                f"must be negative (Voc falls with temperature), got {self.dvoc_dT_V_K!r}",
                source=src,
                field="dvoc_dT_V_K",
            )
        if self.breakdown_voltage_V >= 0.0:
            raise InputError(
                f"must be negative (a reverse voltage), got {self.breakdown_voltage_V!r}",
                source=src,
                field="breakdown_voltage_V",
            )
        if self.breakdown_factor < 0.0:
            raise InputError(
                f"must be >= 0, got {self.breakdown_factor!r}",
                source=src,
                field="breakdown_factor",
            )
        if self.vmp_V >= self.voc_V:
            raise InputError(
                f"must be below voc_V = {self.voc_V} V, got {self.vmp_V} V",
                source=src,
                field="vmp_V",
            )
        if self.imp_A >= self.isc_A:
            raise InputError(
                f"must be below isc_A = {self.isc_A} A, got {self.imp_A} A",
                source=src,
                field="imp_A",
            )

    @classmethod
    def from_mapping(
        cls, values: Mapping[str, Any], *, source: str | None = None
    ) -> CellParameters:
        """Build from a ``[pv.cell]`` table; unknown keys are an error.

        Parameters
        ----------
        values : mapping
            Field name -> value; missing fields keep their defaults.
        source : str, optional
            The file the table came from, for error messages.

        Returns
        -------
        CellParameters
        """
        known = {f.name for f in fields(cls)} - {"source"}
        for key in values:
            if key not in known:
                raise InputError(
                    f"unknown key; expected one of {sorted(known)}",
                    source=source or _SOURCE,
                    field=str(key),
                )
        return cls(**dict(values), source=source)

    @property
    def fill_factor(self) -> float:
        """Datasheet fill factor ``vmp imp / (voc isc)`` [-]."""
        return self.vmp_V * self.imp_A / (self.voc_V * self.isc_A)

    def scaled_to_area(self, area_m2: float) -> CellParameters:
        """The same cell technology with a different area.

        Currents (Isc, Imp, dIsc/dT) scale with area; voltages and temperature
        coefficients of voltage do not. The toolkit's top cells (about 60 cm2) are
        larger than the 30.18 cm2 3G30C.

        Parameters
        ----------
        area_m2 : float
            New cell area [m2].

        Returns
        -------
        CellParameters
        """
        if not (isinstance(area_m2, int | float | np.floating) and math.isfinite(area_m2)):
            raise InputError(
                f"expected a finite number, got {area_m2!r}", source=self.source, field="area_m2"
            )
        if area_m2 <= 0.0:
            raise InputError(f"must be > 0, got {area_m2!r}", source=self.source, field="area_m2")
        k = float(area_m2) / self.area_m2
        return replace(
            self,
            isc_A=self.isc_A * k,
            imp_A=self.imp_A * k,
            disc_dT_A_K=self.disc_dT_A_K * k,
            area_m2=float(area_m2),
        )


@dataclass(frozen=True)
class SingleDiodeParameters:
    """Single-diode parameters at the reference conditions (one equivalent diode).

    Parameters
    ----------
    photocurrent_A : float
        Light-generated current ``IL`` [A].
    saturation_current_A : float
        Diode saturation current ``I0`` [A].
    resistance_series_ohm : float
        Series resistance ``Rs`` [ohm].
    resistance_shunt_ohm : float
        Shunt resistance ``Rsh`` [ohm].
    nNsVth_V : float
        Modified ideality ``n * n_junctions * k T / q`` [V].
    t_ref_C, irradiance_ref_W_m2 : float
        Reference conditions [C], [W/m2].
    alpha_sc_A_K : float
        Temperature coefficient of the photocurrent [A/K] (``disc_dT_A_K``).
    eg_ref_eV : float
        Effective band gap per junction at ``t_ref_C`` [eV], fitted to dVoc/dT.
    eg_rel_tempco_per_K : float
        Relative temperature coefficient of the band gap [1/K].
    n_junctions : int
        Junctions in the equivalent diode [-].
    ideality_factor : float
        Per-junction ideality ``n`` [-].
    breakdown_voltage_V, breakdown_factor, breakdown_exp : float
        Bishop's reverse-bias parameters [V], [-], [-].
    """

    photocurrent_A: float
    saturation_current_A: float
    resistance_series_ohm: float
    resistance_shunt_ohm: float
    nNsVth_V: float
    t_ref_C: float
    irradiance_ref_W_m2: float
    alpha_sc_A_K: float
    eg_ref_eV: float
    eg_rel_tempco_per_K: float
    n_junctions: int
    ideality_factor: float
    breakdown_voltage_V: float
    breakdown_factor: float
    breakdown_exp: float

    def at(self, irradiance_W_m2: Any, temperature_C: Any, **kwargs: Any) -> DiodeState:
        """Shorthand for :func:`diode_parameters_at`."""
        return diode_parameters_at(self, irradiance_W_m2, temperature_C, **kwargs)


@dataclass(frozen=True)
class DiodeState:
    """Single-diode parameters at operating conditions, as broadcast arrays.

    All array fields share one shape (the shape of the irradiance and
    temperature inputs broadcast together). The saturation current is kept as
    its natural logarithm so that very cold cells (I0 below the float range) and
    hot ones stay finite.

    Parameters
    ----------
    photocurrent_A : ndarray
        ``IL`` [A].
    log_saturation_current : ndarray
        ``ln(I0 / 1 A)`` [-].
    resistance_series_ohm : ndarray
        ``Rs`` [ohm].
    resistance_shunt_ohm : ndarray
        ``Rsh`` [ohm].
    nNsVth_V : ndarray
        ``n * n_junctions * k T / q`` [V].
    breakdown_voltage_V, breakdown_factor, breakdown_exp : float
        Bishop's reverse-bias parameters [V], [-], [-].
    """

    photocurrent_A: np.ndarray
    log_saturation_current: np.ndarray
    resistance_series_ohm: np.ndarray
    resistance_shunt_ohm: np.ndarray
    nNsVth_V: np.ndarray
    breakdown_voltage_V: float
    breakdown_factor: float
    breakdown_exp: float

    _ARRAYS = (
        "photocurrent_A",
        "log_saturation_current",
        "resistance_series_ohm",
        "resistance_shunt_ohm",
        "nNsVth_V",
    )

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the parameter arrays."""
        return np.shape(self.photocurrent_A)

    @property
    def saturation_current_A(self) -> np.ndarray:
        """``I0`` [A] (may underflow to 0 for very cold cells)."""
        return np.exp(self.log_saturation_current)

    def map(self, fn: Callable[[np.ndarray], np.ndarray]) -> DiodeState:
        """Apply ``fn`` (indexing, reshaping, broadcasting) to every array field."""
        return replace(self, **{name: fn(getattr(self, name)) for name in self._ARRAYS})

    def pvlib_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for the ``pvlib.singlediode.bishop88*`` functions."""
        return {
            "photocurrent": self.photocurrent_A,
            "saturation_current": self.saturation_current_A,
            "resistance_series": self.resistance_series_ohm,
            "resistance_shunt": self.resistance_shunt_ohm,
            "nNsVth": self.nNsVth_V,
            "breakdown_factor": self.breakdown_factor,
            "breakdown_voltage": self.breakdown_voltage_V,
            "breakdown_exp": self.breakdown_exp,
        }


# --------------------------------------------------------------------------- the fit


def _ideal_fill_factor(voc_norm: float) -> float:
    """Green's empirical fill factor of an ideal diode (Rs = 0, Rsh = inf) [-]."""
    return (voc_norm - math.log(voc_norm + 0.72)) / (voc_norm + 1.0)


def _fit_given_rs(cell: CellParameters, a: float, rs: float) -> tuple[float, float, float, float]:
    """IL, I0, Gsh satisfying Isc, Voc and the MPP current for given (a, Rs).

    Returns ``(il, i0, gsh, residual)`` with the residual of the MPP condition
    ``-dI/dV = Imp / Vmp`` (zero at the fitted ``Rs``).
    """
    voc, isc, vmp, imp = cell.voc_V, cell.isc_A, cell.vmp_V, cell.imp_A
    vdm = vmp + imp * rs
    nan = (math.nan, math.nan, math.nan, math.nan)
    try:
        # Differences of the three point equations eliminate IL: linear in (I0, Gsh).
        e_oc = math.expm1(voc / a)
        m11, m12 = e_oc - math.expm1(isc * rs / a), voc - isc * rs
        m21, m22 = e_oc - math.expm1(vdm / a), voc - vdm
        det = m11 * m22 - m12 * m21
        if det == 0.0 or not math.isfinite(det):
            return nan
        i0 = (isc * m22 - m12 * imp) / det
        gsh = (m11 * imp - m21 * isc) / det
        il = i0 * e_oc + voc * gsh
        g = i0 / a * math.exp(vdm / a) + gsh
    except OverflowError:  # voc / nNsVth beyond the float range
        return nan
    residual = g / (1.0 + rs * g) - imp / vmp
    return il, i0, gsh, residual


def _fit_at_ideality(cell: CellParameters, a: float) -> tuple[float, float, float, float] | None:
    """(IL, I0, Rs, Gsh) for a given nNsVth, or None if no physical solution."""
    rs_max = (cell.voc_V - cell.vmp_V) / cell.imp_A
    grid = np.linspace(0.0, rs_max * (1.0 - 1e-9), 401)
    res = np.array([_fit_given_rs(cell, a, float(r))[3] for r in grid])
    ok = np.isfinite(res)
    sign_change = np.nonzero(ok[:-1] & ok[1:] & (np.sign(res[:-1]) != np.sign(res[1:])))[0]
    for k in sign_change:
        rs = brentq(
            lambda r: _fit_given_rs(cell, a, r)[3], grid[k], grid[k + 1], xtol=1e-15, rtol=1e-14
        )
        il, i0, gsh, _ = _fit_given_rs(cell, a, rs)
        if i0 > 0.0 and gsh > 0.0 and il > 0.0:
            return il, i0, rs, gsh
    return None


def _voc_scalar(il: float, log_i0: float, gsh: float, a: float) -> float:
    """Open-circuit voltage of a diode (breakdown term neglected) [V]."""
    i0 = math.exp(log_i0)

    def f(vd: float) -> float:
        return il - (math.exp(log_i0 + vd / a) - i0) - gsh * vd

    hi = a * (math.log(il + i0) - log_i0)  # Voc with Rsh = inf, an upper bound
    return brentq(f, 0.0, hi, xtol=1e-14, rtol=1e-13)


def fit_single_diode(cell: CellParameters | None = None) -> SingleDiodeParameters:
    """Fit the single-diode model to the datasheet points of one cell.

    With ``a = nNsVth = ideality_factor * n_junctions * k T_ref / q`` fixed, the
    four conditions I(0) = Isc, I(Voc) = 0, I(Vmp) = Imp and dP/dV(Vmp) = 0 are
    solved for (IL, I0, Rs, Rsh): the three point equations are linear in
    (IL, I0, 1/Rsh) for a given Rs, and the MPP condition is then one equation in
    Rs (solved by bracketing). The effective band gap ``Eg_ref`` is then solved
    so that the translated model (:func:`diode_parameters_at`) reproduces
    ``dvoc_dT_V_K`` at the reference (central difference over +-1 K).

    Parameters
    ----------
    cell : CellParameters, optional
        Datasheet values; the 3G30C defaults when omitted.

    Returns
    -------
    SingleDiodeParameters

    Raises
    ------
    InputError
        Naming the field: ``vmp_V`` when the fill factor is below 0.25 or above the
        ideal-diode limit of ``n_junctions`` junctions at ``t_ref_C``;
        ``ideality_factor`` when the chosen ideality admits no positive Rs and Rsh
        (the message gives the largest one that does); ``dvoc_dT_V_K`` when no band
        gap reproduces the coefficient.
    """
    cell = CellParameters() if cell is None else cell
    src = cell.source or _SOURCE
    t_ref_K = cell.t_ref_C + _ZERO_C_K
    vth = BOLTZMANN_EV_K * t_ref_K
    ff = cell.fill_factor
    if ff <= 0.25:
        raise InputError(
            f"fill factor vmp_V*imp_A/(voc_V*isc_A) = {ff:.4f} is at or below 0.25: "
            "not a solar cell curve",
            source=src,
            field="vmp_V",
        )
    ff_ideal = _ideal_fill_factor(cell.voc_V / (cell.n_junctions * vth))
    if ff >= ff_ideal:
        raise InputError(
            f"fill factor vmp_V*imp_A/(voc_V*isc_A) = {ff:.4f} is above the ideal-diode "
            f"limit {ff_ideal:.4f} of {cell.n_junctions} junction(s) at {cell.t_ref_C} C",
            source=src,
            field="vmp_V",
        )
    a = cell.ideality_factor * cell.n_junctions * vth
    sol = _fit_at_ideality(cell, a)
    if sol is None:
        # Report the feasible range of the ideality for this datasheet.
        n_grid = np.linspace(0.3, 3.0, 271)
        feasible = [n for n in n_grid if _fit_at_ideality(cell, n * cell.n_junctions * vth)]
        hint = (
            f"values up to about {max(feasible):.2f} fit"
            if feasible
            else "no ideality in 0.3..3 fits"
        )
        raise InputError(
            f"ideality {cell.ideality_factor} admits no single-diode fit with positive "
            f"series and shunt resistance for fill factor {ff:.4f}; {hint}",
            source=src,
            field="ideality_factor",
        )
    il, i0, rs, gsh = sol

    def draft(eg: float) -> SingleDiodeParameters:
        return SingleDiodeParameters(
            photocurrent_A=il,
            saturation_current_A=i0,
            resistance_series_ohm=rs,
            resistance_shunt_ohm=1.0 / gsh,
            nNsVth_V=a,
            t_ref_C=cell.t_ref_C,
            irradiance_ref_W_m2=cell.irradiance_ref_W_m2,
            alpha_sc_A_K=cell.disc_dT_A_K,
            eg_ref_eV=eg,
            eg_rel_tempco_per_K=cell.eg_rel_tempco_per_K,
            n_junctions=cell.n_junctions,
            ideality_factor=cell.ideality_factor,
            breakdown_voltage_V=cell.breakdown_voltage_V,
            breakdown_factor=cell.breakdown_factor,
            breakdown_exp=cell.breakdown_exp,
        )

    def slope_error(eg: float) -> float:
        st = diode_parameters_at(
            draft(eg), cell.irradiance_ref_W_m2, np.array([cell.t_ref_C - 1, cell.t_ref_C + 1])
        )
        v = [
            _voc_scalar(
                float(st.photocurrent_A[k]),
                float(st.log_saturation_current[k]),
                1.0 / float(st.resistance_shunt_ohm[k]),
                float(st.nNsVth_V[k]),
            )
            for k in range(2)
        ]
        return (v[1] - v[0]) / 2.0 - cell.dvoc_dT_V_K

    lo, hi = 0.01, 20.0
    try:
        e_lo, e_hi = slope_error(lo), slope_error(hi)
    except (ValueError, OverflowError):
        e_lo, e_hi = math.nan, math.nan
    if not (np.isfinite(e_lo) and np.isfinite(e_hi)) or e_lo * e_hi > 0.0:
        raise InputError(
            f"no effective band gap in {lo}..{hi} eV reproduces dVoc/dT = "
            f"{cell.dvoc_dT_V_K} V/K with this fit",
            source=src,
            field="dvoc_dT_V_K",
        )
    eg = brentq(slope_error, lo, hi, xtol=1e-12)
    return draft(eg)


# --------------------------------------------------------------------------- translation


def _as_float_array(x: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"expected numbers, got {type(x).__name__}", field=name) from None
    if not np.all(np.isfinite(arr)):
        raise InputError("must be finite (no NaN or inf)", field=name)
    return arr


#: Arrays of at least this many elements get the temperature terms of
#: :func:`diode_parameters_at` once per row when the row shares one temperature.
_ROW_TERMS_MIN_SIZE = 4096


def diode_parameters_at(
    sdp: SingleDiodeParameters,
    irradiance_W_m2: Any,
    temperature_C: Any,
    *,
    shunt_irradiance_floor_W_m2: float = SHUNT_IRRADIANCE_FLOOR_W_M2,
) -> DiodeState:
    """Translate the reference parameters to operating conditions (DeSoto).

    With ``G`` the irradiance, ``T`` the cell temperature [K] and subscript ref the
    reference::

        IL    = G / G_ref * (IL_ref + alpha_sc (T - T_ref))        (clipped at 0)
        I0    = I0_ref (T / T_ref)^3 exp(Eg_ref / (k T_ref) - Eg(T) / (k T))
        Eg(T) = Eg_ref (1 + c (T - T_ref))
        nNsVth = nNsVth_ref T / T_ref
        Rs    = Rs_ref
        Rsh   = Rsh_ref G_ref / max(G, shunt_irradiance_floor_W_m2)

    Parameters
    ----------
    sdp : SingleDiodeParameters
        Fitted reference parameters.
    irradiance_W_m2 : array_like
        Irradiance on the cell (effective, after shading and derates) [W/m2],
        any shape, >= 0.
    temperature_C : array_like
        Cell temperature [C], broadcastable with ``irradiance_W_m2``.
    shunt_irradiance_floor_W_m2 : float, optional
        Irradiance below which the shunt resistance stops growing [W/m2].

    Returns
    -------
    DiodeState
        Arrays of the broadcast shape.

    Raises
    ------
    InputError
        If an irradiance is negative or not finite, or a temperature is not above
        absolute zero (fields ``irradiance_W_m2``, ``temperature_C``).
    """
    g = _as_float_array(irradiance_W_m2, "irradiance_W_m2")
    t_c = _as_float_array(temperature_C, "temperature_C")
    if np.any(g < 0.0):
        raise InputError("must be >= 0", field="irradiance_W_m2")
    if np.any(t_c <= -_ZERO_C_K):
        raise InputError("must be above absolute zero (-273.15 C)", field="temperature_C")
    g, t_c = np.broadcast_arrays(g, t_c)
    # the temperature terms once per row when a row's cells share it (a string's
    # cells on one panel): elementwise, so the same floats
    t_row = t_c
    if t_c.ndim >= 1 and t_c.shape[-1] > 1 and t_c.size >= _ROW_TERMS_MIN_SIZE:
        first = np.ascontiguousarray(t_c[..., :1])
        if np.array_equal(t_c, np.broadcast_to(first, t_c.shape)):
            t_row = first
    t_k = t_row + _ZERO_C_K
    t_ref_k = sdp.t_ref_C + _ZERO_C_K
    g_ref = sdp.irradiance_ref_W_m2
    il = g / g_ref * (sdp.photocurrent_A + sdp.alpha_sc_A_K * (t_row - sdp.t_ref_C))
    il = np.maximum(il, 0.0)
    eg = sdp.eg_ref_eV * (1.0 + sdp.eg_rel_tempco_per_K * (t_k - t_ref_k))
    log_i0 = (
        math.log(sdp.saturation_current_A)
        + 3.0 * np.log(t_k / t_ref_k)
        + (sdp.eg_ref_eV / (BOLTZMANN_EV_K * t_ref_k) - eg / (BOLTZMANN_EV_K * t_k))
    )
    a = sdp.nNsVth_V * t_k / t_ref_k
    if t_row is not t_c:
        log_i0 = np.ascontiguousarray(np.broadcast_to(log_i0, t_c.shape))
        a = np.ascontiguousarray(np.broadcast_to(a, t_c.shape))
    rsh = sdp.resistance_shunt_ohm * g_ref / np.maximum(g, shunt_irradiance_floor_W_m2)
    rs = np.full_like(il, sdp.resistance_series_ohm)
    return DiodeState(
        photocurrent_A=il,
        log_saturation_current=log_i0,
        resistance_series_ohm=rs,
        resistance_shunt_ohm=rsh,
        nNsVth_V=a,
        breakdown_voltage_V=sdp.breakdown_voltage_V,
        breakdown_factor=sdp.breakdown_factor,
        breakdown_exp=sdp.breakdown_exp,
    )


# --------------------------------------------------------------------------- the equation


def _current_at_vd(
    vd: np.ndarray,
    il: np.ndarray,
    log_i0: np.ndarray,
    gsh: np.ndarray,
    a: np.ndarray,
    vbr: float,
    bf: float,
    m: float,
    *,
    slope: bool = True,
    i0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Bishop's equation (pvlib ``bishop88``, d2mutau = 0): I(Vd) and dI/dVd.

    Valid for ``vd > vbr`` when ``bf > 0``; arrays broadcast. ``i0`` may be
    passed as ``exp(log_i0)`` to save an exponential.
    """
    e = np.exp(log_i0 + vd / a)
    i = il - (e - (np.exp(log_i0) if i0 is None else i0)) - gsh * vd
    if bf > 0.0:
        brk_term = 1.0 - vd / vbr
        brk_pow = brk_term**-m
        i -= bf * gsh * vd * brk_pow
    if not slope:
        return i, None
    di = -e / a - gsh
    if bf > 0.0:
        di -= bf * gsh * brk_pow * (1.0 + m * vd / (vbr * brk_term))
    return i, di


def _vd_lower_limit(vbr: float, bf: float) -> float:
    """Smallest admissible diode voltage [V] (just above breakdown, or none)."""
    return vbr * (1.0 - 1e-12) if bf > 0.0 else -np.inf


def _solve_vd_for_current(
    current_A: np.ndarray,
    st: DiodeState,
    *,
    max_iter: int = 60,
    tol_A: float = 1e-12,
    v_min_V: float | None = None,
) -> np.ndarray:
    """Diode voltage at which a cell carries ``current_A`` [V] (vectorised).

    The diode current I(Vd) is strictly decreasing on (Vbr, inf), so the root is
    unique. Newton steps start on the side of the root where they converge
    monotonically (right of it in forward bias, where I(Vd) is concave; left of
    it in reverse bias, where the breakdown term makes it convex) and fall back
    to bisection of a maintained bracket when a step leaves it.

    With ``v_min_V``, entries whose terminal voltage would be at or below it are
    detected by one explicit evaluation and returned at ``v_min_V + I Rs``
    without iterating (a bypass diode clamps them there anyway).
    """
    vbr, bf, m = st.breakdown_voltage_V, st.breakdown_factor, st.breakdown_exp
    arrays = np.broadcast_arrays(
        current_A,
        st.photocurrent_A,
        st.log_saturation_current,
        st.resistance_shunt_ohm,
        st.nNsVth_V,
        st.resistance_series_ohm,
    )
    shape = arrays[0].shape
    i_t, il, log_i0, rsh, a, rs = (np.ravel(x) for x in arrays)
    gsh = 1.0 / rsh
    i0 = np.exp(log_i0)
    out = np.empty(i_t.size)
    # Working copies; solved entries are dropped from them as they finish.
    idx = np.arange(i_t.size)
    if v_min_V is not None:
        vd_floor = v_min_V + i_t * rs
        if bf > 0.0:
            vd_floor = np.maximum(vd_floor, _vd_lower_limit(vbr, bf))
        i_floor, _ = _current_at_vd(vd_floor, il, log_i0, gsh, a, vbr, bf, m, slope=False, i0=i0)
        low = i_floor <= i_t  # the root is at or left of the floor
        if low.any():
            out[low] = vd_floor[low]
            keep = ~low
            idx = idx[keep]
            i_t, il, log_i0, i0, gsh, a = (x[keep] for x in (i_t, il, log_i0, i0, gsh, a))
    d_i = il - i_t  # > 0: forward bias (Vd > 0); <= 0: reverse
    fwd = d_i > 0.0
    d_f = np.where(fwd, d_i, 1.0)
    # Forward: the diode voltage with Rsh = inf is an upper bound of the root, and
    # one fixed-point pass for the shunt current gives a start near (left of) it.
    v_up = a * (np.log(d_f + i0) - log_i0)
    v_start = a * (np.log(np.maximum(d_f - gsh * v_up, 0.0) + i0) - log_i0)
    vd = np.where(fwd, v_start, 0.0)
    lo = np.where(fwd, 0.0, _vd_lower_limit(vbr, bf))
    hi = np.where(fwd, v_up, 0.0)
    rev = ~fwd
    if rev.any():
        # Reverse: the ohmic voltage, capped by the breakdown asymptote; both are
        # left of (below) the root, where Newton converges monotonically.
        c = -d_i[rev] / gsh[rev]
        v_rev = -c
        if bf > 0.0:
            y_c = c / -vbr
            with np.errstate(divide="ignore"):
                y_u = np.maximum(0.5, 1.0 - (bf / (2.0 * np.maximum(y_c, 1e-300))) ** (1.0 / m))
            y0 = np.minimum(y_c, y_u)
            # One fixed-point pass of y = 1 - (a y / (c - y))^(1/m) lands close to
            # the root in the breakdown regime (from the other side).
            y1 = 1.0 - (bf * y0 / np.maximum(y_c - y0, 1e-300)) ** (1.0 / m)
            v_rev = vbr * np.where(y_c > 2.0, np.clip(y1, 0.0, 1.0 - 1e-12), y0)
        vd[rev] = v_rev
    for _ in range(max_iter):
        i, di = _current_at_vd(vd, il, log_i0, gsh, a, vbr, bf, m, i0=i0)
        r = i - i_t
        done = np.abs(r) <= tol_A * (1.0 + np.abs(i_t))
        if done.all():
            break
        n_done = np.count_nonzero(done)
        if n_done > done.size // 4:
            # Drop the converged entries (a converged entry only takes null steps,
            # so this is done when it pays for the copies).
            out[idx[done]] = vd[done]
            keep = ~done
            idx = idx[keep]
            vd, lo, hi, i_t, il, log_i0, i0, gsh, a, r, di, done = (
                x[keep] for x in (vd, lo, hi, i_t, il, log_i0, i0, gsh, a, r, di, done)
            )
        # r > 0: the root is right of vd; r < 0: left of it.
        lo = np.where(r > 0.0, np.maximum(lo, vd), lo)
        hi = np.where(r < 0.0, np.minimum(hi, vd), hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = vd - r / di
        # The starts make Newton monotone; bisect only if a step leaves the bracket.
        bad = ~((step > lo) & (step < hi))
        if bad.any():
            fallback = np.where(np.isfinite(lo), 0.5 * (lo + hi), hi - np.maximum(1.0, np.abs(hi)))
            step = np.where(bad, fallback, step)
        vd = np.where(done, vd, step)
    out[idx] = vd
    return out.reshape(shape)


def cell_voltage_from_current(
    state: DiodeState,
    current_A: Any,
    *,
    max_iter: int = 60,
    tol_A: float = 1e-12,
    v_min_V: float | None = None,
) -> np.ndarray:
    """Terminal voltage at which each cell carries a given current [V].

    Forward and reverse bias (down to the breakdown asymptote when
    ``breakdown_factor > 0``; purely ohmic and unbounded otherwise).

    Parameters
    ----------
    state : DiodeState
        Cell parameters at operating conditions, shape ``S``.
    current_A : array_like
        Current through each cell [A], broadcastable with ``S`` (e.g. shape
        ``S + (1,)`` against a state mapped to ``S + (n_i,)``).
    max_iter : int, optional
        Iteration cap of the safeguarded Newton solve.
    tol_A : float, optional
        Current residual tolerance [A] (relative to ``1 + |I|``).
    v_min_V : float, optional
        Clamp [V]: voltages that would fall at or below it are returned as
        ``v_min_V`` without being solved (a bypass diode at ``-vf``).

    Returns
    -------
    ndarray
        Terminal voltage ``V = Vd - I Rs`` [V], the broadcast shape.
    """
    i_t = np.asarray(current_A, dtype=float)
    vd = _solve_vd_for_current(i_t, state, max_iter=max_iter, tol_A=tol_A, v_min_V=v_min_V)
    v = vd - i_t * state.resistance_series_ohm
    return v if v_min_V is None else np.maximum(v, v_min_V)


def _solve_vd_for_voltage(
    voltage_V: np.ndarray, st: DiodeState, *, max_iter: int = 100, tol_V: float = 1e-12
) -> np.ndarray:
    """Diode voltage Vd with Vd - Rs I(Vd) = V (monotone increasing in Vd)."""
    il = st.photocurrent_A
    log_i0 = st.log_saturation_current
    gsh = 1.0 / st.resistance_shunt_ohm
    a = st.nNsVth_V
    rs = st.resistance_series_ohm
    vbr, bf, m = st.breakdown_voltage_V, st.breakdown_factor, st.breakdown_exp
    v, il, log_i0, gsh, a, rs = np.broadcast_arrays(voltage_V, il, log_i0, gsh, a, rs)
    vmin = _vd_lower_limit(vbr, bf)
    v_eval = np.maximum(v, vmin) if bf > 0.0 else v
    i_v, _ = _current_at_vd(v_eval, il, log_i0, gsh, a, vbr, bf, m, slope=False)
    # Root Vd* = V + Rs I(Vd*) lies between V and V + Rs I(V).
    # And Vd* <= max(0, V + Rs IL): a positive Vd* means I* < IL.
    lo = np.maximum(np.minimum(v, v + rs * i_v), vmin)
    hi = np.maximum(np.maximum(v, v + rs * i_v), lo)
    hi = np.maximum(np.minimum(hi, np.maximum(0.0, v + rs * il)), lo)
    vd = np.clip(v, lo, hi)
    dx_old = np.abs(hi - lo)
    for _ in range(max_iter):
        i, di = _current_at_vd(vd, il, log_i0, gsh, a, vbr, bf, m)
        g = vd - rs * i - v
        done = np.abs(g) <= tol_V * (1.0 + np.abs(v))
        if np.all(done):
            break
        lo = np.where(g < 0.0, np.maximum(lo, vd), lo)
        hi = np.where(g > 0.0, np.minimum(hi, vd), hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = g / (1.0 - rs * di)
        step = vd - dx
        # Newton unless it leaves the bracket or converges slower than bisection
        # (far beyond Voc the exponential makes Newton crawl by ~nNsVth a step).
        bad = ~((step >= lo) & (step <= hi) & (np.abs(dx) < 0.5 * dx_old))
        dx_old = np.where(bad, 0.5 * (hi - lo), np.abs(dx))
        vd = np.where(done, vd, np.where(bad, 0.5 * (lo + hi), step))
    return vd


def cell_iv(
    sdp: SingleDiodeParameters,
    voltage_V: Any,
    irradiance_W_m2: Any = None,
    temperature_C: Any = None,
) -> np.ndarray:
    """Cell current at given terminal voltages, forward and reverse bias [A].

    Vectorised over cells and voltage points: with irradiance and temperature of
    shape ``S`` (the cells), pass ``voltage_V`` of shape ``S + (n_v,)`` or
    ``(n_v,)`` with ``S`` mapped via a trailing axis (``irradiance[..., None]``);
    any broadcastable combination works.

    Parameters
    ----------
    sdp : SingleDiodeParameters
        Fitted reference parameters.
    voltage_V : array_like
        Terminal voltages [V]. Below ``breakdown_voltage_V - Rs I`` the current
        is unbounded; the result there is the current just above breakdown.
    irradiance_W_m2 : array_like, optional
        Irradiance [W/m2]; the reference irradiance when omitted.
    temperature_C : array_like, optional
        Cell temperature [C]; the reference temperature when omitted.

    Returns
    -------
    ndarray
        Current [A], the broadcast shape of the inputs.
    """
    g = sdp.irradiance_ref_W_m2 if irradiance_W_m2 is None else irradiance_W_m2
    t = sdp.t_ref_C if temperature_C is None else temperature_C
    st = diode_parameters_at(sdp, g, t)
    v = _as_float_array(voltage_V, "voltage_V")
    vd = _solve_vd_for_voltage(v, st)
    i, _ = _current_at_vd(
        vd,
        st.photocurrent_A,
        st.log_saturation_current,
        1.0 / st.resistance_shunt_ohm,
        st.nNsVth_V,
        st.breakdown_voltage_V,
        st.breakdown_factor,
        st.breakdown_exp,
        slope=False,
    )
    return i
