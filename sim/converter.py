"""The MPPT converter's input window: what a tracker can harvest from a string.

A peak-power tracker (PPT) channel accepts its string only inside an input
window: a voltage range ``[min_input_V, max_input_V]``, a maximum current and
a maximum power. A 13-cell string of 3G30C cells has its maximum power point
(MPP) at about 31 V at 28 C but about 48.6 V at -180 C (design brief,
Electrical facts), above a 33.6 V window, so at a cold dawn the window, not
the cells, sets the harvest. This module returns the operating point the
tracker reaches and what the window costs:

1. the feasible part of the curve: ``min_input_V <= V <= max_input_V`` and
   ``I <= max_input_A``; a string's V(I) is non-increasing (bypass diodes
   clamp cells at ``-vf``), so it is one current interval
   ``[I(max_input_V), min(I(min_input_V), max_input_A)]``;
2. the global maximum of ``P = I V(I)`` on that interval (a uniform current
   grid, then golden-section refinement of the best point's bracket, as in
   :func:`lusee_sim.string.string_mpp`); when the MPP lies above ``max_input_V``
   the result is the curve's power at the window edge;
3. above ``max_input_W`` the tracker moves along the curve until ``P`` equals
   the limit, toward lower current first (higher voltage), else toward
   higher current; if no point of the window is at or below the limit the
   point stays at the low-current edge and ``max_input_W`` is reported
   (the converter's own limiter is then outside this model).

Each step gets a status (:data:`STATUS`) giving why the harvest is below
the unconstrained MPP, and :func:`window_losses` sums the energy lost and the
hours by reason.

Curves come either as sampled arrays (the ``voltage_V`` and ``power_W`` of
:func:`lusee_sim.string.string_iv_curve`, interpolated linearly in current), as a
callable ``V(I)``, or straight from the cell model
(:func:`track_string_in_window`, exact single-diode voltages).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError

__all__ = [
    "STATUS",
    "ConverterResult",
    "ConverterWindow",
    "track_callable_in_window",
    "track_in_window",
    "track_string_in_window",
    "window_losses",
]

#: Status codes of :class:`ConverterResult`: why the harvest is below the MPP.
STATUS: dict[int, str] = {
    0: "ok",  # MPP inside the window (or dark)
    1: "above_max_voltage",  # MPP voltage above max_input_V: held at the edge
    2: "below_min_voltage",  # MPP voltage below min_input_V
    3: "current_limit",  # MPP current above max_input_A
    4: "power_limit",  # MPP power above max_input_W: clipped
    5: "no_operating_point",  # no point of the curve inside the window
}

_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0

VoltageAtCurrent = Callable[[NDArray[np.int64], NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class ConverterWindow:
    """Input window of one converter channel (one string per channel).

    Parameters
    ----------
    min_input_V : float [V]
        Lowest input voltage the channel tracks, >= 0. Default 20.0.
    max_input_V : float [V]
        Highest input voltage, > ``min_input_V``. Default 33.6.
    max_input_A : float [A]
        Highest input current, > 0. Default inf (no limit).
    max_input_W : float [W]
        Highest input power, > 0. Default inf (no limit).

    Notes
    -----
    The defaults are the battery bus range of the design brief (20-33.6 V),
    i.e. a channel whose input may not leave the bus window; the PPT's own
    data sheet is not among the sources, so its current and power limits
    are left open. Set all four from the PPT specification.
    """

    min_input_V: float = 20.0
    max_input_V: float = 33.6
    max_input_A: float = math.inf
    max_input_W: float = math.inf

    def __post_init__(self) -> None:
        for name in ("min_input_V", "max_input_V", "max_input_A", "max_input_W"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v) or v < 0:
                raise InputError(f"expected a number >= 0, got {v!r}", field=name)
        if not (math.isfinite(self.max_input_V) and self.max_input_V > self.min_input_V):
            raise InputError(
                f"expected a finite max_input_V above min_input_V={self.min_input_V}",
                field="max_input_V",
            )
        for name in ("max_input_A", "max_input_W"):
            if getattr(self, name) <= 0:
                raise InputError("expected a limit > 0 (inf for none)", field=name)


@dataclass(frozen=True)
class ConverterResult:
    """Operating point per step and channel; arrays of the curves' leading shape.

    Attributes
    ----------
    current_A, voltage_V : ndarray [A], [V]
        Where the tracker works.
    power_W : ndarray [W]
        Harvested input power (at most ``max_input_W``).
    mpp_power_W : ndarray [W]
        The curve's unconstrained global maximum.
    lost_W : ndarray [W]
        ``mpp_power_W - power_W`` (>= 0).
    status : ndarray of int
        Codes of :data:`STATUS`.
    """

    current_A: NDArray[np.float64]
    voltage_V: NDArray[np.float64]
    power_W: NDArray[np.float64]
    mpp_power_W: NDArray[np.float64]
    lost_W: NDArray[np.float64]
    status: NDArray[np.int64]


# --------------------------------------------------------------------------- core


def _bisect_current(
    v_of_i: VoltageAtCurrent,
    rows: NDArray,
    i_top: NDArray,
    target_V: float,
    below: bool = False,
    n_iter: int = 44,
) -> NDArray[np.float64]:
    """Current where the non-increasing V(I) crosses ``target_V`` on [0, i_top].

    The returned side has ``V >= target_V`` (or ``V < target_V`` with ``below``);
    44 halvings leave ``i_top / 2**44`` (below 1e-13 A for these cells).
    """
    lo = np.zeros(rows.size)
    hi = i_top.copy()
    for _ in range(n_iter):
        mid = 0.5 * (lo + hi)
        above = v_of_i(rows, mid[:, None])[:, 0] >= target_V
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    return hi if below else lo


def _max_power(
    v_of_i: VoltageAtCurrent,
    rows: NDArray,
    i_lo: NDArray,
    i_hi: NDArray,
    n_grid: int,
    n_refine: int,
) -> tuple[NDArray, NDArray, NDArray]:
    """Global max of I V(I) on [i_lo, i_hi] per row: grid + golden section."""
    u = np.linspace(0.0, 1.0, n_grid)
    grid = i_lo[:, None] + (i_hi - i_lo)[:, None] * u[None, :]
    p = grid * v_of_i(rows, grid)
    r = np.arange(rows.size)
    best = np.argmax(p, axis=1)
    i_b, p_b = grid[r, best], p[r, best]
    lo = grid[r, np.maximum(best - 1, 0)]
    hi = grid[r, np.minimum(best + 1, n_grid - 1)]
    x1 = hi - _INV_PHI * (hi - lo)
    x2 = lo + _INV_PHI * (hi - lo)

    def pw(x: NDArray) -> NDArray:
        return x * v_of_i(rows, x[:, None])[:, 0]

    p1, p2 = pw(x1), pw(x2)
    for _ in range(n_refine):
        left = p1 >= p2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x_new = np.where(left, hi - _INV_PHI * (hi - lo), lo + _INV_PHI * (hi - lo))
        p_new = pw(x_new)
        x1, x2 = np.where(left, x_new, x2), np.where(left, x1, x_new)
        p1, p2 = np.where(left, p_new, p2), np.where(left, p1, p_new)
    x_r = 0.5 * (lo + hi)
    p_r = pw(x_r)
    take = p_r > p_b
    i_b, p_b = np.where(take, x_r, i_b), np.where(take, p_r, p_b)
    v_b = v_of_i(rows, i_b[:, None])[:, 0]
    return i_b, v_b, p_b


def _power_crossing(
    v_of_i: VoltageAtCurrent, rows: NDArray, a: NDArray, b: NDArray, p_max: float
) -> NDArray[np.float64]:
    """Current between a and b where P = p_max (P(a) <= p_max < P(b) or reverse)."""
    p_a = a * v_of_i(rows, a[:, None])[:, 0]
    lo, hi = a.copy(), b.copy()
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        p_m = mid * v_of_i(rows, mid[:, None])[:, 0]
        same = (p_m <= p_max) == (p_a <= p_max)
        lo = np.where(same, mid, lo)
        hi = np.where(same, hi, mid)
    return lo  # on a's side: P <= p_max when P(a) <= p_max


class _Search:
    """The window's two searches on curves ``v_of_i``: edge currents and the peak.

    The default (any curve): bisection of the current for an edge
    (:func:`_bisect_current`) and a current grid plus golden section for the
    peak (:func:`_max_power`). Strings of the cell model with the compiled
    kernels pass :class:`lusee_sim.string.CompiledStrings` instead (Newton on
    V(I) = edge with the analytic dV/dI; the string MPP's interval Newton cut to
    the window), which has the same two methods.
    """

    def __init__(self, v_of_i: VoltageAtCurrent, n_grid: int, n_refine: int) -> None:
        self.v_of_i, self.n_grid, self.n_refine = v_of_i, n_grid, n_refine

    def edge(
        self, rows: NDArray, top_A: NDArray, target_V: float, below: bool = False
    ) -> NDArray[np.float64]:
        """Current where V(I) falls to ``target_V``: the side V >= target (V < with ``below``)."""
        return _bisect_current(self.v_of_i, rows, top_A, target_V, below)

    def peak(
        self, rows: NDArray, lo_A: NDArray, hi_A: NDArray
    ) -> tuple[NDArray, NDArray, NDArray]:
        """Global maximum of I V(I) on [lo_A, hi_A] per row."""
        return _max_power(self.v_of_i, rows, lo_A, hi_A, self.n_grid, self.n_refine)


def _track(
    v_of_i: VoltageAtCurrent,
    i_top: NDArray[np.float64],
    window: ConverterWindow,
    mpp: tuple[NDArray, NDArray, NDArray] | None,
    n_grid: int,
    n_refine: int,
    search: Any = None,
) -> ConverterResult:
    """Rows (R,) of curves given by ``v_of_i(row_indices, currents (r, m))``.

    ``search`` has the methods of :class:`_Search` (the default, on ``v_of_i``).
    """
    n = i_top.size
    rows = np.arange(n)
    if search is None:
        search = _Search(v_of_i, n_grid, n_refine)
    if mpp is None:
        mpp = search.peak(rows, np.zeros(n), i_top)
    i_m, v_m, p_m = (np.asarray(x, dtype=float).copy() for x in mpp)
    lit = p_m > 0.0
    status = np.zeros(n, dtype=np.int64)
    status[lit & (v_m > window.max_input_V)] = 1
    status[lit & (v_m < window.min_input_V)] = 2
    status[lit & (status == 0) & (i_m > window.max_input_A)] = 3
    status[lit & (status == 0) & (p_m > window.max_input_W)] = 4
    i_out, v_out, p_out = np.where(lit, i_m, 0.0), np.where(lit, v_m, 0.0), np.where(lit, p_m, 0.0)
    todo = np.flatnonzero(status > 0)
    if todo.size:
        sub = todo
        voc = v_of_i(sub, np.zeros((sub.size, 1)))[:, 0]
        top = i_top[sub]
        i_lo = np.zeros(sub.size)
        high = voc > window.max_input_V  # only these curves cross the upper edge
        if high.any():
            i_lo[high] = search.edge(sub[high], top[high], window.max_input_V, True)
        i_hi = search.edge(sub, top, window.min_input_V)
        i_hi = np.minimum(i_hi, window.max_input_A)
        feasible = (voc >= window.min_input_V) & (i_hi >= i_lo)
        i_s = np.zeros(sub.size)
        v_s = np.zeros(sub.size)
        p_s = np.zeros(sub.size)
        f = np.flatnonzero(feasible)
        if f.size:
            i_f, v_f, p_f = search.peak(sub[f], i_lo[f], i_hi[f])
            over = p_f > window.max_input_W
            if np.any(over):
                o = np.flatnonzero(over)
                rows_o = sub[f][o]
                pm = window.max_input_W
                lo_o, hi_o, b_o = i_lo[f][o], i_hi[f][o], i_f[o]
                p_lo = lo_o * v_of_i(rows_o, lo_o[:, None])[:, 0]
                p_hi = hi_o * v_of_i(rows_o, hi_o[:, None])[:, 0]
                x = np.where(
                    p_lo <= pm,
                    _power_crossing(v_of_i, rows_o, lo_o, b_o, pm),
                    np.where(p_hi <= pm, _power_crossing(v_of_i, rows_o, hi_o, b_o, pm), lo_o),
                )
                i_f[o] = x
                v_f[o] = v_of_i(rows_o, x[:, None])[:, 0]
                p_f[o] = np.minimum(x * v_f[o], pm)
                # the limit binds even when the MPP also left the window
            i_s[f], v_s[f], p_s[f] = i_f, v_f, p_f
        status[sub[~feasible]] = 5
        i_out[sub], v_out[sub], p_out[sub] = i_s, v_s, p_s
    lost = np.maximum(np.where(lit, p_m, 0.0) - p_out, 0.0)
    return ConverterResult(i_out, v_out, p_out, np.where(lit, p_m, 0.0), lost, status)


def _check_grid(n_grid: int, n_refine: int) -> None:
    if int(n_grid) < 3 or int(n_refine) < 0:
        raise InputError("n_grid must be >= 3 and n_refine >= 0", field="n_grid")


def _reshape(res: ConverterResult, shape: tuple[int, ...]) -> ConverterResult:
    return ConverterResult(*(np.reshape(getattr(res, k), shape) for k in res.__dataclass_fields__))


# --------------------------------------------------------------------------- entry points


def _interp_rows(x: NDArray, xp: NDArray, fp: NDArray) -> NDArray:
    """Row-wise linear interpolation, clamped: x (R, M), xp (R, K) ascending, fp (R, K)."""
    n_rows, k = xp.shape
    xc = np.clip(x, xp[:, :1], xp[:, -1:])
    span = float(np.max(xp) - np.min(xp)) + 1.0
    off = (np.arange(n_rows) * 3.0 * span)[:, None]
    j = np.searchsorted((xp + off).ravel(), (xc + off).ravel(), side="right").reshape(x.shape)
    j = np.clip(j - np.arange(n_rows)[:, None] * k, 1, k - 1)
    rr = np.arange(n_rows)[:, None]
    x0, x1 = xp[rr, j - 1], xp[rr, j]
    f0, f1 = fp[rr, j - 1], fp[rr, j]
    w = np.where(x1 > x0, (xc - x0) / np.where(x1 > x0, x1 - x0, 1.0), 0.0)
    return f0 + w * (f1 - f0)


def track_in_window(
    voltage_V: ArrayLike,
    power_W: ArrayLike,
    window: ConverterWindow = ConverterWindow(),
    *,
    n_grid: int = 64,
    n_refine: int = 40,
) -> ConverterResult:
    """Operating point inside the window on sampled P-V curves.

    Parameters
    ----------
    voltage_V, power_W : (..., n_points) float [V], [W]
        One curve per leading index (e.g. ``(n_t, n_strings, n_points)``):
        :func:`lusee_sim.string.string_iv_curve`'s ``voltage_V`` and ``power_W``.
        The current ``P / V`` is taken at points with ``V > 0``; between
        points the curve is linear in current (V(I) interpolated), so use
        enough points (200, the default of ``string_iv_curve``, keeps the
        edge power within about 0.1 %).
    window : ConverterWindow
    n_grid, n_refine : int
        Current grid points and golden-section iterations of the search.

    Returns
    -------
    ConverterResult
        Arrays of the leading shape ``(...)``.
    """
    _check_grid(n_grid, n_refine)
    v = np.asarray(voltage_V, dtype=float)
    p = np.asarray(power_W, dtype=float)
    if v.shape != p.shape or v.ndim < 1 or v.shape[-1] < 2:
        raise InputError(
            "expected voltage_V and power_W of one shape (..., n >= 2)", field="voltage_V"
        )
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(p))):
        raise InputError("expected finite curves", field="voltage_V")
    lead = v.shape[:-1]
    v2, p2 = v.reshape(-1, v.shape[-1]), p.reshape(-1, v.shape[-1])
    cur = np.where(v2 > 0.0, p2 / np.where(v2 > 0.0, v2, 1.0), np.nan)
    # points with V <= 0 carry no information on P; keep V(I) down to V = 0 by
    # extending with the largest current seen at V > 0 (dark rows: zeros)
    i_max = np.nan_to_num(np.nanmax(np.where(np.isfinite(cur), cur, np.nan), axis=1, initial=0.0))
    order = np.argsort(np.where(np.isfinite(cur), cur, np.inf), axis=1, kind="stable")
    cs = np.take_along_axis(cur, order, 1)
    vs = np.take_along_axis(v2, order, 1)
    ok = np.isfinite(cs)
    cs = np.where(ok, cs, i_max[:, None])
    vs = np.where(ok, vs, 0.0)
    # a curve that does not start at I = 0 starts at its first point's voltage
    cs = np.concatenate([np.zeros((cs.shape[0], 1)), cs, i_max[:, None] * (1 + 1e-12)], axis=1)
    vs = np.concatenate([vs[:, :1], vs, np.zeros((cs.shape[0], 1))], axis=1)

    def v_of_i(rows: NDArray, current: NDArray) -> NDArray:
        return _interp_rows(current, cs[rows], vs[rows])

    res = _track(v_of_i, i_max * (1 + 1e-12), window, None, n_grid, n_refine)
    return _reshape(res, lead)


def track_callable_in_window(
    voltage_at_current: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    max_current_A: ArrayLike,
    window: ConverterWindow = ConverterWindow(),
    *,
    n_grid: int = 64,
    n_refine: int = 40,
) -> ConverterResult:
    """Operating point inside the window for curves given as a function V(I).

    Parameters
    ----------
    voltage_at_current : callable
        ``f(current_A (R, m)) -> voltage_V (R, m)`` for all R curves at once,
        non-increasing in current along each row.
    max_current_A : (R,) float [A]
        A current at or beyond which each curve's voltage is <= 0 (e.g. the
        largest cell photocurrent of the string).
    window : ConverterWindow
    n_grid, n_refine : int

    Returns
    -------
    ConverterResult
        Arrays of shape (R,).
    """
    _check_grid(n_grid, n_refine)
    i_top = np.atleast_1d(np.asarray(max_current_A, dtype=float))
    n = i_top.size

    def v_of_i(rows: NDArray, current: NDArray) -> NDArray:
        full = np.zeros((n, current.shape[1]))
        full[rows] = current
        return np.asarray(voltage_at_current(full), dtype=float)[rows]

    return _track(v_of_i, i_top, window, None, n_grid, n_refine)


def track_string_in_window(
    cell: Any,
    irradiance_W_m2: ArrayLike,
    temperature_C: ArrayLike,
    window: ConverterWindow = ConverterWindow(),
    *,
    bypass_diodes: str = "per-cell",
    bypass_vf_V: float = 0.4,
    n_grid: int = 64,
    n_refine: int = 40,
) -> ConverterResult:
    """Operating point inside the window for series strings of the cell model.

    The unconstrained MPP is :func:`lusee_sim.string.string_mpp`; only the steps
    whose MPP leaves the window are searched again, on the exact string
    voltage (:func:`lusee_sim.string.string_voltage`). With the compiled string
    kernels (:func:`lusee_sim.string.compiled_strings`) the window edges are
    Newton roots of V(I) = edge with the analytic dV/dI (within
    ``lusee_sim.string._EDGE_TOL_V`` in voltage) and the in-window maximum is the
    string MPP's interval Newton cut to the window; otherwise bisection of the
    current (44 halvings) and a current grid with golden section.

    Parameters
    ----------
    cell : lusee_sim.cell.SingleDiodeParameters or CellParameters or None
    irradiance_W_m2 : (..., n_cells) float [W m-2]
        As for :func:`lusee_sim.string.string_mpp` (leading axes: time, strings).
    temperature_C : (..., n_cells) float [C]
    window : ConverterWindow
    bypass_diodes, bypass_vf_V
        As for :func:`lusee_sim.string.string_mpp`.
    n_grid, n_refine : int

    Returns
    -------
    ConverterResult
        Arrays of the leading shape ``(...)``.
    """
    from lusee_sim.cell import CellParameters, fit_single_diode
    from lusee_sim.string import (
        _MPP_N_GRID,
        _MPP_N_REFINE,
        _cells_state,
        _check_bypass,
        _mpp_of_rows,
        _step_stride,
        compiled_strings,
        string_voltage,
    )

    _check_grid(n_grid, n_refine)
    _check_bypass(bypass_diodes, bypass_vf_V, None)
    sdp = fit_single_diode(cell) if cell is None or isinstance(cell, CellParameters) else cell
    st, g, t = _cells_state(sdp, irradiance_W_m2, temperature_C)
    lead, n_c = g.shape[:-1], g.shape[-1]
    st = st.map(lambda x: np.reshape(x, (-1, n_c)))
    # the unconstrained MPP: lusee_sim.string.string_mpp on the same cell state
    mpp = _mpp_of_rows(
        st, g.reshape(-1, n_c), t.reshape(-1, n_c), bypass_diodes == "per-cell",
        float(bypass_vf_V), _MPP_N_GRID, _MPP_N_REFINE, _step_stride(lead),
    )  # fmt: skip
    i_top = st.photocurrent_A.max(axis=1) * 1.001 + 1e-12

    def v_of_i(rows: NDArray, current: NDArray) -> NDArray:
        sub = st.map(lambda x: x[rows])
        return string_voltage(sub, current, bypass_diodes=bypass_diodes, bypass_vf_V=bypass_vf_V)

    search = compiled_strings(
        st, bypass_diodes=bypass_diodes, bypass_vf_V=bypass_vf_V, stride=_step_stride(lead)
    )
    res = _track(v_of_i, i_top, window, mpp, n_grid, n_refine, search)
    return _reshape(res, lead)


def window_losses(result: ConverterResult, step_h: ArrayLike) -> dict[str, Any]:
    """Energy lost and hours by reason, summed over time (axis 0).

    Parameters
    ----------
    result : ConverterResult
        With time on the first axis.
    step_h : float or (n_t,) float [h]
        Duration of each step.

    Returns
    -------
    dict
        ``energy_lost_Wh`` and ``hours_h``: dicts reason -> array of the
        trailing shape (one value per channel), for every reason of
        :data:`STATUS` but ``"ok"``; ``harvested_Wh`` and ``mpp_Wh``.
    """
    dt = np.asarray(step_h, dtype=float)
    if dt.ndim == 1:
        dt = dt.reshape((-1,) + (1,) * (result.status.ndim - 1))
    if not (np.all(np.isfinite(dt)) and np.all(dt > 0)):
        raise InputError("expected positive step durations", field="step_h")
    energy: dict[str, NDArray] = {}
    hours: dict[str, NDArray] = {}
    for code, name in STATUS.items():
        if code == 0:
            continue
        m = result.status == code
        energy[name] = np.sum(np.where(m, result.lost_W * dt, 0.0), axis=0)
        hours[name] = np.sum(np.where(m, np.broadcast_to(dt, m.shape), 0.0), axis=0)
    return {
        "energy_lost_Wh": energy,
        "hours_h": hours,
        "harvested_Wh": np.sum(result.power_W * dt, axis=0),
        "mpp_Wh": np.sum(result.mpp_power_W * dt, axis=0),
    }
