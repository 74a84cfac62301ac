"""Series strings of cells with bypass diodes: I-V curves and maximum power points.

A string is ``N`` cells in series, each with its own irradiance and temperature
(arrays ``(..., N)``, typically ``(n_t, N)`` or ``(n_t, n_strings, N)``). All
cells carry the string current ``I``; the string voltage is the sum of the cell
voltages at that current, each from the inverse of the cell's single-diode
equation (:func:`lusee_sim.cell.cell_voltage_from_current`, forward and reverse bias).
With a bypass diode across every cell (``bypass_diodes = "per-cell"``) a cell
whose voltage would fall below ``-bypass_vf_V`` is clamped there: the diode
carries the current the cell cannot. Without bypass diodes (``"none"``) a cell
driven beyond its photocurrent goes into reverse bias, down to its breakdown
voltage, and dissipates power.

:func:`string_mpp` finds the GLOBAL maximum power point: a bypassed shaded cell
leaves two (or more) peaks on the P-V curve. P(I) = I g(I), with g the string
voltage, non-increasing in I; it has one local peak at most between two
consecutive distinct cell photocurrents (it drops where a cell's current is
exceeded and that cell goes through its bypass transition to ``-bypass_vf_V``).
Two implementations, chosen by :func:`string_backend`:

* ``"numba"`` (when numba is installed; the ``fast`` extra): compiled scalar
  kernels. Per string, the distinct cells are found, and each interval between
  consecutive photocurrents is split into the bypass transition of the cells
  just exceeded and the part where they are clamped. Segments are searched
  best upper bound first (the segment's largest current times the sum of the
  shunt-free cell voltages at its smallest, no solve) until that bound is below
  the best power found, and a segment is skipped when a tighter bound is: the
  maximum of I times the sum of the shunt-free cell voltages (concave in I:
  its tangent after one Newton step bounds it; the skip changes no result); a
  searched segment is a safeguarded Newton iteration on dP/dI = 0 with the
  analytic derivatives of the single-diode cell (dV/dI = 1/(dI/dVd) - Rs,
  d2V/dI2 = -(d2I/dVd2)/(dI/dVd)^3, 0 for a clamped cell), falling back
  to bisection when a step leaves the bracket, and stopped when a further step
  would gain less than 1e-14 of the power. Each cell voltage is a bracketed
  Newton solve of the diode equation warm-started at the previous root,
  converged to 1e-12 V in the diode voltage. Where the rows are strings over
  consecutive steps (``stride`` strings per step: :func:`string_mpp` and the
  converter pass it), a segment's Newton search starts at the previous step's
  peak of the same string (scaled by the string's largest photocurrent), and
  dP/dI at the segment's low end is evaluated only when a step leads below it:
  about 3.6 string evaluations per string and step against 6.7 from the
  default start, the same peaks within 1e-12 of the power. A fully lit string
  is one segment.
* ``"numpy"`` (no numba, or ``LUSEE_SIM_BACKEND=numpy``): the vectorised
  search, on a uniform current grid plus points at 95, 98 and 99.5 % of every
  cell's photocurrent; the best grid point, and a second local maximum of the
  grid when it is within 5 %, are refined by golden-section search inside
  their segment. Cells of a string with identical irradiance and temperature
  are solved once and weighted, and identical strings once.

``tests/test_string_mpp.py`` checks on random partial shading that the compiled
search's point lies on the curve (an independent solve at its current gives the
same power to 1e-9), is never below a 20 001-point brute force nor below the
grid-and-golden-section search by more than 1e-9 (relative), and equals the
latter to 1e-9 where that search does not miss the peak (it misses peaks by up
to a few 1e-3 on some shading patterns; at irradiances below about 1 W/m2 its
1e-12 A residual tolerance alone moves the power by up to 4e-8). Without bypass
diodes the compiled kernel is used for strings of identical cells only; mixed
strings take the vectorised search, whose reverse-bias segments it also
covers. :func:`string_voltage` (and the curves) use the compiled cell solve
when available; it agrees with the vectorised solver to the latter's
tolerance (about 1e-8 V per cell near short circuit).

The converter's window search (:func:`lusee_sim.converter.track_string_in_window`)
uses the same kernels through :class:`CompiledStrings`: the edge currents
(string voltage equal to a window edge) by a bracketed Newton iteration with the
analytic dV/dI, to 1e-11 V (started at the previous step's root of the same
string), and the in-window maximum by the MPP search cut to the window's current
interval. ``tests/test_converter.py`` checks it against
bisection plus golden section, a 20 001-point brute force inside the window and
scipy's brentq for the edges. Both kernels reuse the previous row's result when
a string repeats it exactly (the next unshaded string of a panel).

:func:`perturb_and_observe` models a naive hill-climbing tracker with a fixed
voltage step that starts from the previous step's operating voltage and can be
trapped on a local peak (it loops over time steps: the tracker has memory).

Field names of :class:`StringOptions` are the keys of the scenario table
``[pv.string]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, fields
from functools import lru_cache
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:  # NamedTuple fields: a module name any reader (pdoc, get_type_hints) imports
    import numpy

from lusee_sim.cell import (
    CellParameters,
    DiodeState,
    SingleDiodeParameters,
    _as_float_array,
    cell_voltage_from_current,
    diode_parameters_at,
    fit_single_diode,
)

from lusee_geom.compiled import BACKEND_ENV, compiled_once, numba_jit
from lusee_geom.compiled import writable as _writable
from lusee_geom.errors import InputError

__all__ = [
    "BACKEND_ENV",
    "BYPASS_MODES",
    "CompiledStrings",
    "IVCurve",
    "OperatingPoint",
    "StringOptions",
    "cell_mpp",
    "compile_kernels",
    "compiled_strings",
    "numba_jit",
    "perturb_and_observe",
    "string_backend",
    "string_iv_curve",
    "string_mpp",
    "string_voltage",
]

#: Allowed values of ``bypass_diodes``.
BYPASS_MODES: tuple[str, ...] = ("per-cell", "none")

#: Fractions of each cell's photocurrent added to the MPP current grid: the local
#: maxima of P(I) sit just below the photocurrent of the cell that limits them.
_KNEE_FRACTIONS = np.array([0.95, 0.98, 0.995])

#: Defaults of :func:`string_mpp`'s vectorised search: current grid points and
#: golden-section iterations.
_MPP_N_GRID = 24
_MPP_N_REFINE = 20

#: Golden ratio conjugate.
_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0

_SOURCE = "[pv.string]"


@dataclass(frozen=True)
class StringOptions:
    """Electrical options of a series string (scenario table ``[pv.string]``).

    Parameters
    ----------
    bypass_diodes : {"per-cell", "none"}
        One bypass diode across every cell, or none.
    bypass_vf_V : float
        Forward drop of a conducting bypass diode [V] (about 0.4 V for a
        Schottky diode), >= 0.
    source : str, optional
        Where the values came from, for error messages.
    """

    bypass_diodes: str = "per-cell"
    bypass_vf_V: float = 0.4
    source: str | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        _check_bypass(self.bypass_diodes, self.bypass_vf_V, self.source)

    @classmethod
    def from_mapping(
        cls, values: Mapping[str, Any], *, source: str | None = None
    ) -> StringOptions:
        """Build from a ``[pv.string]`` table; unknown keys are an error."""
        known = {f.name for f in fields(cls)} - {"source"}
        for key in values:
            if key not in known:
                raise InputError(
                    f"unknown key; expected one of {sorted(known)}",
                    source=source or _SOURCE,
                    field=str(key),
                )
        return cls(**dict(values), source=source)

    def as_kwargs(self) -> dict[str, Any]:
        """``bypass_diodes`` and ``bypass_vf_V`` as keyword arguments."""
        return {"bypass_diodes": self.bypass_diodes, "bypass_vf_V": self.bypass_vf_V}


class IVCurve(NamedTuple):
    """String I-V curve on a current grid; arrays of shape ``(..., n_points)``.

    Attributes
    ----------
    current_A : ndarray
        String current [A] (ascending along the last axis).
    voltage_V : ndarray
        String voltage [V].
    power_W : ndarray
        String power [W].
    """

    current_A: numpy.ndarray
    voltage_V: numpy.ndarray
    power_W: numpy.ndarray


class OperatingPoint(NamedTuple):
    """String operating point per step; arrays of shape ``(...)``.

    Attributes
    ----------
    current_A : ndarray
        String current [A].
    voltage_V : ndarray
        String voltage [V].
    power_W : ndarray
        String power [W] (0 at night).
    """

    current_A: numpy.ndarray
    voltage_V: numpy.ndarray
    power_W: numpy.ndarray


# --------------------------------------------------------------------------- helpers


def _check_bypass(bypass_diodes: Any, bypass_vf_V: Any, source: str | None) -> None:
    src = source or _SOURCE
    if bypass_diodes not in BYPASS_MODES:
        raise InputError(
            f"expected one of {list(BYPASS_MODES)}, got {bypass_diodes!r}",
            source=src,
            field="bypass_diodes",
        )
    if (
        isinstance(bypass_vf_V, bool)
        or not isinstance(bypass_vf_V, int | float | np.floating)
        or not math.isfinite(bypass_vf_V)
        or bypass_vf_V < 0.0
    ):
        raise InputError(
            f"expected a finite number >= 0, got {bypass_vf_V!r}", source=src, field="bypass_vf_V"
        )


@lru_cache(maxsize=32)
def _fit_cached(cell: CellParameters) -> SingleDiodeParameters:
    return fit_single_diode(cell)


def _as_sdp(cell: SingleDiodeParameters | CellParameters | None) -> SingleDiodeParameters:
    if cell is None:
        return _fit_cached(CellParameters())
    if isinstance(cell, CellParameters):
        return _fit_cached(cell)
    if isinstance(cell, SingleDiodeParameters):
        return cell
    raise TypeError(f"expected SingleDiodeParameters or CellParameters, got {type(cell)!r}")


def _cells_state(
    cell: SingleDiodeParameters | CellParameters | None,
    irradiance_W_m2: Any,
    temperature_C: Any,
) -> tuple[DiodeState, np.ndarray, np.ndarray]:
    """Diode state of shape (..., N) plus the broadcast G and T arrays."""
    sdp = _as_sdp(cell)
    g = np.asarray(irradiance_W_m2, dtype=float)
    t = np.asarray(temperature_C, dtype=float)
    if g.ndim < 1:
        raise InputError(
            "expected an array (..., n_cells) with the cells on the last axis",
            field="irradiance_W_m2",
        )
    try:
        g, t = np.broadcast_arrays(g, t)
    except ValueError:
        raise InputError(
            f"shape {np.shape(temperature_C)} does not broadcast with the irradiance "
            f"shape {np.shape(irradiance_W_m2)}",
            field="temperature_C",
        ) from None
    if g.shape[-1] < 1:
        raise InputError("a string needs at least one cell", field="irradiance_W_m2")
    st = diode_parameters_at(sdp, g, t)
    return st, g, t


def _chunks(n_rows: int, per_row: int, budget: int = 1 << 17) -> list[slice]:
    step = max(1, budget // max(per_row, 1))
    return [slice(k, min(k + step, n_rows)) for k in range(0, n_rows, step)]


def _string_v_rows(
    st: DiodeState,
    current_A: np.ndarray,
    bypass: bool,
    vf: float,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """String voltage for rows of cells: st (R, N), current (R, M) -> (R, M).

    ``weights`` (R, N) counts how many identical cells each column stands for.
    """
    kernels = _compiled_kernels()
    if kernels is not None:
        return _string_v_kernel(kernels, st, current_A, bypass, vf, weights)
    st3 = st.map(lambda x: x[:, :, None])
    v = cell_voltage_from_current(st3, current_A[:, None, :], v_min_V=-vf if bypass else None)
    if weights is not None:
        v = v * weights[:, :, None]
    return v.sum(axis=1)


def _unique_cells(g: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct (G, T) cells of each row.

    Returns ``counts`` (R,) distinct cells per row, ``rep`` (R, N) the index of a
    representative cell of each distinct class (classes first, then padding that
    repeats the first class) and ``weights`` (R, N) the class sizes (0 on padding).
    """
    n_rows, n = g.shape
    order = np.lexsort((t, g), axis=-1)
    gs = np.take_along_axis(g, order, 1)
    ts = np.take_along_axis(t, order, 1)
    new = np.ones((n_rows, n), dtype=bool)
    new[:, 1:] = (gs[:, 1:] != gs[:, :-1]) | (ts[:, 1:] != ts[:, :-1])
    gid = np.cumsum(new, axis=1) - 1
    counts = gid[:, -1] + 1
    rows = np.arange(n_rows)[:, None]
    weights = np.bincount((rows * n + gid).ravel(), minlength=n_rows * n).reshape(n_rows, n)
    rep = np.repeat(order[:, :1], n, axis=1)
    r_idx, c_idx = np.nonzero(new)
    rep[r_idx, gid[r_idx, c_idx]] = order[r_idx, c_idx]
    return counts, rep, weights.astype(float)


def _distinct_strings(
    g2: np.ndarray, t2: np.ndarray, st2: DiodeState, rows: np.ndarray
) -> Iterator[tuple[np.ndarray, DiodeState, np.ndarray, np.ndarray]]:
    """Group strings for solving: identical cells once, identical strings once.

    Yields, for each number ``c`` of distinct cells per string, ``(rows_c, st_u,
    w_u, inverse)``: the string rows (indices into ``g2``) with ``c`` distinct
    cells, the diode state (R_u, c) and cell counts (R_u, c) of their distinct
    strings, and ``inverse`` such that string ``rows_c[k]`` is distinct string
    ``inverse[k]``.
    """
    if rows.size == 0:
        return
    counts, rep, weights = _unique_cells(g2[rows], t2[rows])
    for c in np.unique(counts):
        sel = np.nonzero(counts == c)[0]
        rows_c = rows[sel]
        rep_c, w_c = rep[sel, :c], weights[sel, :c]
        g_c = np.take_along_axis(g2[rows_c], rep_c, 1)
        t_c = np.take_along_axis(t2[rows_c], rep_c, 1)
        _, first, inverse = np.unique(
            np.concatenate([g_c, t_c, w_c], axis=1),
            axis=0,
            return_index=True,
            return_inverse=True,
        )
        rows_u, rep_u = rows_c[first], rep_c[first]
        st_u = st2.map(lambda x, r=rows_u, k=rep_u: np.take_along_axis(x[r], k, 1))
        yield rows_c, st_u, w_c[first], inverse.ravel()


def _in_chunks(
    fn: Callable[..., tuple[np.ndarray, ...]],
    st: DiodeState,
    weights: np.ndarray,
    per_row: int,
    *args: Any,
) -> tuple[np.ndarray, ...]:
    """Apply ``fn(st_rows, weights_rows, *args)`` over row chunks and stack."""
    parts = [
        fn(st.map(lambda x, sl=sl: x[sl]), weights[sl], *args)
        for sl in _chunks(weights.shape[0], per_row)
    ]
    return tuple(np.concatenate([q[k] for q in parts]) for k in range(len(parts[0])))


def string_voltage(
    state: DiodeState,
    current_A: Any,
    *,
    bypass_diodes: str = "per-cell",
    bypass_vf_V: float = 0.4,
) -> np.ndarray:
    """String voltage at given string currents [V].

    Parameters
    ----------
    state : DiodeState
        Cell parameters at operating conditions, shape ``(..., N)``.
    current_A : array_like
        String currents [A], shape ``(..., M)`` (the same leading shape, or
        broadcastable to it).
    bypass_diodes : {"per-cell", "none"}
        Bypass configuration.
    bypass_vf_V : float
        Bypass diode forward drop [V].

    Returns
    -------
    ndarray
        String voltage [V], shape ``(..., M)``.
    """
    _check_bypass(bypass_diodes, bypass_vf_V, None)
    lead = state.shape[:-1]
    n = state.shape[-1]
    cur = np.asarray(current_A, dtype=float)
    cur = np.broadcast_to(cur, (*lead, cur.shape[-1] if cur.ndim else 1))
    st_rows = state.map(lambda x: np.reshape(x, (-1, n)))
    cur2 = cur.reshape(-1, cur.shape[-1])
    out = np.empty(cur2.shape)
    kernels = _compiled_kernels()
    if kernels is not None:
        out[:] = _string_v_kernel(
            kernels, st_rows, cur2, bypass_diodes == "per-cell", float(bypass_vf_V), None
        )
        return out.reshape(cur.shape)
    for sl in _chunks(cur2.shape[0], n * cur2.shape[1]):
        out[sl] = _string_v_rows(
            st_rows.map(lambda x, sl=sl: x[sl]),
            cur2[sl],
            bypass_diodes == "per-cell",
            float(bypass_vf_V),
        )
    return out.reshape(cur.shape)


# --------------------------------------------------------------------------- compiled kernel


#: The compiled cell solve stops once a Newton step on the diode voltage is below
#: this [V] (the step is taken, leaving an error of order its square).
_VD_STEP_V = 1e-12
#: Largest shunt current at a cell's open-circuit diode voltage, as a fraction of its
#: photocurrent, at which the string MPP search starts at the previous step's peak
#: (below, at very low light, a bypass-transition segment can hold two local maxima
#: and the search starts where it would without the previous step).
_WARM_SHUNT_MAX = 0.1

#: The compiled window-edge search (the current where the string voltage equals a
#: converter window edge) stops once the voltage is within this of the edge [V].
_EDGE_TOL_V = 1e-11


def _build_kernels(jit: Callable[[Callable[..., Any]], Callable[..., Any]]) -> SimpleNamespace:
    """The interval-Newton string MPP and the string voltage as scalar-loop kernels.

    ``jit`` is ``numba.njit(...)`` (compiled) or the identity (the same code run by
    Python, as the tests do on a few rows). Every cell is given by ``il`` [A],
    ``lg = ln I0``, ``i0 = I0`` [A], ``gsh = 1/Rsh`` [S], ``a = nNsVth`` [V] and
    ``rs`` [ohm]; ``vbr, bf, m`` are Bishop's breakdown parameters.
    """

    @jit
    def diode(vd, il, lg, i0, gsh, a, vbr, bf, m):  # pragma: no cover - compiled
        # Bishop's equation (lusee_sim.cell._current_at_vd): I(Vd), dI/dVd, d2I/dVd2.
        e = math.exp(lg + vd / a)
        i = il - (e - i0) - gsh * vd
        d1 = -e / a - gsh
        d2 = -e / (a * a)
        if bf > 0.0:
            t = 1.0 - vd / vbr
            tm = 1.0 / (t * t * t) if m == 3.0 else t**-m
            i -= bf * gsh * vd * tm
            d1 -= bf * gsh * tm * (1.0 + m * vd / (vbr * t))
            d2 -= bf * gsh * (m / vbr) * tm / t * (2.0 + (m + 1.0) * vd / (vbr * t))
        return i, d1, d2

    @jit
    def solve_vd(cur, il, lg, i0, gsh, a, vbr, bf, m, vd0, tol):  # pragma: no cover
        # Diode voltage at which the cell carries ``cur`` and dI/dVd, d2I/dVd2 there:
        # the bracketed Newton of lusee_sim.cell._solve_vd_for_current (same starts),
        # warm-started at vd0 when vd0 lies inside the bracket; converged when a
        # Newton step is below _VD_STEP_V (it is then taken) or the current residual
        # below tol (|cur| + il) (the rounding floor of the equation).
        d = il - cur
        if d > 0.0:
            hi = a * (math.log(d + i0) - lg)
            lo = 0.0
            vd = a * (math.log(max(d - gsh * hi, 0.0) + i0) - lg)
        else:
            hi = 0.0
            lo = vbr * (1.0 - 1e-12) if bf > 0.0 else -math.inf
            c = -d / gsh
            vd = -c
            if bf > 0.0:
                y_c = c / -vbr
                y_u = max(0.5, 1.0 - (bf / (2.0 * max(y_c, 1e-300))) ** (1.0 / m))
                y0 = min(y_c, y_u)
                if y_c > 2.0:
                    y1 = 1.0 - (bf * y0 / max(y_c - y0, 1e-300)) ** (1.0 / m)
                    vd = vbr * min(max(y1, 0.0), 1.0 - 1e-12)
                else:
                    vd = vbr * y0
        if vd0 > lo and vd0 < hi:
            vd = vd0
        limit = tol * (abs(cur) + il)
        for _ in range(80):
            i, d1, d2 = diode(vd, il, lg, i0, gsh, a, vbr, bf, m)
            r = i - cur
            if abs(r) <= limit:
                break
            dv = r / d1
            if abs(dv) <= _VD_STEP_V:
                vd -= dv  # the last Newton step: the error is now O(dv^2)
                break
            if r > 0.0:
                lo = max(lo, vd)
            else:
                hi = min(hi, vd)
            step = vd - dv
            if not (step > lo and step < hi):
                if math.isfinite(lo):
                    step = 0.5 * (lo + hi)
                else:
                    step = hi - max(1.0, abs(hi))
            if step == vd:
                break
            vd = step
        return vd, d1, d2

    @jit
    def cell_v(cur, il, lg, i0, gsh, a, rs, vbr, bf, m, bypass, vf, vd0, tol):  # pragma: no cover
        # Terminal voltage of one cell at ``cur``, dV/dI and d2V/dI2, and the diode
        # voltage (the next warm start). A cell clamped by its bypass diode (only
        # possible in reverse bias, cur > il) has V = -vf, V' = V'' = 0.
        if bypass and cur > il:
            vd_f = -vf + cur * rs
            if bf > 0.0:
                vd_f = max(vd_f, vbr * (1.0 - 1e-12))
            i_f, _d1, _d2 = diode(vd_f, il, lg, i0, gsh, a, vbr, bf, m)
            if i_f <= cur:
                return -vf, 0.0, 0.0, vd0
        vd, d1, d2 = solve_vd(cur, il, lg, i0, gsh, a, vbr, bf, m, vd0, tol)
        v = vd - cur * rs
        if bypass and v < -vf:
            return -vf, 0.0, 0.0, vd
        return v, 1.0 / d1 - rs, -d2 / (d1 * d1 * d1), vd

    @jit
    def string_g(
        cur, il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, vds, tol
    ):  # pragma: no cover
        # String voltage g(I) = sum_j w_j V_j(I) and its first two derivatives;
        # updates the warm starts vds in place.
        g = 0.0
        g1 = 0.0
        g2 = 0.0
        for j in range(il.size):
            v, v1, v2, vd = cell_v(
                cur, il[j], lg[j], i0[j], gsh[j], a[j], rs[j], vbr, bf, m, bypass, vf, vds[j], tol
            )
            vds[j] = vd
            g += w[j] * v
            g1 += w[j] * v1
            g2 += w[j] * v2
        return g, g1, g2

    @jit
    def clamp_current(il, lg, i0, gsh, a, rs, vbr, bf, m, vf):  # pragma: no cover
        # Current at which a cell's terminal voltage reaches -vf (its bypass diode
        # takes over), from above: fixed-point passes of Vd = -vf + I Rs.
        cur = il
        for _ in range(2):  # each pass shrinks the error by about Rs / Rsh (1e-5)
            vd = -vf + cur * rs
            if bf > 0.0:
                vd = max(vd, vbr * (1.0 - 1e-12))
            cur, _d1, _d2 = diode(vd, il, lg, i0, gsh, a, vbr, bf, m)
        # just above: the segment that starts here must see the cell clamped
        return cur * (1.0 + 1e-10) + 1e-18

    @jit
    def seg_bound(il, lg, i0, a, rs, w, lo, hi, clamped):  # pragma: no cover
        # An upper bound of P = I g(I) on the segment [lo, hi] (no solve): each cell
        # with il > lo at its shunt-free diode voltage, a ln((il - I + I0) / I0)
        # - I Rs (at or above its voltage), the others at ``clamped`` [V] in total.
        # That f(I) = I h(I) is concave, so its tangent at any point bounds it:
        # taken at one Newton step on f' = 0 from max(0.96 hi, mid), and never
        # above the cruder bound hi h(lo).
        x = max(0.96 * hi, 0.5 * (lo + hi))
        best = math.inf
        for _it in range(2):
            h = clamped
            h1 = 0.0
            h2 = 0.0
            for j in range(il.size):
                if il[j] > lo:
                    d = il[j] - x + i0[j]
                    h += w[j] * (a[j] * (math.log(d) - lg[j]) - x * rs[j])
                    h1 -= w[j] * (a[j] / d + rs[j])
                    h2 -= w[j] * a[j] / (d * d)
            f1 = h + x * h1
            best = min(best, x * h + f1 * ((hi - x) if f1 > 0.0 else (lo - x)))
            f2 = 2.0 * h1 + x * h2
            if not f2 < 0.0:
                break
            x = min(max(x - f1 / f2, lo), hi)
        return best

    @jit
    def mpp_row(
        il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, ptol, clo, chi, work, start
    ):  # pragma: no cover
        # Global MPP (I, V, P) of one string of c distinct cells (arrays (c,), w the
        # cell counts) on the current interval [clo, chi] ([0, inf]: the whole
        # curve; the converter's window otherwise). P(I) = I g(I) with g
        # non-increasing. The distinct photocurrents cut [0, max IL] into
        # intervals; in each, the cells whose photocurrent is exceeded pass through
        # their bypass transition (segment [prev, clamp current]) and are then
        # clamped at -vf (segment [clamp current, upper]). Segments (cut to [clo,
        # chi]) are taken best upper bound first, hi * sum_j w_j Vup_j(lo) with Vup
        # the shunt-free diode voltage (no solve), until that bound is at or below
        # the best power found; a segment whose tighter bound (seg_bound, the
        # tangent to I sum_j w_j Vup_j(I)) is at or below it is skipped too (the
        # same results as without that test); a searched segment is a safeguarded
        # Newton on dP/dI = 0
        # (bisection whenever a step leaves the bracket or d2P/dI2 >= 0), stopped
        # when the Newton step would gain less than ptol of the power. P is
        # concave on a segment: a segment cut at chi whose dP/dI is still >= 0
        # there has its maximum at chi.
        c = il.size
        tol = 1e-15
        vds = work[0]
        lows = work[1]
        highs = work[2]
        bounds = work[3]
        order = work[4]
        cut = work[5]
        clamps = work[6]
        clamp_at = work[7]
        for j in range(c):
            clamp_at[j] = math.nan
        # the distinct photocurrents in ascending order (insertion sort, c is small)
        for j in range(c):
            x = il[j]
            k = j
            while k > 0 and order[k - 1] > x:
                order[k] = order[k - 1]
                k -= 1
            order[k] = x
        n_seg = 0
        prev = 0.0
        for q in range(c):
            upper = order[q]
            if upper <= prev or upper <= 0.0:
                continue
            low = prev
            if bypass:
                for j in range(c):
                    if il[j] <= prev:
                        if not clamp_at[j] >= 0.0:  # each cell's once (NaN: not yet)
                            clamp_at[j] = clamp_current(
                                il[j], lg[j], i0[j], gsh[j], a[j], rs[j], vbr, bf, m, vf
                            )
                        low = max(low, clamp_at[j])
            low = min(low, upper)
            for s in range(2):
                lo_s = max(prev if s == 0 else low, clo)
                hi_s = min(low if s == 0 else upper, chi)
                if hi_s <= lo_s:
                    continue
                ub = 0.0
                clamp_v = 0.0  # the clamped cells' voltage, -vf each
                for j in range(c):
                    if il[j] > lo_s:
                        vup = a[j] * (math.log(il[j] - lo_s + i0[j]) - lg[j])
                        ub += w[j] * (vup - lo_s * rs[j])
                    elif bypass and s == 1:
                        clamp_v -= w[j] * vf
                lows[n_seg] = lo_s
                highs[n_seg] = hi_s
                bounds[n_seg] = hi_s * (ub + clamp_v)
                clamps[n_seg] = clamp_v
                cut[n_seg] = 1.0 if hi_s == chi else 0.0
                n_seg += 1
            prev = upper
        best_p = 0.0
        best_i = 0.0
        best_v = 0.0
        for _k in range(n_seg):
            kk = 0
            for k in range(1, n_seg):
                if bounds[k] > bounds[kk]:
                    kk = k
            bound = bounds[kk]
            bounds[kk] = -math.inf  # searched
            if bound <= best_p:
                break
            # the tangent bound, 1e-9 above it: the solves' rounding cannot take a
            # pruned segment's power past it
            tight = seg_bound(il, lg, i0, a, rs, w, lows[kk], highs[kk], clamps[kk])
            if tight * (1.0 + 1e-9) <= best_p:
                continue
            lo = lows[kk]
            hi = highs[kk]
            for j in range(c):
                vds[j] = math.nan
            # a start inside a segment not cut by the interval (the previous step's
            # peak): Newton from there, dP/dI at lo only when a step leads below it;
            # not where a cell's shunt current at its open-circuit diode voltage is
            # over _WARM_SHUNT_MAX of its photocurrent (at very low light, where a
            # bypass-transition segment can hold two local maxima)
            hinted = start > lo and start < hi and cut[kk] == 0.0
            if hinted:
                for j in range(c):
                    if il[j] > lo:
                        v_oc = a[j] * (math.log(il[j] + i0[j]) - lg[j])
                        if gsh[j] * v_oc > _WARM_SHUNT_MAX * il[j]:
                            hinted = False
            lo_known = not hinted
            rising = True
            x = lo
            at_hi = False
            if not hinted:
                g, g1, g2 = string_g(
                    lo, il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, vds, tol
                )
                rising = g + lo * g1 > 0.0
                if rising and cut[kk] > 0.0:
                    gh, gh1, _gh2 = string_g(
                        hi, il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, vds, tol
                    )
                    if gh + hi * gh1 >= 0.0:
                        at_hi = True  # still rising at the cut: the maximum is there
                        x = hi
                        g = gh
            if rising and not at_hi:
                # dP/dI > 0 at lo: a maximum inside (or at hi)
                x = start if hinted else max(0.96 * hi, 0.5 * (lo + hi))
                x_at = math.nan  # where g was evaluated last
                dx_1 = math.inf  # the last two steps' lengths
                dx_2 = math.inf
                for _ in range(100):
                    g, g1, g2 = string_g(
                        x, il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, vds, tol
                    )
                    x_at = x
                    d1 = g + x * g1
                    d2 = 2.0 * g1 + x * g2
                    if d2 < 0.0 and d1 * d1 <= -2.0 * d2 * ptol * abs(x * g):
                        break  # a Newton step would gain less than ptol P
                    if d1 > 0.0:
                        lo = x
                        lo_known = True
                    else:
                        hi = x
                    xn = x - d1 / d2 if d2 < 0.0 else 0.5 * (lo + hi)
                    if not lo_known and not xn > lo:
                        # falling at the start and the step leads below the segment
                        lo_known = True
                        gl, gl1, _gl2 = string_g(
                            lo, il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, vds, tol
                        )
                        if not gl + lo * gl1 > 0.0:
                            x = lo  # not rising at lo: the segment's maximum is there
                            g = gl
                            break
                    if not (xn > lo and xn < hi) or abs(xn - x) > 0.5 * dx_2:
                        # out of the bracket, or not half the step before last (a
                        # Newton cycle): bisect
                        xn = 0.5 * (lo + hi)
                    if xn == x or hi - lo <= 1e-15 * highs[kk]:
                        break
                    dx_2 = dx_1
                    dx_1 = abs(xn - x)
                    x = xn
                if x != x_at:  # the iterations ran out after a step: g at the point
                    g, g1, g2 = string_g(
                        x, il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, vds, tol
                    )
            p = x * g
            if p > best_p:
                best_p, best_i, best_v = p, x, g
        if best_p <= 0.0:
            # no positive power point: the string works at open circuit (or at the
            # interval's low end)
            for j in range(c):
                vds[j] = math.nan
            x = max(clo, 0.0)
            g, _g1, _g2 = string_g(x, il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, vds, tol)
            best_p, best_i, best_v = x * g if x > 0.0 else 0.0, x, g
        return best_i, best_v, best_p

    @jit
    def edge_row(il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, target, top, vds, start):
        # pragma: no cover
        # Current on [0, top] where the non-increasing string voltage g(I) crosses
        # ``target`` [V]: a bracketed Newton iteration with the analytic dg/dI (each
        # cell's dV/dI; 0 for a clamped cell), bisection when a step leaves the
        # bracket, from ``start`` when it lies in (0, top) (the previous step's
        # root). 0 when g(0) < target, top when g(top) >= target. Converged when
        # |g - target| <= _EDGE_TOL_V or the bracket is one float wide.
        tol = 1e-15
        for j in range(il.size):
            vds[j] = math.nan
        g, g1, _g2 = string_g(0.0, il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, vds, tol)
        if g < target:
            return 0.0
        lo = 0.0
        hi = top
        # V(I) is concave on each segment: Newton from the high-current side stays
        # there and converges monotonically; start just below the largest photocurrent
        x = 0.0
        for j in range(il.size):
            x = max(x, il[j])
        x = min(0.999 * x, top)
        if start > 0.0 and start < top:
            x = start
        for _ in range(200):
            g, g1, _g2 = string_g(x, il, lg, i0, gsh, a, rs, w, vbr, bf, m, bypass, vf, vds, tol)
            f = g - target
            if f >= 0.0:
                lo = x
            else:
                hi = x
            if abs(f) <= _EDGE_TOL_V:
                return x
            xn = x - f / g1 if g1 < 0.0 else 0.5 * (lo + hi)
            if not (xn > lo and xn < hi):
                xn = 0.5 * (lo + hi)
            if xn == x or not (hi > lo):
                break
            x = xn
        return x

    @jit
    def classes(il, lg, rsh, a, rs, r, cls):  # pragma: no cover
        # The distinct cells (equal parameters) of row r of (R, N) arrays into cls
        # (8, N): IL, ln I0, I0, 1/Rsh, nNsVth, Rs, count, Rsh; returns their number.
        n = il.shape[1]
        c = 0
        for j in range(n):
            k = 0
            while k < c:
                if (
                    cls[0, k] == il[r, j]
                    and cls[1, k] == lg[r, j]
                    and cls[7, k] == rsh[r, j]
                    and cls[4, k] == a[r, j]
                    and cls[5, k] == rs[r, j]
                ):
                    break
                k += 1
            if k == c:
                cls[0, c] = il[r, j]
                cls[1, c] = lg[r, j]
                cls[2, c] = math.exp(lg[r, j])
                cls[3, c] = 1.0 / rsh[r, j]
                cls[7, c] = rsh[r, j]
                cls[4, c] = a[r, j]
                cls[5, c] = rs[r, j]
                cls[6, c] = 1.0
                c += 1
            else:
                cls[6, k] += 1.0
        return c

    @jit
    def same_classes(cls, prev, c, c_prev):  # pragma: no cover
        # The distinct cells of two rows (classes() output) are the same, in order.
        if c != c_prev:
            return False
        for j in range(c):
            for q in (0, 1, 4, 5, 6, 7):
                if cls[q, j] != prev[q, j]:
                    return False
        return True

    @jit
    def mpp_rows(
        il, lg, rsh, a, rs, rows, vbr, bf, m, bypass, vf, ptol, clo, chi, stride, found, out
    ):  # pragma: no cover
        # Global MPP of the rows ``rows`` of cells (R, N) into out[k] for rows[k], on
        # the current interval [clo[k], chi[k]]: the distinct cells of each row (equal
        # parameters) are found first and weighted by their counts.
        n = il.shape[1]
        cls = np.empty((8, n))
        prev = np.empty((8, n))
        c_prev = -1
        work = np.empty((8, 2 * n))
        for k in range(rows.size):
            r = rows[k]
            c = classes(il, lg, rsh, a, rs, r, cls)
            if (
                same_classes(cls, prev, c, c_prev)
                and clo[k] == clo[k - 1]
                and chi[k] == chi[k - 1]
            ):
                # the previous string again (e.g. the next unshaded string of a panel)
                out[k, 0] = out[k - 1, 0]
                out[k, 1] = out[k - 1, 1]
                out[k, 2] = out[k - 1, 2]
                if stride > 0:
                    found[r] = found[rows[k - 1]]
                continue
            prev[:, :c] = cls[:, :c]
            c_prev = c
            big = 0.0
            for j in range(c):
                big = max(big, cls[0, j])
            start = found[r - stride] * big if stride > 0 and r >= stride else math.nan
            i_b, v_b, p_b = mpp_row(
                cls[0, :c], cls[1, :c], cls[2, :c], cls[3, :c], cls[4, :c], cls[5, :c],
                cls[6, :c], vbr, bf, m, bypass, vf, ptol, clo[k], chi[k], work, start,
            )  # fmt: skip
            if stride > 0:
                found[r] = i_b / big if big > 0.0 else math.nan
            out[k, 0] = i_b
            out[k, 1] = v_b
            out[k, 2] = p_b
        return out

    @jit
    def edge_rows(
        il, lg, rsh, a, rs, rows, vbr, bf, m, bypass, vf, target, top, stride, found, out
    ):  # pragma: no cover
        # edge_row of the rows ``rows`` of cells (R, N) into out[k] for rows[k];
        # with stride > 0 each started at the root of row r - stride (found: root /
        # largest IL per row, NaN where not found), as mpp_rows.
        n = il.shape[1]
        cls = np.empty((8, n))
        prev = np.empty((8, n))
        c_prev = -1
        vds = np.empty(n)
        for k in range(rows.size):
            r = rows[k]
            c = classes(il, lg, rsh, a, rs, r, cls)
            if same_classes(cls, prev, c, c_prev) and top[k] == top[k - 1]:
                out[k] = out[k - 1]
                if stride > 0:
                    found[r] = found[rows[k - 1]]
                continue
            prev[:, :c] = cls[:, :c]
            c_prev = c
            big = 0.0
            for j in range(c):
                big = max(big, cls[0, j])
            start = found[r - stride] * big if stride > 0 and r >= stride else math.nan
            out[k] = edge_row(
                cls[0, :c], cls[1, :c], cls[2, :c], cls[3, :c], cls[4, :c], cls[5, :c],
                cls[6, :c], vbr, bf, m, bypass, vf, target, top[k], vds[:c], start,
            )  # fmt: skip
            if stride > 0:
                found[r] = out[k] / big if big > 0.0 else math.nan
        return out

    @jit
    def voltage_rows(il, lg, rsh, a, rs, w, cur, vbr, bf, m, bypass, vf, out):  # pragma: no cover
        # String voltage sum_j w_j V_j of rows (R, N) at currents (R, M): identical
        # cells of a row solved once, each warm-started at its root for the previous
        # current.
        n_rows, n = il.shape
        rep = np.empty(n, dtype=np.int64)
        vds = np.empty(n)
        vcell = np.empty(n)
        i0 = np.empty(n)
        gsh = np.empty(n)
        for r in range(n_rows):
            for j in range(n):
                rep[j] = j
                for k in range(j):
                    if (
                        rep[k] == k
                        and il[r, k] == il[r, j]
                        and lg[r, k] == lg[r, j]
                        and rsh[r, k] == rsh[r, j]
                        and a[r, k] == a[r, j]
                        and rs[r, k] == rs[r, j]
                    ):
                        rep[j] = k
                        break
                if rep[j] == j:
                    i0[j] = math.exp(lg[r, j])
                    gsh[j] = 1.0 / rsh[r, j]
                vds[j] = math.nan
            for q in range(cur.shape[1]):
                s = 0.0
                for j in range(n):
                    if rep[j] == j:
                        v, _v1, _v2, vd = cell_v(
                            cur[r, q], il[r, j], lg[r, j], i0[j], gsh[j], a[r, j],
                            rs[r, j], vbr, bf, m, bypass, vf, vds[j], 1e-15,
                        )  # fmt: skip
                        vds[j] = vd
                        vcell[j] = v
                    s += w[r, j] * vcell[rep[j]]
                out[r, q] = s
        return out

    return SimpleNamespace(
        seg_bound=seg_bound,
        clamp_current=clamp_current,
        mpp_rows=mpp_rows,
        edge_rows=edge_rows,
        voltage_rows=voltage_rows,
        cell_v=cell_v,
        diode=diode,
    )


def _compiled_kernels() -> SimpleNamespace | None:
    """The numba-compiled kernels, or None (numba missing or ``LUSEE_SIM_BACKEND=numpy``)."""
    return compiled_once("lusee_sim.string.kernels", _build_kernels)  # per LUSEE_SIM_BACKEND


def string_backend() -> str:
    """Which implementation :func:`string_mpp` and :func:`string_voltage` use.

    Returns
    -------
    str
        ``"numba"`` (compiled scalar kernels) or ``"numpy"`` (vectorised fallback).
    """
    return "numpy" if _compiled_kernels() is None else "numba"


def compile_kernels() -> str:
    """Compile the string kernels now (in this process) rather than at first use.

    :func:`lusee_sim.panel_thermal.compile_integrator` does the same for the
    panel temperature integrator.

    numba compiles each kernel at its first call in a process (seconds of CPU,
    mostly holding the GIL); a worker process can call this once before its
    tasks.

    Returns
    -------
    str
        :func:`string_backend`.
    """
    kernels = _compiled_kernels()
    if kernels is not None:
        g = np.full((1, 2), 1000.0)
        t = np.full((1, 2), 20.0)
        string_mpp(None, g, t)
        st = _cells_state(None, g, t)[0]
        string_voltage(st, np.zeros((1, 1)))
        search = CompiledStrings(kernels, st, True, 0.4)
        search.edge(np.zeros(1, dtype=np.int64), np.ones(1), 20.0)
        search.peak(np.zeros(1, dtype=np.int64), 0.1, 0.2)
    return string_backend()


def _kernel_args(st: DiodeState) -> tuple[np.ndarray, ...]:
    """Contiguous (R, N) arrays IL, ln I0, Rsh, nNsVth, Rs of a state."""
    return tuple(
        _writable(x)
        for x in (
            st.photocurrent_A,
            st.log_saturation_current,
            st.resistance_shunt_ohm,
            st.nNsVth_V,
            st.resistance_series_ohm,
        )
    )


def _string_v_kernel(
    kernels: SimpleNamespace,
    st: DiodeState,
    current_A: np.ndarray,
    bypass: bool,
    vf: float,
    weights: np.ndarray | None,
) -> np.ndarray:
    """:func:`_string_v_rows` by the compiled kernel: st (R, N), current (R, M) -> (R, M)."""
    il, lg, rsh, a, rs = _kernel_args(st)
    w = np.ones(il.shape) if weights is None else np.ascontiguousarray(weights, dtype=float)
    cur = np.ascontiguousarray(np.broadcast_to(current_A, (il.shape[0], np.shape(current_A)[-1])))
    out = np.empty(cur.shape)
    kernels.voltage_rows(
        il,
        lg,
        rsh,
        a,
        rs,
        w,
        cur.astype(float, copy=False),
        float(st.breakdown_voltage_V),
        float(st.breakdown_factor),
        float(st.breakdown_exp),
        bool(bypass),
        float(vf),
        out,
    )
    return out


class CompiledStrings:
    """Rows of series strings for the compiled kernels (the cell arrays made contiguous once).

    Parameters
    ----------
    kernels : SimpleNamespace
        :func:`_compiled_kernels`.
    state : DiodeState
        Cells at operating conditions, shape (R, N).
    bypass : bool
        A bypass diode across every cell.
    vf : float [V]
        Bypass diode forward drop.
    stride : int
        Strings per step (:func:`_step_stride`): rows ``r - stride`` and ``r`` are
        the same string at consecutive steps, and the root or peak found for
        ``r - stride`` (as a fraction of its largest photocurrent) starts the
        Newton search of ``r`` (a maximum: in a segment not cut by the interval).
        0: no starts. The searches are the same, only started elsewhere: the same
        peak power within ``_MPP_PTOL``, the same edge within ``_EDGE_TOL_V``
        (``tests/test_string_mpp.py``).

    Notes
    -----
    Built by :func:`compiled_strings`, which returns None where the kernels do not
    apply. The converter's window search (:mod:`lusee_sim.converter`) uses
    :meth:`edge` and :meth:`peak`; :func:`string_mpp` uses :meth:`peak` on the
    whole curve.
    """

    def __init__(
        self,
        kernels: SimpleNamespace,
        state: DiodeState,
        bypass: bool,
        vf: float,
        stride: int = 0,
    ):
        self._k = kernels
        self.stride = max(int(stride), 0)
        self._arrays = _kernel_args(state)
        self._scalars = (
            float(state.breakdown_voltage_V),
            float(state.breakdown_factor),
            float(state.breakdown_exp),
            bool(bypass),
            float(vf),
        )
        self.n_rows = self._arrays[0].shape[0]

    def _rows(self, rows: Any) -> np.ndarray:
        if rows is None:
            return np.arange(self.n_rows)
        return np.ascontiguousarray(rows, dtype=np.int64)

    def peak(
        self, rows: Any = None, lo_A: Any = 0.0, hi_A: Any = math.inf
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Global maximum of P = I V(I) on a current interval, per row.

        Parameters
        ----------
        rows : (K,) int, optional
            Row indices (default all).
        lo_A, hi_A : float or (K,) float [A]
            The interval (default the whole curve).

        Returns
        -------
        current_A, voltage_V, power_W : (K,) float [A], [V], [W]
        """
        r = self._rows(rows)
        lo = _writable(np.broadcast_to(np.asarray(lo_A, dtype=float), r.shape))
        hi = _writable(np.broadcast_to(np.asarray(hi_A, dtype=float), r.shape))
        out = np.zeros((r.size, 3))
        self._k.mpp_rows(
            *self._arrays, r, *self._scalars, _MPP_PTOL, lo, hi, self.stride, self._found(), out
        )
        return out[:, 0], out[:, 1], out[:, 2]

    def edge(self, rows: Any, top_A: Any, target_V: float, below: bool = False) -> np.ndarray:
        """Current where the string voltage falls to ``target_V``, per row.

        Parameters
        ----------
        rows : (K,) int
            Row indices.
        top_A : (K,) float [A]
            Upper end of the search (at or beyond the curve's short circuit).
        target_V : float [V]
        below : bool
            Accepted for the converter's interface (which side of the crossing a
            bisection returns); the Newton root is within ``_EDGE_TOL_V`` of it.

        Returns
        -------
        (K,) float [A]
            0 where the open-circuit voltage is below ``target_V``; otherwise a
            current whose voltage is within ``_EDGE_TOL_V`` of ``target_V``.
        """
        r = self._rows(rows)
        top = _writable(np.broadcast_to(np.asarray(top_A, dtype=float), r.shape))
        out = np.zeros(r.size)
        self._k.edge_rows(
            *self._arrays, r, *self._scalars, float(target_V), top, self.stride, self._found(), out
        )
        return out

    def _found(self) -> np.ndarray:
        """Each row's root or peak as a fraction of its largest photocurrent (NaN: none)."""
        return np.full(self.n_rows if self.stride else 1, math.nan)


def compiled_strings(
    state: DiodeState,
    *,
    bypass_diodes: str = "per-cell",
    bypass_vf_V: float = 0.4,
    stride: int = 0,
) -> CompiledStrings | None:
    """The compiled searches on rows (R, N) of cells, or None where they do not apply.

    None when the kernels are not in use (:func:`string_backend` is ``"numpy"``)
    or, without bypass diodes, for strings of more than one cell (their
    reverse-bias segments are not searched by the kernel).
    """
    kernels = _compiled_kernels()
    bypass = bypass_diodes == "per-cell"
    if kernels is None or not (bypass or state.shape[-1] == 1):
        return None
    return CompiledStrings(kernels, state, bypass, bypass_vf_V, stride)


def _mpp_kernel_rows(
    kernels: SimpleNamespace,
    st: DiodeState,
    bypass: bool,
    vf: float,
    rows: np.ndarray | None = None,
    stride: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Global MPP of rows of cells by the interval-Newton kernel.

    ``st`` is (R, N); returns (I, V, P), each (R,), for ``rows`` (indices, default
    all) and zeros elsewhere; ``stride`` as for :meth:`CompiledStrings.peak`.
    """
    search = CompiledStrings(kernels, st, bypass, vf, stride)
    r = search._rows(rows)
    out = np.zeros((3, search.n_rows))
    out[:, r] = search.peak(r)
    return out[0], out[1], out[2]


#: The kernel's Newton iteration on dP/dI stops when a further step would gain
#: less than this fraction of the power (the power error is quadratic in the
#: current error: the reported power is then within this of the segment's peak).
_MPP_PTOL = 1e-14


# --------------------------------------------------------------------------- global MPP


def _mpp_rows(
    st: DiodeState,
    weights: np.ndarray,
    bypass: bool,
    vf: float,
    n_grid: int,
    n_refine: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Global MPP of rows of lit strings: st, weights (R, U) -> (I, V, P) each (R,)."""
    il = st.photocurrent_A
    n_rows = il.shape[0]
    il_max = il.max(axis=1)
    u = np.linspace(0.0, 1.0, n_grid)
    if il.shape[1] == 1:
        knees = il * _KNEE_FRACTIONS  # one class of cells: its knee is the MPP
    else:
        knees = (il[:, :, None] * _KNEE_FRACTIONS).reshape(n_rows, -1)
    grid = np.concatenate([u[None, :] * il_max[:, None], knees], axis=1)
    grid.sort(axis=1)
    v = _string_v_rows(st, grid, bypass, vf, weights)
    p = grid * v
    rows = np.arange(n_rows)
    m = grid.shape[1]
    best = np.argmax(p, axis=1)
    i_out, v_out, p_out = grid[rows, best], v[rows, best], p[rows, best]
    # Refine the best grid point and the best other local maximum of the grid
    # (two peaks of nearly equal height can swap order between grid points).
    pad = np.full((n_rows, 1), -np.inf)
    p_l = np.concatenate([pad, p[:, :-1]], axis=1)
    p_r = np.concatenate([p[:, 1:], pad], axis=1)
    peak = (p >= p_l) & (p >= p_r) & (p > 0.0)
    p_other = np.where(peak, p, -np.inf)
    p_other[rows, best] = -np.inf
    p_other[rows, np.maximum(best - 1, 0)] = -np.inf
    p_other[rows, np.minimum(best + 1, m - 1)] = -np.inf
    second = np.argmax(p_other, axis=1)
    # Only a second peak within a few per cent of the best can overtake it.
    close = np.isfinite(p_other[rows, second]) & (p_other[rows, second] > 0.95 * p_out)
    rr = np.concatenate([rows, rows[close]])
    cand = np.concatenate([best, second[close]])
    lo = grid[rr, np.maximum(cand - 1, 0)]
    hi = grid[rr, np.minimum(cand + 1, m - 1)]
    # P(I) drops where a cell's current is exceeded (it is bypassed or reverse
    # biased), so every local peak lies between two consecutive photocurrents:
    # keep the bracket inside the segment of the candidate.
    i_c = grid[rr, cand]
    il2 = il[rr]
    il_below = np.max(np.where(il2 < i_c[:, None], il2, 0.0), axis=1)
    il_above = np.min(np.where(il2 > i_c[:, None], il2, np.inf), axis=1)
    lo = np.maximum(lo, il_below)
    hi = np.minimum(hi, il_above)
    st2 = st.map(lambda x: x[rr])
    w2 = weights[rr]

    def power(i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        vv = _string_v_rows(st2, i[:, None], bypass, vf, w2)[:, 0]
        return i * vv, vv

    # Golden-section search on [lo, hi] around each candidate.
    x1 = hi - _INV_PHI * (hi - lo)
    x2 = lo + _INV_PHI * (hi - lo)
    p1, _ = power(x1)
    p2, _ = power(x2)
    for _ in range(n_refine):
        left = p1 >= p2  # the maximum is in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x_new = np.where(left, hi - _INV_PHI * (hi - lo), lo + _INV_PHI * (hi - lo))
        p_new, _ = power(x_new)
        x1, x2 = np.where(left, x_new, x2), np.where(left, x1, x_new)
        p1, p2 = np.where(left, p_new, p2), np.where(left, p1, p_new)
    i_ref = 0.5 * (lo + hi)
    p_ref, v_ref = power(i_ref)
    # Keep the best of the grid point and the refined candidates of each row.
    for part in (slice(0, n_rows), slice(n_rows, len(rr))):
        r_p = rr[part]
        b = p_ref[part] > p_out[r_p]
        i_out[r_p[b]] = i_ref[part][b]
        v_out[r_p[b]] = v_ref[part][b]
        p_out[r_p[b]] = p_ref[part][b]
    # A string with no positive power point works at open circuit.
    neg = p_out <= 0.0
    if np.any(neg):
        v_oc = _string_v_rows(st, np.zeros((n_rows, 1)), bypass, vf, weights)[:, 0]
        i_out = np.where(neg, 0.0, i_out)
        v_out = np.where(neg, v_oc, v_out)
        p_out = np.where(neg, 0.0, p_out)
    return i_out, v_out, p_out


def string_mpp(
    cell: SingleDiodeParameters | CellParameters | None,
    irradiance_W_m2: Any,
    temperature_C: Any,
    *,
    bypass_diodes: str = "per-cell",
    bypass_vf_V: float = 0.4,
    n_grid: int = _MPP_N_GRID,
    n_refine: int = _MPP_N_REFINE,
) -> OperatingPoint:
    """Global maximum power point of series strings, per step.

    Parameters
    ----------
    cell : SingleDiodeParameters or CellParameters or None
        The cell model (datasheet values are fitted once and cached; None is the
        default 3G30C).
    irradiance_W_m2 : array_like
        Irradiance on each cell [W/m2], shape ``(..., N)``: leading axes are
        steps (and strings), the last axis the cells of one string in series.
    temperature_C : array_like
        Cell temperature [C], broadcastable to the irradiance shape.
    bypass_diodes : {"per-cell", "none"}
        Bypass configuration.
    bypass_vf_V : float
        Bypass diode forward drop [V].
    n_grid : int
        Points of the uniform current grid (the knee points come on top) of the
        vectorised search (``string_backend() == "numpy"``, and mixed strings
        without bypass diodes); the compiled search has no grid.
    n_refine : int
        Golden-section iterations of the vectorised search's refinement (each
        shrinks the bracket by 0.618).

    Returns
    -------
    OperatingPoint
        ``current_A``, ``voltage_V``, ``power_W``, each of shape ``(...)``. Steps
        with no light give zero current, voltage and power.

    Notes
    -----
    Cells of a string that see identical irradiance and temperature are solved
    once and weighted: a fully lit string costs one cell, a string with one
    shaded cell two. The vectorised search also solves identical strings once.
    See the module notes for the two searches and their agreement.
    """
    _check_bypass(bypass_diodes, bypass_vf_V, None)
    if int(n_grid) < 2 or int(n_refine) < 0:
        raise InputError("n_grid must be >= 2 and n_refine >= 0", field="n_grid")
    st, g, t = _cells_state(cell, irradiance_W_m2, temperature_C)
    lead, n = g.shape[:-1], g.shape[-1]
    g2, t2 = g.reshape(-1, n), t.reshape(-1, n)
    st2 = st.map(lambda x: np.reshape(x, (-1, n)))
    i_out, v_out, p_out = _mpp_of_rows(
        st2, g2, t2, bypass_diodes == "per-cell", float(bypass_vf_V), n_grid, n_refine,
        _step_stride(lead),
    )  # fmt: skip
    return OperatingPoint(i_out.reshape(lead), v_out.reshape(lead), p_out.reshape(lead))


def _step_stride(lead: tuple[int, ...]) -> int:
    """Strings per step of rows flattened from the leading shape ``(steps, ...)``.

    Row ``r - _step_stride(lead)`` is then the same string one step earlier; 0 for a
    single string (``lead == ()``).
    """
    return int(np.prod(lead[1:], dtype=np.int64)) if lead else 0


def _mpp_of_rows(
    st2: DiodeState,
    g2: np.ndarray,
    t2: np.ndarray,
    bypass: bool,
    vf: float,
    n_grid: int,
    n_refine: int,
    stride: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`string_mpp` of rows: st2, g2, t2 (R, N) -> (I, V, P) each (R,).

    ``stride``: strings per step (rows ``r - stride`` and ``r`` are one string at
    consecutive steps), which starts the compiled search at the previous step's
    peak (:meth:`CompiledStrings.peak`); 0 for none."""
    n = g2.shape[-1]
    n_rows = g2.shape[0]
    i_out = np.zeros(n_rows)
    v_out = np.zeros(n_rows)
    p_out = np.zeros(n_rows)
    lit = np.nonzero(st2.photocurrent_A.max(axis=1) > 0.0)[0]
    kernels = _compiled_kernels()
    if kernels is not None and (bypass or n == 1):
        # the kernel finds the distinct cells of each row itself
        return _mpp_kernel_rows(kernels, st2, bypass, vf, lit, stride)
    for rows_c, st_u, w_u, inverse in _distinct_strings(g2, t2, st2, lit):
        c = w_u.shape[1]
        if kernels is not None and c == 1:
            # identical cells: no bypass transition, the kernel applies
            res = _mpp_kernel_rows(kernels, st2.map(lambda x, r=rows_c: x[r]), bypass, vf)
            i_out[rows_c], v_out[rows_c], p_out[rows_c] = res
            continue
        res = _in_chunks(
            _mpp_rows,
            st_u,
            w_u,
            c * (n_grid + c * len(_KNEE_FRACTIONS)),
            bypass,
            vf,
            n_grid,
            n_refine,
        )
        i_out[rows_c], v_out[rows_c], p_out[rows_c] = (x[inverse] for x in res)
    return i_out, v_out, p_out


# --------------------------------------------------------------------------- I-V curves


_PO_KNEES = np.array([0.97, 0.99, 0.999, 1.0, 1.001])


def _curve_rows(
    st: DiodeState,
    weights: np.ndarray,
    bypass: bool,
    vf: float,
    n_points: int,
    knee_width: int,
    current_A: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Currents and string voltages of rows: uniform grid (plus knee points) or given."""
    il = st.photocurrent_A
    n_rows = il.shape[0]
    if current_A is not None:
        cur = np.broadcast_to(current_A, (n_rows, current_A.shape[-1])).copy()
    else:
        il_max = il.max(axis=1)
        cur = np.linspace(0.0, 1.0, n_points)[None, :] * il_max[:, None]
        if knee_width:
            knees = np.minimum((il[:, :, None] * _PO_KNEES).reshape(n_rows, -1), il_max[:, None])
            pad = knee_width - knees.shape[1]
            knees = np.concatenate([knees, np.repeat(knees[:, -1:], pad, axis=1)], axis=1)
            cur = np.sort(np.concatenate([cur, knees], axis=1), axis=1)
    return cur, _string_v_rows(st, cur, bypass, vf, weights)


def _tabulate(
    cell: SingleDiodeParameters | CellParameters | None,
    irradiance_W_m2: Any,
    temperature_C: Any,
    bypass_diodes: str,
    bypass_vf_V: float,
    n_points: int,
    knees: bool,
    current_A: np.ndarray | None,
) -> tuple[tuple[int, ...], int, np.ndarray, np.ndarray, np.ndarray]:
    """String curves of every row: (lead shape, n cells, lit (R,), I (R, M), V (R, M))."""
    st, g, t = _cells_state(cell, irradiance_W_m2, temperature_C)
    lead, n = g.shape[:-1], g.shape[-1]
    g2, t2 = g.reshape(-1, n), t.reshape(-1, n)
    st2 = st.map(lambda x: np.reshape(x, (-1, n)))
    n_rows = g2.shape[0]
    lit = st2.photocurrent_A.max(axis=1) > 0.0
    knee_width = n * len(_PO_KNEES) if knees else 0
    width = current_A.shape[-1] if current_A is not None else n_points + knee_width
    cur = np.zeros((n_rows, width))
    volt = np.zeros((n_rows, width))
    bypass = bypass_diodes == "per-cell"
    vf = float(bypass_vf_V)
    if current_A is not None and current_A.ndim > 1:
        # A grid per row: no sharing between rows.
        cur[:] = np.broadcast_to(current_A, (*lead, width)).reshape(n_rows, width)
        for sl in _chunks(n_rows, n * width):
            volt[sl] = _string_v_rows(st2.map(lambda x, sl=sl: x[sl]), cur[sl], bypass, vf)
        return lead, n, lit, cur, volt
    every = np.arange(n_rows) if current_A is not None else np.nonzero(lit)[0]
    for rows_c, st_u, w_u, inverse in _distinct_strings(g2, t2, st2, every):
        c = w_u.shape[1]
        res = _in_chunks(
            _curve_rows, st_u, w_u, c * width, bypass, vf, n_points, knee_width, current_A
        )
        cur[rows_c], volt[rows_c] = (x[inverse] for x in res)
    return lead, n, lit, cur, volt


def string_iv_curve(
    cell: SingleDiodeParameters | CellParameters | None,
    irradiance_W_m2: Any,
    temperature_C: Any,
    *,
    bypass_diodes: str = "per-cell",
    bypass_vf_V: float = 0.4,
    n_points: int = 200,
    current_A: Any = None,
) -> IVCurve:
    """I-V and P-V curves of series strings, per step.

    Parameters
    ----------
    cell : SingleDiodeParameters or CellParameters or None
        The cell model.
    irradiance_W_m2 : array_like
        Irradiance on each cell [W/m2], shape ``(..., N)``.
    temperature_C : array_like
        Cell temperature [C], broadcastable to the irradiance shape.
    bypass_diodes : {"per-cell", "none"}
        Bypass configuration.
    bypass_vf_V : float
        Bypass diode forward drop [V].
    n_points : int
        Points of the default current grid: uniform from 0 to the largest cell
        photocurrent of the step (where the string voltage is at or below 0).
    current_A : array_like, optional
        An explicit current grid [A], shape ``(n_points,)`` or ``(..., n_points)``,
        instead of the default.

    Returns
    -------
    IVCurve
        ``current_A``, ``voltage_V``, ``power_W``, each ``(..., n_points)``. In the
        dark (no photocurrent) the default grid is all zeros, and so are V and P.
    """
    _check_bypass(bypass_diodes, bypass_vf_V, None)
    if current_A is None:
        if isinstance(n_points, bool) or not isinstance(n_points, int | np.integer):
            raise InputError(f"expected an integer, got {n_points!r}", field="n_points")
        if n_points < 2:
            raise InputError(f"must be >= 2, got {n_points}", field="n_points")
        grid = None
    else:
        grid = np.asarray(current_A, dtype=float)
        if grid.ndim < 1 or grid.shape[-1] < 1 or not np.all(np.isfinite(grid)):
            raise InputError("expected a finite array of currents [A]", field="current_A")
    lead, _, _, cur, volt = _tabulate(
        cell, irradiance_W_m2, temperature_C, bypass_diodes, bypass_vf_V, n_points, False, grid
    )
    shape = (*lead, cur.shape[-1])
    return IVCurve(cur.reshape(shape), volt.reshape(shape), (cur * volt).reshape(shape))


# --------------------------------------------------------------------------- P&O tracker


def _interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Row-wise linear interpolation: x (R, L), xp (R, K) ascending, fp (R, K)."""
    n_rows, k = xp.shape
    span = np.nanmax(xp) - np.nanmin(xp) + 1.0
    off = (np.arange(n_rows) * 3.0 * span)[:, None]
    xo = np.clip(x, xp[:, :1], xp[:, -1:])
    flat = (xp + off).ravel()
    j = np.searchsorted(flat, (xo + off).ravel(), side="right").reshape(x.shape)
    j = np.clip(j - np.arange(n_rows)[:, None] * k, 1, k - 1)
    rows = np.arange(n_rows)[:, None]
    x0, x1 = xp[rows, j - 1], xp[rows, j]
    f0, f1 = fp[rows, j - 1], fp[rows, j]
    w = np.where(x1 > x0, (xo - x0) / np.where(x1 > x0, x1 - x0, 1.0), 0.0)
    return f0 + w * (f1 - f0)


def perturb_and_observe(
    cell: SingleDiodeParameters | CellParameters | None,
    irradiance_W_m2: Any,
    temperature_C: Any,
    *,
    bypass_diodes: str = "per-cell",
    bypass_vf_V: float = 0.4,
    step_V: float = 0.2,
    start_fraction_voc: float = 0.8,
    v_start_V: Any = None,
    n_points: int = 200,
) -> OperatingPoint:
    """A perturb-and-observe tracker with a fixed voltage step, step by step.

    At every time step the tracker starts from the previous step's operating
    voltage (at the first step, and at the first lit step after darkness, from
    ``start_fraction_voc`` x the string's open-circuit voltage, or from
    ``v_start_V``) and climbs the P-V curve in steps of ``step_V``: it keeps
    going while the power rises and settles (oscillating within one step) where
    the next step would lower it. Unlike :func:`string_mpp` it can therefore be
    trapped on a local peak, e.g. the high-voltage peak a bypassed shaded cell
    leaves. The reported point is the top of the lattice it oscillates on.

    Parameters
    ----------
    cell : SingleDiodeParameters or CellParameters or None
        The cell model.
    irradiance_W_m2 : array_like
        Irradiance [W/m2], shape ``(n_t, ..., N)``: time on the first axis
        (trackers are independent along the middle axes).
    temperature_C : array_like
        Cell temperature [C], broadcastable to the irradiance shape.
    bypass_diodes : {"per-cell", "none"}
        Bypass configuration.
    bypass_vf_V : float
        Bypass diode forward drop [V].
    step_V : float
        Tracker voltage step [V], > 0.
    start_fraction_voc : float
        Starting voltage as a fraction of the open-circuit voltage, in (0, 1].
    v_start_V : array_like, optional
        Starting voltage [V] at the first step (scalar or shape ``(...)``),
        instead of ``start_fraction_voc``.
    n_points : int
        Points of the tabulated P-V curve per step (plus knee points).

    Returns
    -------
    OperatingPoint
        ``current_A``, ``voltage_V``, ``power_W`` of shape ``(n_t, ...)``.
    """
    _check_bypass(bypass_diodes, bypass_vf_V, None)
    if not (isinstance(step_V, int | float) and math.isfinite(step_V) and step_V > 0.0):
        raise InputError(f"must be a number > 0, got {step_V!r}", field="step_V")
    if not (isinstance(start_fraction_voc, int | float) and 0.0 < start_fraction_voc <= 1.0):
        raise InputError(
            f"must be in (0, 1], got {start_fraction_voc!r}", field="start_fraction_voc"
        )
    g_shape = np.broadcast_shapes(np.shape(irradiance_W_m2), np.shape(temperature_C))
    if len(g_shape) < 2:
        raise InputError("expected shape (n_t, ..., n_cells)", field="irradiance_W_m2")
    if isinstance(n_points, bool) or not isinstance(n_points, int | np.integer) or n_points < 2:
        raise InputError(f"expected an integer >= 2, got {n_points!r}", field="n_points")
    _, _, lit, cur, volt = _tabulate(
        cell, irradiance_W_m2, temperature_C, bypass_diodes, bypass_vf_V, n_points, True, None
    )
    n_t, mid = g_shape[0], g_shape[1:-1]
    n_tr = int(np.prod(mid, dtype=int))
    # Ascending voltage along each table.
    order = np.argsort(volt, axis=1, kind="stable")
    volt = np.take_along_axis(volt, order, 1).reshape(n_t, n_tr, -1)
    cur = np.take_along_axis(cur, order, 1).reshape(n_t, n_tr, -1)
    powr = cur * volt
    lit = lit.reshape(n_t, n_tr)
    voc = volt[:, :, -1]
    vmin = np.maximum(volt[:, :, 0], 0.0)
    n_lat = int(np.ceil(np.nanmax(voc, initial=0.0) / step_V)) + 2
    k = np.arange(-n_lat, n_lat + 1) * float(step_V)
    if v_start_V is not None:
        v0_user = np.broadcast_to(np.asarray(v_start_V, dtype=float), mid).reshape(n_tr)
    i_out = np.zeros((n_t, n_tr))
    v_out = np.zeros((n_t, n_tr))
    p_out = np.zeros((n_t, n_tr))
    v_prev = np.full(n_tr, np.nan)
    first = True
    for ti in range(n_t):
        on = lit[ti]
        if not np.any(on):
            v_prev[:] = np.nan
            continue
        fresh = np.isnan(v_prev)
        v_init = start_fraction_voc * voc[ti]
        if first and v_start_V is not None:
            v_init = v0_user
        v0 = np.where(fresh, v_init, v_prev)
        v0 = np.clip(v0, vmin[ti], voc[ti])
        lat = v0[:, None] + k[None, :]
        valid = (lat >= vmin[ti][:, None]) & (lat <= voc[ti][:, None])
        p_lat = np.where(valid, _interp_rows(lat, volt[ti], powr[ti]), -np.inf)
        c = n_lat  # index of v0 on the lattice
        up_right = p_lat[:, c + 1] > p_lat[:, c]
        # Climbing right: first j >= c where the next lattice point is not higher.
        stop_r = p_lat[:, c + 1 :] <= p_lat[:, c:-1]
        j_r = c + np.argmax(stop_r, axis=1)
        # Climbing left: last j <= c where the previous point is not higher.
        stop_l = p_lat[:, :c] <= p_lat[:, 1 : c + 1]
        j_l = c - np.argmax(stop_l[:, ::-1], axis=1)
        j = np.where(up_right, j_r, j_l)
        rows = np.arange(n_tr)
        v_op = lat[rows, j]
        i_op = _interp_rows(v_op[:, None], volt[ti], cur[ti])[:, 0]
        p_op = p_lat[rows, j]
        v_out[ti] = np.where(on, v_op, 0.0)
        i_out[ti] = np.where(on, i_op, 0.0)
        p_out[ti] = np.where(on, np.maximum(p_op, 0.0), 0.0)
        v_prev = np.where(on, v_op, np.nan)
        first = False
    shape = (n_t, *mid)
    return OperatingPoint(i_out.reshape(shape), v_out.reshape(shape), p_out.reshape(shape))


def cell_mpp(
    sdp: SingleDiodeParameters,
    irradiance_W_m2: Any = None,
    temperature_C: Any = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximum power point of single cells (vectorised): a string of one cell, through
    the one global-MPP search (:func:`string_mpp`).

    Parameters
    ----------
    sdp : SingleDiodeParameters
        Fitted reference parameters.
    irradiance_W_m2, temperature_C : array_like, optional
        Operating conditions [W/m2], [C] (reference when omitted), broadcastable.

    Returns
    -------
    current_A, voltage_V, power_W : ndarray
        MPP current [A], voltage [V] and power [W] of each cell; zeros for dark
        cells.
    """
    g = sdp.irradiance_ref_W_m2 if irradiance_W_m2 is None else irradiance_W_m2
    t = sdp.t_ref_C if temperature_C is None else temperature_C
    g, t = np.broadcast_arrays(
        _as_float_array(g, "irradiance_W_m2"), _as_float_array(t, "temperature_C")
    )
    shape = g.shape
    i, v, p = string_mpp(sdp, g.reshape(-1, 1), t.reshape(-1, 1), bypass_diodes="none")
    return i.reshape(shape), v.reshape(shape), p.reshape(shape)
