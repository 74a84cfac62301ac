"""Cell efficiency against temperature and irradiance, with a saturating cold gain.

:class:`CellEfficiencyTable` holds a vendor-style grid ``efficiency(T, G)``
(cell temperature x irradiance), read from CSV, interpolated bilinearly and
*clamped* at the edges (never extrapolated linearly).
:func:`default_cell_efficiency_table` builds the built-in grid, and
:class:`SingleDiodeCorrection` makes the single-diode cell model
(:mod:`sim.cell`) follow the table's temperature behaviour.

CSV format
----------
Lines starting with ``#`` and blank lines are skipped. The first remaining
line is the header: ``temperature_C`` then one column per irradiance
[W m-2], strictly increasing and > 0. Each further line is one cell
temperature [C] (strictly increasing down the file) then the values: the
efficiency as a fraction in (0, 1) (``quantity="efficiency"``) or relative to
the efficiency at 28 C and 1361 W m-2 (``quantity="relative"``, multiplied by
``reference_efficiency`` on reading)::

    # cell efficiency [-]; rows: temperature_C; columns: irradiance_W_m2
    temperature_C,136.1,1361
    -150,0.345,0.369
    28,0.276,0.295
    100,0.229,0.246

One irradiance column is allowed (a temperature-only table).

Built-in default
----------------
``eta(T, G) = eta_28 f_T(T) f_G(G)`` with ``eta_28 = 0.2950`` (3G30C BOL at
28 C, AM0 [2]_, :data:`sim.efficiency.EFFICIENCY_BOL_28C`):

* ``f_T`` (:func:`cold_saturating_temperature_factor`) is the data sheet's
  linear law ``1 - 0.0023 (T - 28 C)`` above a knee at +6.3 C; below it a
  parabola, continuous with its slope, that reaches 1.25 at -150 C and is
  flat (slope 0, 1.2526) at and below -170 C. Triple-junction cells of the
  3G28/3G30 class measured at low temperature reach about 35 % at -150 C, a
  gain of about 1.25x over 28 C, not the 1.41x of the linear coefficient
  (design brief, Electrical facts [1]_). The saturation comes from the
  sub-cell currents: the band gaps widen as the cell cools and the
  current-limiting junction changes. Above 28 C the law is linear
  to 150 C (0.72 of the 28 C value).
* ``f_G`` (:data:`INTENSITY_FACTOR`) is the relative efficiency against
  irradiance at 28 C from the toolkit's own single-diode fit of the 3G30C
  (:func:`sim.cell.fit_single_diode`; three junctions with ideality 1):
  the open-circuit voltage falls by ``3 kT/q ln(G_ref / G)`` at low light,
  partly recovered by a smaller series-resistance loss: 0.98 at 0.5 sun,
  0.93 at 0.1 sun, 0.86 at 0.01 sun. This is the "modest loss at low
  irradiance" of a good III-V cell; real cells with shunt defects lose
  more below about 0.05 sun, and cells not optimised for low intensity and
  low temperature (LILT) show a flat spot in the I-V curve [1]_: use a
  measured table for those.

The separable product is a stand-in; a vendor table with temperature-
irradiance interaction replaces it through :meth:`CellEfficiencyTable.from_csv`.

References
----------
.. [1] LuSEE-Night design brief (``/work/shared/DESIGN.md``), Electrical facts:
   3G28/3G30-class triple-junction cells measured at low intensity and low
   temperature reach about 35 % at -150 C (1.25x over 28 C); cells not
   optimised for it show a flat spot. No public DOI is given there.
.. [2] AZUR SPACE, "30% Triple Junction GaAs Solar Cell, Type 3G30C-Advanced"
   data sheet: 29.5-30 % BOL at 28 C AM0, power coefficient -0.23 %/K (no DOI).
.. [3] De Soto, W., Klein, S. A., Beckman, W. A. (2006), "Improvement and
   validation of a model for photovoltaic array performance", Solar Energy
   80, 78-88 (the translation the correction adjusts).
   https://doi.org/10.1016/j.solener.2005.06.010
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError
from sim.efficiency import (
    EFFICIENCY_BOL_28C,
    EOL_POWER_FRACTION,
    POWER_TEMPERATURE_COEFFICIENT_PER_K,
    REFERENCE_TEMPERATURE_C,
    EfficiencyTable,
)

__all__ = [
    "COLD_FLAT_BELOW_C",
    "COLD_GAIN",
    "COLD_GAIN_TEMPERATURE_C",
    "INTENSITY_FACTOR",
    "INTENSITY_IRRADIANCE_W_M2",
    "REFERENCE_IRRADIANCE_W_M2",
    "CellEfficiencyTable",
    "SingleDiodeCorrection",
    "cold_saturating_temperature_factor",
    "default_cell_efficiency_table",
]

#: Reference irradiance of the table's relative values [W m-2] (AM0, 1 au).
REFERENCE_IRRADIANCE_W_M2: float = 1361.0

#: Efficiency gain over 28 C measured at :data:`COLD_GAIN_TEMPERATURE_C` [-].
COLD_GAIN: float = 1.25

#: Temperature of the measured cold gain [C].
COLD_GAIN_TEMPERATURE_C: float = -150.0

#: Below this temperature the default efficiency is flat [C].
COLD_FLAT_BELOW_C: float = -170.0

#: Irradiances of the default intensity factor [W m-2] (0.01 to 1.1 sun).
INTENSITY_IRRADIANCE_W_M2: tuple[float, ...] = (
    13.61,
    27.22,
    68.05,
    136.1,
    272.2,
    680.5,
    1020.75,
    1361.0,
    1500.0,
)

#: Efficiency relative to 1361 W m-2 at 28 C, from the 3G30C single-diode fit of
#: :mod:`sim.cell` (``tests/test_cell_efficiency.py`` recomputes it) [-].
INTENSITY_FACTOR: tuple[float, ...] = (
    0.86063,
    0.88283,
    0.91204,
    0.93392,
    0.95535,
    0.98218,
    0.99299,
    1.0,
    1.00221,
)

_T_FLOOR_C = -273.15
_T_CEILING_C = 200.0

Quantity = Literal["efficiency", "relative"]


def cold_saturating_temperature_factor(
    temperature_C: ArrayLike,
    coefficient_per_K: float = POWER_TEMPERATURE_COEFFICIENT_PER_K,
    gain: float = COLD_GAIN,
    gain_temperature_C: float = COLD_GAIN_TEMPERATURE_C,
    flat_below_C: float = COLD_FLAT_BELOW_C,
    reference_C: float = REFERENCE_TEMPERATURE_C,
) -> NDArray[np.float64]:
    """Efficiency relative to ``reference_C``: linear near it, saturating cold.

    ``f = 1 + b (T_ref - T)`` (``b = -coefficient_per_K``) above a knee
    ``T_1``; ``f = f_flat - c (T - T_flat)**2`` on ``[T_flat, T_1]``; ``f =
    f_flat`` below ``T_flat``. ``c = b / (2 (T_1 - T_flat))`` makes the slope
    continuous at the knee, and ``T_1`` is the root (the wider of two) that
    puts ``f(gain_temperature_C) = gain``: with the defaults ``T_1 = +6.3 C``
    and ``f_flat = 1.2526``.

    Parameters
    ----------
    temperature_C : (...) float [C]
    coefficient_per_K : float [1/K]
        Data-sheet power coefficient at the reference (negative); -0.0023.
    gain : float [-]
        Relative efficiency at ``gain_temperature_C`` (1.25, measured).
    gain_temperature_C, flat_below_C, reference_C : float [C]
        -150, -170 and 28 C; ``flat_below_C < gain_temperature_C < reference_C``.

    Returns
    -------
    (...) float [-]

    Raises
    ------
    InputError
        If no knee between ``gain_temperature_C`` and ``reference_C`` fits the
        three conditions (the gain is above the linear law's or too small).
    """
    b = -float(coefficient_per_K)
    if not (b > 0.0 and flat_below_C < gain_temperature_C < reference_C):
        raise InputError(
            "expected a negative coefficient and flat_below_C < gain_temperature_C < reference_C",
            field="coefficient_per_K",
        )
    d = gain_temperature_C - flat_below_C
    big_d = reference_C - flat_below_C
    half = big_d - (gain - 1.0) / b
    disc = half * half - d * d
    u = half + math.sqrt(disc) if disc >= 0.0 else math.nan
    if not (np.isfinite(u) and d <= u <= big_d):
        raise InputError(
            f"gain {gain} at {gain_temperature_C} C does not fit a saturating curve under the "
            f"linear law ({1 + b * (reference_C - gain_temperature_C):.3f} there)",
            field="gain",
        )
    t_knee = flat_below_C + u
    c = b / (2.0 * u)
    f_knee = 1.0 + b * (reference_C - t_knee)
    f_flat = f_knee + c * u * u
    t = np.asarray(temperature_C, dtype=float)
    tc = np.maximum(t, flat_below_C)
    quad = f_flat - c * (tc - flat_below_C) ** 2
    return np.where(t >= t_knee, 1.0 + b * (reference_C - t), quad)


def _axis(name: str, values: ArrayLike, src: str | None, lo: float, hi: float) -> NDArray:
    try:
        v = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected numbers: {exc}", source=src, field=name) from exc
    bad = ~np.isfinite(v) | (v < lo) | (v > hi)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"value {i + 1}: {v[i]!r} outside [{lo:g}, {hi:g}]", source=src, field=name
        )
    if np.any(np.diff(v) <= 0.0):
        i = int(np.flatnonzero(np.diff(v) <= 0.0)[0]) + 1
        raise InputError(
            f"value {i + 1}: {v[i]!r} does not follow {v[i - 1]!r}; expected "
            "strictly increasing values",
            source=src,
            field=name,
        )
    v.setflags(write=False)
    return v


@dataclass(frozen=True, eq=False)
class CellEfficiencyTable:
    """Cell efficiency on a (temperature x irradiance) grid.

    Parameters
    ----------
    temperature_C : (k,) float [C]
        Strictly increasing, in [-273.15, 200], k >= 2.
    irradiance_W_m2 : (m,) float [W m-2]
        Strictly increasing, > 0, m >= 1.
    efficiency : (k, m) float [-]
        Efficiency fractions in (0, 1).
    source : str, optional
        File name, for error messages.

    Raises
    ------
    InputError
        Naming the source and the field (and the position) of the first bad
        value.

    Notes
    -----
    :meth:`at` interpolates bilinearly and clamps outside the grid: below the
    first temperature the first row's values, below the first irradiance the
    first column's, and so on (never a linear extrapolation).
    """

    temperature_C: NDArray[np.float64]
    irradiance_W_m2: NDArray[np.float64]
    efficiency: NDArray[np.float64]
    source: str | None = field(default=None)

    def __post_init__(self) -> None:
        src = self.source
        t = _axis("temperature_C", self.temperature_C, src, _T_FLOOR_C, _T_CEILING_C)
        g = _axis("irradiance_W_m2", self.irradiance_W_m2, src, 1e-300, np.inf)
        if t.size < 2:
            raise InputError("need at least 2 temperatures", source=src, field="temperature_C")
        eff = np.asarray(self.efficiency, dtype=float)
        if eff.shape != (t.size, g.size):
            raise InputError(
                f"expected shape ({t.size}, {g.size}), got {eff.shape}",
                source=src,
                field="efficiency",
            )
        bad = ~np.isfinite(eff) | (eff <= 0.0) | (eff >= 1.0)
        if bad.any():
            i, j = (int(x[0]) for x in np.nonzero(bad))
            raise InputError(
                f"{eff[i, j]!r} at {t[i]:g} C, {g[j]:g} W/m2 is outside (0, 1)",
                source=src,
                field="efficiency",
            )
        eff = eff.copy()
        eff.setflags(write=False)
        object.__setattr__(self, "temperature_C", t)
        object.__setattr__(self, "irradiance_W_m2", g)
        object.__setattr__(self, "efficiency", eff)

    # ------------------------------------------------------------------ CSV
    @classmethod
    def from_csv(
        cls,
        path: str | os.PathLike[str],
        *,
        quantity: Quantity = "efficiency",
        reference_efficiency: float = EFFICIENCY_BOL_28C,
    ) -> CellEfficiencyTable:
        """Read a grid in the module's CSV format.

        Parameters
        ----------
        path : str or path-like
        quantity : {"efficiency", "relative"}
            What the values are: efficiency fractions, or efficiency relative
            to the cell's at 28 C and 1361 W m-2.
        reference_efficiency : float [-]
            Multiplies relative values (default 0.2950, 3G30C BOL at 28 C).

        Returns
        -------
        CellEfficiencyTable

        Raises
        ------
        InputError
            Naming the file, the line and the column and what was expected:
            unreadable file, a header that does not start with
            ``temperature_C`` or irradiances that are not increasing numbers
            > 0, a row with the wrong number of values, a value that is not a
            number or out of range, temperatures not increasing.
        """
        src = str(Path(path))
        if quantity not in ("efficiency", "relative"):
            raise InputError(
                f"expected 'efficiency' or 'relative', got {quantity!r}",
                source=src,
                field="quantity",
            )
        try:
            text = Path(path).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise InputError("cannot read the efficiency table: not found", source=src) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read the efficiency table: {exc}", source=src) from None
        rows = [
            (n, [c.strip() for c in cells])
            for n, cells in enumerate(csv.reader(text.splitlines()), 1)
            if cells and any(c.strip() for c in cells) and not cells[0].lstrip().startswith("#")
        ]
        if not rows:
            raise InputError(
                "no header; expected 'temperature_C,<irradiance W/m2>,...'", source=src
            )
        line, header = rows[0]
        if header[0].lower() != "temperature_c":
            raise InputError(
                f"line {line}, column 1: {header[0]!r}; expected the header to start with "
                "temperature_C",
                source=src,
                field="temperature_C",
            )
        if len(header) < 2:
            raise InputError(
                f"line {line}: no irradiance columns; expected "
                "temperature_C,<irradiance W/m2>,...",
                source=src,
                field="irradiance_W_m2",
            )
        irr = []
        for j, cell in enumerate(header[1:], 2):
            try:
                g = float(cell)
            except ValueError:
                g = math.nan
            if not (math.isfinite(g) and g > 0.0) or (irr and g <= irr[-1]):
                raise InputError(
                    f"line {line}, column {j}: {cell!r}; expected an irradiance in W/m2, a "
                    "number > 0 and above the previous column's",
                    source=src,
                    field="irradiance_W_m2",
                )
            irr.append(g)
        hi = 1.0 if quantity == "efficiency" else 1.0 / reference_efficiency
        temps: list[float] = []
        values: list[list[float]] = []
        for line, cells in rows[1:]:
            if len(cells) != len(header):
                raise InputError(
                    f"line {line}: {len(cells)} values; expected {len(header)} "
                    f"(temperature_C and {len(irr)} irradiance columns)",
                    source=src,
                    field="temperature_C",
                )
            try:
                t = float(cells[0])
            except ValueError:
                t = math.nan
            if not (math.isfinite(t) and _T_FLOOR_C <= t <= _T_CEILING_C) or (
                temps and t <= temps[-1]
            ):
                raise InputError(
                    f"line {line}, column 1: {cells[0]!r}; expected a temperature in C in "
                    f"[{_T_FLOOR_C:g}, {_T_CEILING_C:g}], above the previous row's",
                    source=src,
                    field="temperature_C",
                )
            row = []
            for j, cell in enumerate(cells[1:], 2):
                try:
                    v = float(cell)
                except ValueError:
                    v = math.nan
                if not (math.isfinite(v) and 0.0 < v < hi):
                    raise InputError(
                        f"line {line}, column {j} ({irr[j - 2]:g} W/m2): {cell!r}; expected "
                        f"{'an efficiency' if quantity == 'efficiency' else 'a relative value'}"
                        f" in (0, {hi:g})",
                        source=src,
                        field="efficiency",
                    )
                row.append(v)
            temps.append(t)
            values.append(row)
        if len(temps) < 2:
            raise InputError(
                f"{len(temps)} temperature rows; expected at least 2",
                source=src,
                field="temperature_C",
            )
        eff = np.array(values)
        if quantity == "relative":
            eff = eff * reference_efficiency
        return cls(np.array(temps), np.array(irr), eff, source=src)

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the grid in the module's CSV format (atomically); :meth:`from_csv` reads it."""
        from lusee_geom.fileio import write_text_atomic

        lines = [
            "# cell efficiency [-]; rows: temperature_C; columns: irradiance_W_m2",
            ",".join(["temperature_C", *(repr(float(g)) for g in self.irradiance_W_m2)]),
        ]
        for t, row in zip(self.temperature_C, self.efficiency, strict=True):
            lines.append(",".join([repr(float(t)), *(repr(float(v)) for v in row)]))
        write_text_atomic(path, "\n".join(lines) + "\n")
        return Path(path)

    # ------------------------------------------------------------------ evaluation
    def at(
        self, temperature_C: ArrayLike, irradiance_W_m2: ArrayLike = REFERENCE_IRRADIANCE_W_M2
    ) -> NDArray[np.float64]:
        """Efficiency, bilinear in (T, G), clamped at the grid's edges.

        Parameters
        ----------
        temperature_C : (...) float [C]
            E.g. (n_t, n_cells).
        irradiance_W_m2 : (...) float [W m-2]
            Broadcast against ``temperature_C``; default 1361.

        Returns
        -------
        (...) float [-]
            The broadcast shape.
        """
        t = np.asarray(temperature_C, dtype=float)
        g = np.asarray(irradiance_W_m2, dtype=float)
        if not np.all(np.isfinite(t)):
            raise InputError("expected finite temperatures", field="temperature_C")
        if not np.all(np.isfinite(g)) or np.any(g < 0.0):
            raise InputError("expected finite irradiance >= 0", field="irradiance_W_m2")
        t, g = np.broadcast_arrays(t, g)
        ti, tw = _bracket(self.temperature_C, t)
        eff = self.efficiency
        if self.irradiance_W_m2.size == 1:
            col = eff[:, 0]
            return col[ti] * (1.0 - tw) + col[ti + 1] * tw
        gi, gw = _bracket(self.irradiance_W_m2, g)
        lo = eff[ti, gi] * (1.0 - gw) + eff[ti, gi + 1] * gw
        hi = eff[ti + 1, gi] * (1.0 - gw) + eff[ti + 1, gi + 1] * gw
        return lo * (1.0 - tw) + hi * tw

    def relative(
        self, temperature_C: ArrayLike, irradiance_W_m2: ArrayLike = REFERENCE_IRRADIANCE_W_M2
    ) -> NDArray[np.float64]:
        """Efficiency relative to the table's at 28 C and 1361 W m-2 [-]."""
        ref = float(self.at(REFERENCE_TEMPERATURE_C, REFERENCE_IRRADIANCE_W_M2))
        return self.at(temperature_C, irradiance_W_m2) / ref

    def to_efficiency_table(
        self,
        irradiance_W_m2: float = REFERENCE_IRRADIANCE_W_M2,
        eol_fraction: float = EOL_POWER_FRACTION,
    ) -> EfficiencyTable:
        """The temperature curve at one irradiance as a :class:`sim.efficiency.EfficiencyTable`.

        For the existing simple power model (which has no irradiance axis);
        EOL is ``eol_fraction`` x BOL (default 0.88).
        """
        bol = self.at(self.temperature_C, irradiance_W_m2)
        return EfficiencyTable(
            self.temperature_C.copy(), bol, eol_fraction * bol, source=self.source
        )


def _bracket(nodes: NDArray[np.float64], x: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Index of the left node and the weight of the right one, clamped to the grid."""
    xc = np.clip(x, nodes[0], nodes[-1])
    i = np.clip(np.searchsorted(nodes, xc, side="right") - 1, 0, nodes.size - 2)
    w = (xc - nodes[i]) / (nodes[i + 1] - nodes[i])
    return i, w


def default_cell_efficiency_table(
    efficiency_28C: float = EFFICIENCY_BOL_28C,
    coefficient_per_K: float = POWER_TEMPERATURE_COEFFICIENT_PER_K,
    gain: float = COLD_GAIN,
    t_min_C: float = -200.0,
    t_max_C: float = 150.0,
    step_C: float = 10.0,
) -> CellEfficiencyTable:
    """The built-in grid: saturating cold gain x single-diode intensity factor.

    ``eta = efficiency_28C x cold_saturating_temperature_factor(T) x f_G(G)``
    on temperatures every ``step_C`` from ``t_min_C`` to ``t_max_C`` plus
    28 C, and the irradiances :data:`INTENSITY_IRRADIANCE_W_M2`. See the
    module notes for the sources.

    Returns
    -------
    CellEfficiencyTable
        1.25 x the 28 C value at -150 C, flat below -170 C.
    """
    if not (step_C > 0.0 and t_max_C > t_min_C):
        raise InputError("expected t_min_C < t_max_C and step_C > 0", field="step_C")
    n = int(np.floor((t_max_C - t_min_C) / step_C + 1e-9)) + 1
    t = np.union1d(t_min_C + step_C * np.arange(n), [REFERENCE_TEMPERATURE_C, t_max_C])
    f_t = cold_saturating_temperature_factor(t, coefficient_per_K, gain)
    eff = efficiency_28C * np.outer(f_t, INTENSITY_FACTOR)
    return CellEfficiencyTable(
        t, np.array(INTENSITY_IRRADIANCE_W_M2), eff, source="default_cell_efficiency_table"
    )


@dataclass(frozen=True, eq=False)
class SingleDiodeCorrection:
    """Photocurrent factor that makes the single-diode cell follow a table in temperature.

    DeSoto's translation (:func:`sim.cell.diode_parameters_at`) extrapolates
    the data-sheet coefficients: at -150 C the 3G30C model gives 1.35x its
    28 C power, the table 1.25x. The cold saturation of GaInP/GaAs/Ge cells
    comes from the sub-cell currents (the band gaps widen as the cell cools
    and the current-limiting junction changes), not from the voltage, so the
    correction scales the photocurrent: the cell model is evaluated at the
    *effective* irradiance ``k(T) G``. ``k(T)`` is solved at the table's
    temperature nodes so that the model's MPP power at 1361 W m-2 relative to
    28 C equals the table's; between nodes it is interpolated linearly,
    outside them clamped. The diode voltages (Voc, Vmp rising to about
    3.7 V per cell at -180 C) keep DeSoto's band-gap physics, which is what
    the converter's input window needs.

    Build with :meth:`fit`; use :meth:`effective_irradiance_W_m2`.

    Attributes
    ----------
    temperature_C : (k,) float [C]
    factor : (k,) float [-]
        ``k(T)`` at the nodes (about 0.93 at -150 C, 1.0 at 28 C).
    """

    temperature_C: NDArray[np.float64]
    factor: NDArray[np.float64]

    @classmethod
    def fit(cls, table: CellEfficiencyTable | None = None, cell=None) -> SingleDiodeCorrection:
        """Solve ``k(T)`` at the table's temperatures (vectorised bisection).

        Parameters
        ----------
        table : CellEfficiencyTable, optional
            Default :func:`default_cell_efficiency_table`.
        cell : sim.cell.CellParameters or SingleDiodeParameters, optional
            Default the 3G30C.

        Returns
        -------
        SingleDiodeCorrection
        """
        from sim.cell import CellParameters, fit_single_diode
        from sim.string import cell_mpp

        tab = default_cell_efficiency_table() if table is None else table
        if cell is None or isinstance(cell, CellParameters):
            sdp = fit_single_diode(cell)
        else:
            sdp = cell
        g_ref = REFERENCE_IRRADIANCE_W_M2
        t = tab.temperature_C
        target = tab.relative(t, g_ref)
        p_ref = float(cell_mpp(sdp, g_ref, REFERENCE_TEMPERATURE_C)[2])
        lo = np.full(t.size, 0.05)
        hi = np.full(t.size, 3.0)
        for _ in range(50):  # P(k) is increasing in k
            mid = 0.5 * (lo + hi)
            p = cell_mpp(sdp, g_ref * mid, t)[2] / p_ref
            above = p > target
            hi = np.where(above, mid, hi)
            lo = np.where(above, lo, mid)
        k = 0.5 * (lo + hi)
        k.setflags(write=False)
        return cls(t.copy(), k)

    def photocurrent_factor(self, temperature_C: ArrayLike) -> NDArray[np.float64]:
        """``k(T)`` [-], linear between nodes, clamped outside."""
        return np.interp(np.asarray(temperature_C, dtype=float), self.temperature_C, self.factor)

    def effective_irradiance_W_m2(
        self, irradiance_W_m2: ArrayLike, temperature_C: ArrayLike
    ) -> NDArray[np.float64]:
        """Irradiance to hand the single-diode model in place of ``G`` [W m-2].

        ``string_mpp(cell, corr.effective_irradiance_W_m2(G, T), T)``.
        """
        return np.asarray(irradiance_W_m2, dtype=float) * self.photocurrent_factor(temperature_C)
