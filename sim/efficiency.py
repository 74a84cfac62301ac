"""PV cell efficiency against temperature and irradiance (BOL and EOL), and the derates.

One table, :class:`EfficiencyTable`: a vendor-style grid ``efficiency(T, G)``
(cell temperature x irradiance) at beginning of life (BOL), with the
end-of-life (EOL) power fraction beside it; read from CSV, interpolated
bilinearly and *clamped* at the edges (never extrapolated).
:func:`default_efficiency_table` builds the built-in grid (saturating cold
gain), :class:`SingleDiodeCorrection` makes the single-diode cell model
(:mod:`lusee_sim.cell`) follow a table, and :class:`Derates` holds the paper's
dust and radiation derates.

CSV formats (:meth:`EfficiencyTable.from_csv` reads both)
--------------------------------------------------------
*Grid* (vendor format). Lines starting with ``#`` and blank lines are
skipped, except a directive ``# eol_fraction: 0.88`` (the EOL/BOL power
ratio; default :data:`EOL_POWER_FRACTION`). The first remaining line is the
header: ``temperature_C`` then one column per irradiance [W m-2], strictly
increasing and > 0. Each further line is one cell temperature [C] (strictly
increasing down the file) then the values: the BOL efficiency as a fraction
in (0, 1) (``quantity="efficiency"``) or relative to the efficiency at 28 C
and 1361 W m-2 (``quantity="relative"``, multiplied by
``reference_efficiency`` on reading)::

    # cell efficiency [-]; rows: temperature_C; columns: irradiance_W_m2
    # eol_fraction: 0.88
    temperature_C,136.1,1361
    -150,0.345,0.369
    28,0.276,0.295
    100,0.229,0.246

One irradiance column is allowed (a temperature-only table).

*Columns* (temperature only, BOL and EOL curves): columns
``temperature_C,efficiency_bol,efficiency_eol`` (others ignored); the EOL
fraction is then the ratio of the two, row by row, and the table has one
irradiance column at 1361 W m-2.

Built-in default
----------------
``eta(T, G) = eta_28 f_T(T) f_G(G)`` with ``eta_28 = 0.2950`` (3G30C BOL at
28 C, AM0 [1]_, :data:`EFFICIENCY_BOL_28C`):

* ``f_T`` (:func:`cold_saturating_temperature_factor`) is the data sheet's
  linear law ``1 - 0.0023 (T - 28 C)`` above a knee at +6.3 C; below it a
  parabola, continuous with its slope, that reaches 1.25 at -150 C and is
  flat (slope 0, 1.2526) at and below -170 C. Triple-junction cells of the
  3G28/3G30 class measured at low temperature reach about 35 % at -150 C, a
  gain of about 1.25x over 28 C, not the 1.41x of the linear coefficient
  (design brief, Electrical facts [2]_). The saturation comes from the
  sub-cell currents: the band gaps widen as the cell cools and the
  current-limiting junction changes. Above 28 C the law is linear to 150 C
  (0.72 of the 28 C value).
* ``f_G`` (:data:`INTENSITY_FACTOR`) is the relative efficiency against
  irradiance at 28 C from the toolkit's own single-diode fit of the 3G30C
  (:func:`lusee_sim.cell.fit_single_diode`; three junctions with ideality 1):
  0.98 at 0.5 sun, 0.93 at 0.1 sun, 0.86 at 0.01 sun, the "modest loss at
  low irradiance" of a good III-V cell; cells not optimised for low
  intensity and low temperature (LILT) show a flat spot in the I-V curve
  [2]_: use a measured table for those.

``default_efficiency_table(gain=None)`` is the data sheet's linear law alone
(temperature only; 0.45 at -200 C), the model before the cold saturation.

BOL, EOL and the radiation derate (no double counting)
------------------------------------------------------
The EOL fraction (:data:`EOL_POWER_FRACTION` = 0.88: the data sheet's
0.87-0.89 of the power left after 1e15 e/cm2 of 1 MeV electrons, a fluence
typical of a long GEO mission [1]_) already *is* a radiation degradation. The
paper's own 5 % radiation derate is its estimate for the much milder
lunar-surface environment of this mission. Applying both would count
radiation twice (0.88 x 0.95 = 0.836). So:

* default (the paper's mission case): the **BOL** efficiency times
  ``(1 - dust) (1 - radiation)`` = 0.95 x 0.95 = 0.9025;
* ``life="eol"``: the EOL efficiency times ``(1 - dust)`` only;
  :meth:`Derates.factor` drops the radiation term unless
  ``radiation_with_eol=True`` (the deliberately stacked worst case).

References
----------
.. [1] AZUR SPACE Solar Power GmbH, "30% Triple Junction GaAs Solar Cell,
   Type: TJ Solar Cell 3G30C - Advanced (80 x 40 mm)", product data sheet
   (BOL and 1e15 e/cm2 EOL electrical parameters at 28 C, AM0: 29.5-30 %,
   -0.23 %/K, 0.87-0.89 of the power left), as summarised in the design
   brief's "Electrical facts"; no DOI.
.. [2] LuSEE-Night design brief (``/work/shared/DESIGN.md``), Electrical facts:
   3G28/3G30-class triple-junction cells measured at low intensity and low
   temperature reach about 35 % at -150 C (1.25x over 28 C); cells not
   optimised for it show a flat spot. No public DOI is given there.
.. [3] De Soto, W., Klein, S. A., Beckman, W. A. (2006), "Improvement and
   validation of a model for photovoltaic array performance", Solar Energy
   80, 78-88 (the translation the correction adjusts).
   https://doi.org/10.1016/j.solener.2005.06.010
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.compiled import writable as _writable
from lusee_geom.errors import InputError

__all__ = [
    "CELL_AREA_M2",
    "CELL_IMP_A",
    "CELL_VMP_V",
    "COLD_FLAT_BELOW_C",
    "COLD_GAIN",
    "COLD_GAIN_TEMPERATURE_C",
    "EFFICIENCY_BOL_28C",
    "EOL_POWER_FRACTION",
    "INTENSITY_FACTOR",
    "INTENSITY_IRRADIANCE_W_M2",
    "POWER_TEMPERATURE_COEFFICIENT_PER_K",
    "REFERENCE_IRRADIANCE_W_M2",
    "REFERENCE_TEMPERATURE_C",
    "Derates",
    "EfficiencyTable",
    "Life",
    "SingleDiodeCorrection",
    "cold_saturating_temperature_factor",
    "default_efficiency_table",
    "efficiency_table",
]

Life = Literal["bol", "eol"]
Quantity = Literal["efficiency", "relative"]

#: Reference temperature of space cell data sheets [C].
REFERENCE_TEMPERATURE_C: float = 28.0

#: Reference irradiance of the table's relative values [W m-2] (AM0, 1 au).
REFERENCE_IRRADIANCE_W_M2: float = 1361.0

#: 3G30C cell area [m2] (30.18 cm2, 80 x 40 mm with cropped corners).
CELL_AREA_M2: float = 30.18e-4

#: 3G30C maximum-power voltage at 28 C, AM0, BOL [V].
CELL_VMP_V: float = 2.409

#: 3G30C maximum-power current at 28 C, AM0, BOL [A].
CELL_IMP_A: float = 0.503

#: BOL efficiency at 28 C: ``Vmp Imp / (A S)`` with S = 1361 W m-2, i.e.
#: 1.2117 W / 4.1075 W = 0.2950 (rounded), at the bottom of the 29.5-30 %
#: data-sheet class; chosen so that the simple model and a cell model built
#: from Vmp, Imp agree at 28 C and 1 au.
EFFICIENCY_BOL_28C: float = 0.2950

#: Relative power (= efficiency) temperature coefficient [1/K]: -0.23 %/K.
POWER_TEMPERATURE_COEFFICIENT_PER_K: float = -0.0023

#: End-of-life degradation: EOL/BOL power ratio after 1e15 e/cm2 of 1 MeV
#: electrons (AZUR SPACE 3G30C-Advanced data sheet [1]_: 0.87-0.89; 0.88 chosen) [-].
EOL_POWER_FRACTION: float = 0.88

#: Efficiency gain over 28 C at :data:`COLD_GAIN_TEMPERATURE_C` (-150 C) [-]: 3G28/3G30-class
#: cells measured at low intensity and low temperature (design brief [2]_), not the
#: linear coefficient's 1.41.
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
#: :mod:`lusee_sim.cell` (``tests/test_cell_efficiency.py`` recomputes it) [-].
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
_COLUMNS = ("temperature_C", "efficiency_bol", "efficiency_eol")
_EOL_DIRECTIVE = "eol_fraction:"


def _check_life(life: str) -> Life:
    if life not in ("bol", "eol"):
        raise InputError(f"expected 'bol' or 'eol', got {life!r}", field="life")
    return life  # type: ignore[return-value]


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


def _eol_array(value: object, n: int, src: str | None) -> float | NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    bad = ~np.isfinite(arr) | (arr <= 0.0) | (arr > 1.0)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.size != n) or bad.any():
        raise InputError(
            f"expected one EOL/BOL power ratio in (0, 1] or one per temperature ({n}), got "
            f"{value!r}",
            source=src,
            field="eol_fraction",
        )
    if arr.ndim == 0:
        return float(arr)
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class EfficiencyTable:
    """PV cell efficiency on a (temperature x irradiance) grid, BOL, with the EOL fraction.

    Parameters
    ----------
    temperature_C : (k,) float [C]
        Strictly increasing, in [-273.15, 200], k >= 2.
    irradiance_W_m2 : (m,) float [W m-2]
        Strictly increasing, > 0, m >= 1 (one column: a temperature-only table).
    efficiency : (k, m) float [-]
        BOL efficiency fractions in (0, 1).
    eol_fraction : float or (k,) float [-]
        EOL/BOL power ratio in (0, 1], one value or one per temperature;
        default :data:`EOL_POWER_FRACTION` (0.88, the data sheet's).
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
    first column's, and so on (never a linear extrapolation). The
    single-diode model is evaluated inside the table's temperature range for
    the same reason (:func:`lusee_sim.power.electrical_inputs`).
    """

    temperature_C: NDArray[np.float64]
    irradiance_W_m2: NDArray[np.float64]
    efficiency: NDArray[np.float64]
    eol_fraction: float | NDArray[np.float64] = EOL_POWER_FRACTION
    source: str | None = field(default=None)

    def __post_init__(self) -> None:
        src = self.source
        t = _axis("temperature_C", self.temperature_C, src, _T_FLOOR_C, _T_CEILING_C)
        g = _axis("irradiance_W_m2", self.irradiance_W_m2, src, 1e-300, np.inf)
        if t.size < 2:
            raise InputError("need at least 2 temperatures", source=src, field="temperature_C")
        try:
            eff = np.asarray(self.efficiency, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"expected numbers: {exc}", source=src, field="efficiency") from exc
        if eff.ndim == 1 and g.size == 1:
            eff = eff[:, None]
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
        object.__setattr__(self, "eol_fraction", _eol_array(self.eol_fraction, t.size, src))

    # ------------------------------------------------------------------ views
    @property
    def efficiency_bol(self) -> NDArray[np.float64]:
        """(k,) BOL efficiency at each temperature, at 1361 W m-2 [-]."""
        return self.at(self.temperature_C, REFERENCE_IRRADIANCE_W_M2, "bol")

    @property
    def efficiency_eol(self) -> NDArray[np.float64]:
        """(k,) EOL efficiency at each temperature, at 1361 W m-2 [-]."""
        return self.at(self.temperature_C, REFERENCE_IRRADIANCE_W_M2, "eol")

    def life_fraction(self, temperature_C: ArrayLike, life: Life = "eol") -> NDArray[np.float64]:
        """Power left at ``life`` against BOL at the cell temperature [-] (1 at BOL)."""
        t = np.asarray(temperature_C, dtype=float)
        if _check_life(life) == "bol":
            return np.ones_like(t)
        eol = self.eol_fraction
        if isinstance(eol, float):
            return np.full_like(t, eol)
        return self.at(t, REFERENCE_IRRADIANCE_W_M2, "eol") / self.at(t, REFERENCE_IRRADIANCE_W_M2)

    # ------------------------------------------------------------------ CSV
    @classmethod
    def from_csv(
        cls,
        path: str | os.PathLike[str],
        *,
        quantity: Quantity = "efficiency",
        reference_efficiency: float = EFFICIENCY_BOL_28C,
    ) -> EfficiencyTable:
        """Read a table in either CSV format of the module (grid or columns).

        Parameters
        ----------
        path : str or path-like
        quantity : {"efficiency", "relative"}
            What a grid's values are: BOL efficiency fractions, or efficiency
            relative to the cell's at 28 C and 1361 W m-2.
        reference_efficiency : float [-]
            Multiplies relative values (default 0.2950, 3G30C BOL at 28 C).

        Returns
        -------
        EfficiencyTable

        Raises
        ------
        InputError
            Naming the file, the line (or row) and the column and what was
            expected: unreadable file, a header that starts with neither
            ``temperature_C`` and irradiances nor the columns
            ``temperature_C,efficiency_bol,efficiency_eol``, irradiances that
            are not increasing numbers > 0, a row with the wrong number of
            values, a value that is not a number or out of range, temperatures
            not increasing, EOL above BOL, a bad ``eol_fraction`` directive.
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
        rows = []
        eol: float = EOL_POWER_FRACTION
        for n, cells in enumerate(csv.reader(text.splitlines()), 1):
            if not cells or not any(c.strip() for c in cells):
                continue
            first = cells[0].strip()
            if first.startswith("#"):
                body = ",".join(cells).lstrip("#").strip()
                if body.lower().startswith(_EOL_DIRECTIVE):
                    value = body[len(_EOL_DIRECTIVE) :].strip()
                    try:
                        eol = float(value)
                    except ValueError:
                        eol = math.nan
                    if not (math.isfinite(eol) and 0.0 < eol <= 1.0):
                        raise InputError(
                            f"line {n}: {value!r}; expected '# eol_fraction: X' with X in (0, 1]",
                            source=src,
                            field="eol_fraction",
                        )
                continue
            rows.append((n, [c.strip() for c in cells]))
        if not rows:
            raise InputError(
                "no header; expected 'temperature_C,<irradiance W/m2>,...' or "
                "'temperature_C,efficiency_bol,efficiency_eol'",
                source=src,
            )
        line, header = rows[0]
        if "efficiency_bol" in header or "efficiency_eol" in header:
            return cls._from_columns(path, src)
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
        irr: list[float] = []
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
        return cls(np.array(temps), np.array(irr), eff, eol, source=src)

    @classmethod
    def _from_columns(cls, path: str | os.PathLike[str], src: str) -> EfficiencyTable:
        """The columns format: ``temperature_C,efficiency_bol,efficiency_eol``."""
        from lusee_geom.fileio import read_csv_columns

        v = read_csv_columns(path, dict.fromkeys(_COLUMNS), what="efficiency table")
        t, bol, eol = (np.asarray(v[c], dtype=float) for c in _COLUMNS)
        if t.size < 2:
            raise InputError(
                f"need at least 2 rows to interpolate, got {t.size}",
                source=src,
                field="temperature_C",
            )
        step = np.diff(t)
        if np.any(step <= 0.0):
            i = int(np.flatnonzero(step <= 0.0)[0]) + 1
            raise InputError(
                f"row {i + 1}: {t[i]!r} C does not follow row {i} ({t[i - 1]!r} C); "
                "expected strictly increasing temperatures",
                source=src,
                field="temperature_C",
            )
        for name, arr in (("efficiency_bol", bol), ("efficiency_eol", eol)):
            bad = ~np.isfinite(arr) | (arr <= 0.0) | (arr >= 1.0)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise InputError(f"row {i + 1}: {arr[i]!r} outside (0, 1)", source=src, field=name)
        above = eol > bol
        if above.any():
            i = int(np.flatnonzero(above)[0])
            raise InputError(
                f"row {i + 1}: {eol[i]!r} is above efficiency_bol of the same row",
                source=src,
                field="efficiency_eol",
            )
        return cls(t, np.array([REFERENCE_IRRADIANCE_W_M2]), bol, eol / bol, source=src)

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the table atomically; :meth:`from_csv` reads it back.

        The grid format with its ``# eol_fraction`` directive, or, for a
        temperature-only table with one EOL fraction per temperature, the
        columns format.
        """
        from lusee_geom.fileio import write_text_atomic

        if not isinstance(self.eol_fraction, float):
            if self.irradiance_W_m2.size != 1:  # not built by this module's readers
                raise InputError(
                    "a per-temperature EOL fraction is written for a temperature-only table",
                    field="eol_fraction",
                )
            lines = [",".join(_COLUMNS)]
            for t, b, e in zip(
                self.temperature_C, self.efficiency[:, 0], self.efficiency_eol, strict=True
            ):
                lines.append(f"{float(t)!r},{float(b)!r},{float(e)!r}")
        else:
            lines = [
                "# cell efficiency [-]; rows: temperature_C; columns: irradiance_W_m2",
                f"# {_EOL_DIRECTIVE} {self.eol_fraction!r}",
                ",".join(["temperature_C", *(repr(float(g)) for g in self.irradiance_W_m2)]),
            ]
            for t, row in zip(self.temperature_C, self.efficiency, strict=True):
                lines.append(",".join([repr(float(t)), *(repr(float(v)) for v in row)]))
        write_text_atomic(path, "\n".join(lines) + "\n")
        return Path(path)

    def to_frame(self):  # -> pandas.DataFrame
        """One row per temperature and irradiance: ``temperature_C, irradiance_W_m2,
        efficiency_bol, efficiency_eol``."""
        import pandas as pd

        tt, gg = np.meshgrid(self.temperature_C, self.irradiance_W_m2, indexing="ij")
        return pd.DataFrame(
            {
                "temperature_C": tt.ravel(),
                "irradiance_W_m2": gg.ravel(),
                "efficiency_bol": self.at(tt, gg, "bol").ravel(),
                "efficiency_eol": self.at(tt, gg, "eol").ravel(),
            }
        )

    # ------------------------------------------------------------------ evaluation
    def at(
        self,
        temperature_C: ArrayLike,
        irradiance_W_m2: ArrayLike = REFERENCE_IRRADIANCE_W_M2,
        life: Life = "bol",
    ) -> NDArray[np.float64]:
        """Efficiency, bilinear in (T, G), clamped at the grid's edges.

        Parameters
        ----------
        temperature_C : (...) float [C]
            E.g. (n_t, n_cells).
        irradiance_W_m2 : (...) float [W m-2]
            Broadcast against ``temperature_C``; default 1361.
        life : {"bol", "eol"}

        Returns
        -------
        (...) float [-]
            The broadcast shape.

        Raises
        ------
        InputError
            Non-finite temperatures, negative or non-finite irradiance, an
            unknown ``life``.
        """
        if isinstance(irradiance_W_m2, str):  # at(T, "eol"): the temperature-only call
            life, irradiance_W_m2 = irradiance_W_m2, REFERENCE_IRRADIANCE_W_M2  # type: ignore[assignment]
        _check_life(life)
        t = np.asarray(temperature_C, dtype=float)
        g = np.asarray(irradiance_W_m2, dtype=float)
        if not np.all(np.isfinite(t)):
            raise InputError("expected finite temperatures", field="temperature_C")
        if not np.all(np.isfinite(g)) or np.any(g < 0.0):
            raise InputError("expected finite irradiance >= 0", field="irradiance_W_m2")
        t, g = np.broadcast_arrays(t, g)
        ti, tw = _bracket(self.temperature_C, t)
        eff = self.efficiency
        eol = self.eol_fraction
        if life == "eol" and not isinstance(eol, float):  # EOL nodes, interpolated as given
            eff = eff * eol[:, None]
        if self.irradiance_W_m2.size == 1:
            col = eff[:, 0]
            out = col[ti] * (1.0 - tw) + col[ti + 1] * tw
        else:
            gi, gw = _bracket(self.irradiance_W_m2, g)
            lo = eff[ti, gi] * (1.0 - gw) + eff[ti, gi + 1] * gw
            hi = eff[ti + 1, gi] * (1.0 - gw) + eff[ti + 1, gi + 1] * gw
            out = lo * (1.0 - tw) + hi * tw
        return out * eol if life == "eol" and isinstance(eol, float) else out

    def relative(
        self, temperature_C: ArrayLike, irradiance_W_m2: ArrayLike = REFERENCE_IRRADIANCE_W_M2
    ) -> NDArray[np.float64]:
        """BOL efficiency relative to the table's at 28 C and 1361 W m-2 [-]."""
        ref = float(self.at(REFERENCE_TEMPERATURE_C, REFERENCE_IRRADIANCE_W_M2))
        return self.at(temperature_C, irradiance_W_m2) / ref

    def thermal_factor(self, temperature_C: ArrayLike, life: Life = "bol") -> NDArray[np.float64]:
        """Efficiency at 1361 W m-2 relative to the same life's at 28 C [-].

        The paper's "PV thermal efficiency factor": 1 at 28 C, above 1 when
        colder (1.25 at -150 C for the default table).
        """
        ref = float(self.at(REFERENCE_TEMPERATURE_C, REFERENCE_IRRADIANCE_W_M2, life))
        return self.at(temperature_C, REFERENCE_IRRADIANCE_W_M2, life) / ref


def _bracket(nodes: NDArray[np.float64], x: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Index of the left node and the weight of the right one, clamped to the grid."""
    xc = np.clip(x, nodes[0], nodes[-1])
    i = np.clip(np.searchsorted(nodes, xc, side="right") - 1, 0, nodes.size - 2)
    w = (xc - nodes[i]) / (nodes[i + 1] - nodes[i])
    return i, w


def _bilinear_kernel():
    """The compiled loop of :meth:`SingleDiodeCorrection.photocurrent_factor` (the
    same operations as :func:`_bracket` and the bilinear blend, one pass, the same
    floats), or None without the compiled kernels (``lusee_geom.compiled.numba_jit``)."""
    from lusee_geom.compiled import compiled_once

    return compiled_once("lusee_sim.efficiency.bilinear", _build_bilinear)


def compile_photocurrent() -> bool:
    """Compile the photocurrent-factor loop now (in this process), if it is used.

    Returns
    -------
    bool
        Whether the compiled loop is in use (``lusee_geom.compiled.numba_jit``).
    """
    kernel = _bilinear_kernel()
    if kernel is None:
        return False
    nodes = np.array([0.0, 1.0])
    kernel(nodes, nodes.copy(), np.ones((2, 2)), np.zeros(1), np.zeros(1), np.empty(1))
    return True


def _build_bilinear(jit):
    """``loop(tn, gn, k, t, g, out)``: ``out[q] = k(t[q], g[q])`` bilinear on the
    nodes ``tn`` (nt,) x ``gn`` (ng,), clamped. ``jit`` is ``numba.njit(...)`` or
    the identity (the same code run by Python, as the tests do)."""

    @jit
    def bracket(nodes, x):  # pragma: no cover - compiled
        # as _bracket: searchsorted(side="right") - 1 of the clipped value, clipped to
        # [0, n - 2], and the weight (x - x_i) / (x_i+1 - x_i)
        n = nodes.size
        xc = min(max(x, nodes[0]), nodes[n - 1])
        lo = 0
        hi = n
        while lo < hi:  # the first node above xc
            mid = (lo + hi) // 2
            if nodes[mid] <= xc:
                lo = mid + 1
            else:
                hi = mid
        i = min(max(lo - 1, 0), n - 2)
        return i, (xc - nodes[i]) / (nodes[i + 1] - nodes[i])

    @jit
    def loop(tn, gn, k, t, g, out):  # pragma: no cover - compiled
        # a value equal to the previous one reuses its index and weight
        t_prev = math.nan
        g_prev = math.nan
        ti, tw, gi, gw = 0, 0.0, 0, 0.0
        for q in range(t.size):
            if t[q] != t_prev:
                t_prev = t[q]
                ti, tw = bracket(tn, t[q])
            if g[q] != g_prev:
                g_prev = g[q]
                gi, gw = bracket(gn, g[q])
            a = k[ti, gi] * (1.0 - gw) + k[ti, gi + 1] * gw
            b = k[ti + 1, gi] * (1.0 - gw) + k[ti + 1, gi + 1] * gw
            out[q] = a * (1.0 - tw) + b * tw
        return out

    return loop


def default_efficiency_table(
    efficiency_28C: float = EFFICIENCY_BOL_28C,
    coefficient_per_K: float = POWER_TEMPERATURE_COEFFICIENT_PER_K,
    gain: float | None = COLD_GAIN,
    eol_fraction: float = EOL_POWER_FRACTION,
    t_min_C: float = -200.0,
    t_max_C: float = 150.0,
    step_C: float = 10.0,
) -> EfficiencyTable:
    """The built-in table: saturating cold gain x single-diode intensity factor.

    ``eta = efficiency_28C x cold_saturating_temperature_factor(T) x f_G(G)``
    on temperatures every ``step_C`` from ``t_min_C`` to ``t_max_C`` plus
    28 C, and the irradiances :data:`INTENSITY_IRRADIANCE_W_M2`; EOL is
    ``eol_fraction`` x BOL. See the module notes for the sources.

    Parameters
    ----------
    efficiency_28C : float [-]
    coefficient_per_K : float [1/K]
    gain : float or None [-]
        Relative efficiency at -150 C (1.25, measured); None for the data
        sheet's linear law alone, temperature only (1.41 at -150 C, 0.45
        at -200 C: the model before the cold saturation).
    eol_fraction : float [-]
    t_min_C, t_max_C, step_C : float [C]

    Returns
    -------
    EfficiencyTable
        1.25 x the 28 C value at -150 C, flat below -170 C.

    Raises
    ------
    InputError
        A bad grid, or parameters giving efficiencies outside (0, 1).
    """
    if not (step_C > 0.0 and t_max_C > t_min_C):
        raise InputError("expected t_min_C < t_max_C and step_C > 0", field="step_C")
    n = int(np.floor((t_max_C - t_min_C) / step_C + 1e-9)) + 1
    t = np.union1d(t_min_C + step_C * np.arange(n), [REFERENCE_TEMPERATURE_C, t_max_C])
    if gain is None:
        bol = efficiency_28C * (1.0 + coefficient_per_K * (t - REFERENCE_TEMPERATURE_C))
        return EfficiencyTable(
            t, np.array([REFERENCE_IRRADIANCE_W_M2]), bol, eol_fraction, source="datasheet"
        )
    f_t = cold_saturating_temperature_factor(t, coefficient_per_K, gain)
    eff = efficiency_28C * np.outer(f_t, INTENSITY_FACTOR)
    return EfficiencyTable(
        t, np.array(INTENSITY_IRRADIANCE_W_M2), eff, eol_fraction, source="built-in"
    )


#: Names of the built-in tables for :func:`efficiency_table` (``pv.efficiency_table``).
BUILTIN_TABLES: tuple[str, ...] = ("builtin", "datasheet")


@lru_cache(maxsize=8)
def _table_cached(name: str, stamp: tuple) -> EfficiencyTable:
    if name == "builtin":
        return default_efficiency_table()
    if name == "datasheet":
        return default_efficiency_table(gain=None)
    return EfficiencyTable.from_csv(name)


def efficiency_table(name: str = "builtin") -> EfficiencyTable:
    """The table a PV configuration names: ``"builtin"`` (the saturating default),
    ``"datasheet"`` (the linear law) or the path of a CSV (read once per content:
    cached on its size and modification time).

    Raises
    ------
    InputError
        A CSV that cannot be read (naming the file, line and column).
    """
    stamp: tuple = ()
    if name not in BUILTIN_TABLES:
        try:
            st = os.stat(name)
            stamp = (st.st_size, st.st_mtime_ns)
        except OSError:
            stamp = ("missing",)
    return _table_cached(name, stamp)


@dataclass(frozen=True, eq=False)
class SingleDiodeCorrection:
    """Photocurrent factor that makes the single-diode cell follow an efficiency table.

    DeSoto's translation (:func:`lusee_sim.cell.diode_parameters_at`) extrapolates
    the data-sheet coefficients: at -150 C the 3G30C model gives 1.35x its
    28 C power, the default table 1.25x. The cold saturation of GaInP/GaAs/Ge
    cells comes from the sub-cell currents (the band gaps widen as the cell
    cools and the current-limiting junction changes), not from the voltage,
    so the correction scales the photocurrent: the cell model is evaluated at
    the *effective* irradiance ``k(T, G) G``. ``k`` is solved at the table's
    nodes (temperature x irradiance) so that the model's MPP power relative
    to 28 C and 1361 W m-2 equals the table's relative efficiency times
    ``G / 1361``; between nodes it is interpolated bilinearly, outside them
    clamped. The diode voltages (Voc, Vmp rising to about 3.7 V per cell at
    -180 C) keep DeSoto's band-gap physics, which is what the converter's
    input window needs.

    Build with :meth:`fit`; use :meth:`effective_irradiance_W_m2`.

    Attributes
    ----------
    temperature_C : (k,) float [C]
    irradiance_W_m2 : (m,) float [W m-2]
    factor : (k, m) float [-]
        ``k(T, G)`` at the nodes (about 0.93 at -150 C, 1.0 at 28 C and
        1361 W m-2).
    """

    temperature_C: NDArray[np.float64]
    irradiance_W_m2: NDArray[np.float64]
    factor: NDArray[np.float64]

    @classmethod
    def fit(cls, table: EfficiencyTable | None = None, cell=None) -> SingleDiodeCorrection:
        """Solve ``k(T, G)`` at the table's nodes (vectorised bisection).

        Parameters
        ----------
        table : EfficiencyTable, optional
            Default :func:`default_efficiency_table`.
        cell : lusee_sim.cell.CellParameters or SingleDiodeParameters, optional
            Default the 3G30C.

        Returns
        -------
        SingleDiodeCorrection
        """
        from lusee_sim.cell import CellParameters, fit_single_diode
        from lusee_sim.string import cell_mpp

        tab = default_efficiency_table() if table is None else table
        if cell is None or isinstance(cell, CellParameters):
            sdp = fit_single_diode(cell)
        else:
            sdp = cell
        g_ref = REFERENCE_IRRADIANCE_W_M2
        tt, gg = np.meshgrid(tab.temperature_C, tab.irradiance_W_m2, indexing="ij")
        if tab.irradiance_W_m2.size == 1:  # temperature only: the curve at 1361 W m-2
            gg = np.full_like(tt, g_ref)
        target = tab.relative(tt, gg) * gg / g_ref
        p_ref = float(cell_mpp(sdp, g_ref, REFERENCE_TEMPERATURE_C)[2])
        lo = np.full(tt.shape, 0.05)
        hi = np.full(tt.shape, 3.0)
        for _ in range(45):  # P(k) is increasing in k
            mid = 0.5 * (lo + hi)
            p = cell_mpp(sdp, gg * mid, tt)[2] / p_ref
            above = p > target
            hi = np.where(above, mid, hi)
            lo = np.where(above, lo, mid)
        k = 0.5 * (lo + hi)
        k.setflags(write=False)
        return cls(tab.temperature_C.copy(), tab.irradiance_W_m2.copy(), k)

    def photocurrent_factor(
        self, temperature_C: ArrayLike, irradiance_W_m2: ArrayLike = REFERENCE_IRRADIANCE_W_M2
    ) -> NDArray[np.float64]:
        """``k(T, G)`` [-], bilinear between nodes, clamped outside."""
        t = np.asarray(temperature_C, dtype=float)
        g = np.asarray(irradiance_W_m2, dtype=float)
        t, g = np.broadcast_arrays(t, g)
        k = self.factor
        kernel = _bilinear_kernel() if self.irradiance_W_m2.size > 1 and t.size > 1024 else None
        if kernel is not None and np.all(np.isfinite(t)) and np.all(np.isfinite(g)):
            out = np.empty(t.shape)
            kernel(  # writable C float64 arrays: the one type compile_photocurrent makes
                *(_writable(x) for x in (self.temperature_C, self.irradiance_W_m2, k)),
                _writable(t).reshape(-1),
                _writable(g).reshape(-1),
                out.reshape(-1),
            )
            return out
        ti, tw = _bracket(self.temperature_C, t)
        if self.irradiance_W_m2.size == 1:
            return k[ti, 0] * (1.0 - tw) + k[ti + 1, 0] * tw
        gi, gw = _bracket(self.irradiance_W_m2, g)
        lo = k[ti, gi] * (1.0 - gw) + k[ti, gi + 1] * gw
        hi = k[ti + 1, gi] * (1.0 - gw) + k[ti + 1, gi + 1] * gw
        return lo * (1.0 - tw) + hi * tw

    def effective_irradiance_W_m2(
        self, irradiance_W_m2: ArrayLike, temperature_C: ArrayLike
    ) -> NDArray[np.float64]:
        """Irradiance to hand the single-diode model in place of ``G`` [W m-2].

        ``string_mpp(cell, corr.effective_irradiance_W_m2(G, T), T)``.
        """
        g = np.asarray(irradiance_W_m2, dtype=float)
        return g * self.photocurrent_factor(temperature_C, g)


def _derate_field(name: str, value: object) -> float | dict[str, float] | NDArray[np.float64]:
    def check(v: object, where: str) -> float:
        try:
            x = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise InputError(f"{where}: expected a number, got {v!r}", field=name) from exc
        if not (np.isfinite(x) and 0.0 <= x < 1.0):
            raise InputError(f"{where}: {x!r} outside [0, 1)", field=name)
        return x

    if isinstance(value, Mapping):
        return {str(k): check(v, f"panel {k!r}") for k, v in value.items()}
    arr = np.asarray(value)
    if arr.ndim == 0:
        return check(arr.item(), "value")
    if arr.ndim != 1:
        raise InputError(f"expected a number, a dict or (n_cells,), got {arr.shape}", field=name)
    out = np.array([check(v, f"cell {i}") for i, v in enumerate(arr.tolist())], dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Derates:
    """Dust and radiation derates, global, per panel or per cell.

    Parameters
    ----------
    dust : float, dict or (n_cells,) float
        Fraction of the output lost to dust obscuration, in [0, 1): one
        value, a dict ``panel name -> value`` (it must name every panel
        passed to :meth:`factor`), or one value per cell. Default 0.05
        (paper, at EOL).
    radiation : float, dict or (n_cells,) float
        Fraction lost to radiation degradation, same forms. Default 0.05
        (paper, at EOL). Applied with the BOL efficiency curve only, unless
        ``radiation_with_eol``.
    radiation_with_eol : bool
        Also apply ``radiation`` with the vendor EOL curve (double counting,
        a deliberately stacked worst case). Default False.

    Raises
    ------
    InputError
        For values outside [0, 1) (field ``dust`` or ``radiation``).

    Notes
    -----
    Why radiation is dropped with the EOL curve: see :mod:`lusee_sim.efficiency`.
    """

    dust: float | Mapping[str, float] | ArrayLike = 0.05
    radiation: float | Mapping[str, float] | ArrayLike = 0.05
    radiation_with_eol: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "dust", _derate_field("dust", self.dust))
        object.__setattr__(self, "radiation", _derate_field("radiation", self.radiation))
        object.__setattr__(self, "radiation_with_eol", bool(self.radiation_with_eol))

    @staticmethod
    def _per_cell(name: str, value: object, panel: NDArray[np.str_]) -> NDArray[np.float64]:
        n = panel.shape[0]
        if isinstance(value, dict):
            missing = sorted(set(panel.tolist()) - set(value))
            if missing:
                raise InputError(
                    f"no value for panel(s) {', '.join(missing)}; given for "
                    f"{', '.join(value) or 'none'}",
                    field=name,
                )
            return np.array([value[p] for p in panel.tolist()], dtype=float)
        if isinstance(value, np.ndarray):
            if value.shape != (n,):
                raise InputError(f"{value.size} per-cell values for {n} cells", field=name)
            return value.astype(float, copy=True)
        return np.full(n, float(value))  # type: ignore[arg-type]

    def dust_fraction(self, panel: ArrayLike) -> NDArray[np.float64]:
        """Dust loss per cell, (n_cells,), from the cells' panel names."""
        return self._per_cell("dust", self.dust, np.atleast_1d(np.asarray(panel, dtype=str)))

    def radiation_fraction(self, panel: ArrayLike, life: Life = "bol") -> NDArray[np.float64]:
        """Radiation loss per cell, (n_cells,); 0 with ``life="eol"`` unless stacked."""
        p = np.atleast_1d(np.asarray(panel, dtype=str))
        if _check_life(life) == "eol" and not self.radiation_with_eol:
            return np.zeros(p.shape[0])
        return self._per_cell("radiation", self.radiation, p)

    def factor(self, panel: ArrayLike, life: Life = "bol") -> NDArray[np.float64]:
        """Output multiplier per cell: ``(1 - dust) (1 - radiation)``.

        Parameters
        ----------
        panel : (n_cells,) str
            Panel name of each cell (e.g. ``Layout.panel``).
        life : {"bol", "eol"}
            The efficiency curve it will multiply; with ``"eol"`` the
            radiation term is left out (already in the vendor EOL curve)
            unless ``radiation_with_eol``.

        Returns
        -------
        (n_cells,) float
            In (0, 1]; 0.9025 for the defaults with ``life="bol"``.

        Raises
        ------
        InputError
            A per-panel dict that misses a panel, or a per-cell array of the
            wrong length (field ``dust`` or ``radiation``); an unknown life.
        """
        return (1.0 - self.dust_fraction(panel)) * (1.0 - self.radiation_fraction(panel, life))
