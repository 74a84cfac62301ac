"""String-wiring optimiser: which cells go in which series string (issue 14).

For a set of cells (e.g. the 52 top cells) with per-step irradiance and
temperature, find the assignment of cells to series strings (string count and
length fixed, or the best of several ``(n_strings, cells_per_string)`` shapes)
that maximises the electrical energy over the window, every string at its own
global maximum power point (the toolkit's default ``pv.mpp = "string"``), a
bypass diode across every cell.

Bypass arrangement
------------------
:mod:`lusee_sim.string` models a bypass diode per cell or none. With a diode per cell
every cell's voltage at any string current is ``max(v_cell(I), -vf) >= v_cell(I)``,
so the string power at every current, and hence its MPP, is at least the MPP
without diodes, for every wiring: the best arrangement among those modelled is
one diode per cell, and the search uses it. The energy of the found and the
drawn wiring without diodes is reported beside it. A diode per group of k cells
is not modelled (``string_mpp`` has no such option).

The fast string evaluator
-------------------------
With a diode per cell, the string's P(I) has at most one local peak between two
consecutive cell photocurrents, just below the upper one (the cell whose
photocurrent is next exceeded limits the current; the cells it does not carry
are bypassed at ``-vf``). So the MPP of any string is the maximum, over its
member cells ``j`` and a few fractions ``f`` close to 1, of
``I * sum_i max(v_i(I), -vf)`` at ``I = f IL_j``. The optimiser tabulates, once,
the voltage of every cell at every candidate current of every cell
(``(n_cells, n_cells x 13, n_t)``; the single-diode inverse by a monotone Newton
iteration); a string's power per step is then a sum over its members and a
maximum over its members' candidates: exact arithmetic on a current grid,
vectorised over steps, and cheap to update when two cells swap. With the default
candidates (``1 - f`` geometric from 0.002 to 0.06 in 10 values, plus
:data:`TAIL_GAPS`) it never exceeds :func:`lusee_sim.string.string_mpp` and falls short
of it by at most about 0.04 % of a string's power at a step and 1e-4 in energy on
the default case (``tests/test_wiring.py`` demands 1 % per step and 0.1 % in
energy); the reported energies are always those of the full model.

The search
----------
Local search by pairwise swaps between strings (for every cell of one string,
the best partner in the other, taken when it gains), to a local optimum, from
several starts: the drawn wiring, two clustering starts (cells ordered by their
energy, and by the time-weighted centre of their shadow, cut into consecutive
strings), optionally random assignments, and simulated-annealing runs over
random swaps from random assignments (the swap neighbourhood has many local
optima within 0.1 % of each other; annealing crosses them). The search runs on
every ``search_stride``-th lit step; the wiring of each start is then evaluated
by :func:`lusee_sim.string.string_mpp` on every step. The evidence of optimality is the
agreement of the starts (how many reach the best energy), an upper bound (every
cell at its own MPP: no mismatch at all, summed over steps) and a reference (the
wiring re-sorted by irradiance at every step).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from lusee_sim.cell import CellParameters, DiodeState, SingleDiodeParameters, diode_parameters_at
from numpy.typing import NDArray

from lusee_geom.errors import InputError

__all__ = [
    "WiringOptions",
    "WiringResult",
    "fast_string_power_W",
    "optimise_wiring",
]

_SOURCE = "wiring"

#: ``1 - I / IL`` of the candidate currents below the knee (dim or strongly
#: mismatched strings peak there).
TAIL_GAPS: tuple[float, ...] = (0.12, 0.25, 0.5)


@dataclass(frozen=True)
class WiringOptions:
    """Settings of :func:`optimise_wiring`.

    Parameters
    ----------
    shapes : sequence of (int, int), optional
        Allowed ``(n_strings, cells_per_string)``; each product must equal the
        number of cells. Default: the drawn wiring's shape (all drawn strings of
        the cells must then have one length).
    search_stride : int
        The search uses every ``search_stride``-th lit step (>= 1); final
        energies use every step.
    n_fractions : int
        Candidate currents per cell of the fast evaluator on the knee (>= 2):
        ``1 - I / IL`` geometric from ``min_gap`` to ``knee_gap``, plus
        :data:`TAIL_GAPS` below the knee.
    min_gap, knee_gap : float
        Range of ``1 - I / IL`` of the knee candidates [-], ``0 < min_gap <
        knee_gap < 0.12`` (the string MPPs of the default case lie at 0.003 to
        0.045: the cell's own knee is at ``1 - Imp / Isc = 0.033``).
    n_random_starts : int
        Random starts of the local search (besides the drawn and the two
        clustering starts), >= 0.
    max_sweeps : int
        Sweeps over all string pairs per local search (>= 1).
    n_anneal : int
        Simulated-annealing runs from random starts (>= 0), each followed by a
        local search.
    anneal_moves : int
        Random swaps tried per annealing run (>= 1).
    anneal_t0, anneal_t1 : float
        Annealing temperature at the first and the last move, as a fraction of
        the start's energy [-] (``0 < anneal_t1 < anneal_t0``; the default 1.5e-4
        is about 3 Wh on the default top panel).
    seed : int
        Seed of the random starts.
    rel_tol : float
        A swap is taken when it gains more than this fraction of the energy [-]
        (the search tables are float32: keep it above 1e-7).
    """

    shapes: Sequence[tuple[int, int]] | None = None
    search_stride: int = 4
    n_fractions: int = 10
    min_gap: float = 2e-3
    knee_gap: float = 0.06
    n_random_starts: int = 0
    max_sweeps: int = 30
    n_anneal: int = 5
    anneal_moves: int = 20000
    anneal_t0: float = 1.5e-4
    anneal_t1: float = 5e-7
    seed: int = 0
    rel_tol: float = 1e-7

    def __post_init__(self) -> None:
        for name, lo in (
            ("search_stride", 1),
            ("n_fractions", 2),
            ("n_random_starts", 0),
            ("max_sweeps", 1),
            ("n_anneal", 0),
            ("anneal_moves", 1),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < lo:
                raise InputError(
                    f"expected an integer >= {lo}, got {value!r}", source=_SOURCE, field=name
                )
        for name in ("min_gap", "knee_gap"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 < value < TAIL_GAPS[0]):
                raise InputError(
                    f"expected a number in (0, {TAIL_GAPS[0]}), got {value!r}",
                    source=_SOURCE,
                    field=name,
                )
        if not (
            isinstance(self.anneal_t0, int | float)
            and isinstance(self.anneal_t1, int | float)
            and 0.0 < self.anneal_t1 < self.anneal_t0 < 1.0
        ):
            raise InputError(
                f"expected 0 < anneal_t1 < anneal_t0 < 1, got {self.anneal_t1!r} and "
                f"{self.anneal_t0!r}",
                source=_SOURCE,
                field="anneal_t0",
            )
        if self.min_gap >= self.knee_gap:
            raise InputError(
                f"expected min_gap < knee_gap, got {self.min_gap!r} >= {self.knee_gap!r}",
                source=_SOURCE,
                field="min_gap",
            )
        if not (isinstance(self.rel_tol, int | float) and 0.0 <= self.rel_tol < 1e-2):
            raise InputError(
                f"expected a number in [0, 0.01), got {self.rel_tol!r}",
                source=_SOURCE,
                field="rel_tol",
            )

    def fractions(self) -> NDArray[np.float64]:
        """(n_fractions + 3,) candidate currents as fractions of a cell's photocurrent [-]."""
        gaps = np.concatenate(
            [np.geomspace(self.min_gap, self.knee_gap, self.n_fractions), np.array(TAIL_GAPS)]
        )
        return 1.0 - gaps


@dataclass(frozen=True)
class WiringResult:
    """The optimised wiring of a set of cells.

    Attributes
    ----------
    cell_id : (n,) str
        The optimised cells, in layout order.
    drawn_string : (n,) str
        Their string in the given layout.
    string_of_cell : (n,) str
        Their string in the optimised wiring.
    strings : dict
        New string id -> tuple of cell ids in series order.
    shape : (int, int)
        ``(n_strings, cells_per_string)`` of the optimum.
    bypass_diodes : str
        ``"per-cell"`` (see the module notes).
    energy_drawn_Wh, energy_Wh : float
        Energy of the cells' strings over the window [Wh], drawn and optimised
        (full electrical model, every step, after derates and converter).
    gain_Wh, gain_percent : float
        ``energy_Wh - energy_drawn_Wh`` [Wh] and in per cent of the drawn.
    upper_bound_Wh : float
        Every cell at its own MPP, summed [Wh]: no wiring can exceed it.
    per_step_sorted_Wh : float
        A reference, not a proven bound: the energy if the wiring could change at
        every step, the cells sorted by irradiance and cut into strings of the
        optimum's shape [Wh].
    energy_no_bypass_Wh : dict
        ``"drawn"`` and ``"optimised"`` energy without bypass diodes [Wh].
    starts : tuple of dict
        Per start: ``name``, ``shape``, ``search_Wh`` (fast evaluator on the
        search steps, scaled to the window), ``energy_Wh`` (full model).
    n_starts_at_best : int
        Starts whose full-model energy is within 1e-6 (relative) of the best.
    evaluator_error : float
        Relative difference of the fast evaluator from the full model on the
        optimum's energy over the search steps [-].
    elapsed_s : float
        Wall time of the optimisation [s].
    layout : lusee_geom.layout.Layout
        The whole layout with the new ``string_id`` of the optimised cells (rows
        in the original order; the other cells unchanged).
    """

    cell_id: NDArray[np.str_]
    drawn_string: NDArray[np.str_]
    string_of_cell: NDArray[np.str_]
    strings: dict[str, tuple[str, ...]]
    shape: tuple[int, int]
    bypass_diodes: str
    energy_drawn_Wh: float
    energy_Wh: float
    gain_Wh: float
    gain_percent: float
    upper_bound_Wh: float
    per_step_sorted_Wh: float
    energy_no_bypass_Wh: dict[str, float]
    starts: tuple[dict[str, Any], ...]
    n_starts_at_best: int
    evaluator_error: float
    elapsed_s: float
    layout: Any = field(repr=False)

    def to_csv(self, path: Any) -> Any:
        """Write :attr:`layout` as a layout CSV (:meth:`lusee_geom.layout.Layout.to_csv`)."""
        return self.layout.to_csv(path)

    def rewired_table(self, table: Any) -> Any:
        """``table`` with the optimised ``string_id`` of its cells.

        A shading table records each cell's string and
        :meth:`~lusee_geom.tables.ShadingTable.check_matches` refuses a layout
        that wires them otherwise: run the new layout on this table (the
        geometry, hence the shading, is the same).
        """
        pos = {c: k for k, c in enumerate(self.layout.cell_id.tolist())}
        try:
            rows = [pos[c] for c in table.cell_id.tolist()]
        except KeyError as exc:
            raise InputError(
                f"cell {exc.args[0]!r} of the table is not in the layout",
                source=_SOURCE,
                field="cell_id",
            ) from None
        return table.replace(string_id=np.asarray(self.layout.string_id)[rows])

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays)."""
        return {
            "shape": list(self.shape),
            "bypass_diodes": self.bypass_diodes,
            "energy_drawn_Wh": self.energy_drawn_Wh,
            "energy_Wh": self.energy_Wh,
            "gain_Wh": self.gain_Wh,
            "gain_percent": self.gain_percent,
            "upper_bound_Wh": self.upper_bound_Wh,
            "per_step_sorted_Wh": self.per_step_sorted_Wh,
            "energy_no_bypass_Wh": dict(self.energy_no_bypass_Wh),
            "strings": {k: list(v) for k, v in self.strings.items()},
            "n_starts": len(self.starts),
            "n_starts_at_best": self.n_starts_at_best,
            "starts": [dict(s) for s in self.starts],
            "evaluator_error": self.evaluator_error,
            "elapsed_s": self.elapsed_s,
        }


# --------------------------------------------------------------------------- evaluator


def _cell_voltage(state: DiodeState, current_A: np.ndarray, vf: float) -> np.ndarray:
    """Terminal voltage of cells at given currents, clamped at ``-vf`` [V].

    The forward single-diode inverse ``IL - I = I0 expm1(Vd / a) + Vd / Rsh`` by
    Newton's method from above the root (the residual is concave and
    decreasing, so the iterates fall monotonically onto it); the breakdown term
    of the reverse bias is negligible above ``-vf`` and left out.
    """
    il, li0 = state.photocurrent_A, state.log_saturation_current
    a, rs = state.nNsVth_V, state.resistance_series_ohm
    gsh = 1.0 / state.resistance_shunt_ohm
    x = il - current_A
    xp = np.maximum(x, 1e-300)
    # a ln(1 + x / I0) ignores the shunt, x Rsh the diode: both lie above the root.
    vd = np.where(x > 0.0, np.minimum(a * np.logaddexp(0.0, np.log(xp) - li0), xp / gsh), 0.0)
    i0 = np.exp(li0)
    for _ in range(6):
        e = np.exp(li0 + vd / a)
        f = x - (e - i0) - vd * gsh
        vd = vd + f / (e / a + gsh)
    return np.maximum(vd - current_A * rs, -vf)


class _Table:
    """Candidate currents and cell voltages of a set of cells, per step.

    ``current`` (n*M, n_t): candidate ``j*M + m`` is ``f_m IL_j`` of cell ``j``;
    ``volt`` (n, n*M, n_t): the voltage of cell ``i`` at every candidate current.
    """

    def __init__(
        self,
        sdp: SingleDiodeParameters,
        g: np.ndarray,
        t: np.ndarray,
        vf: float,
        fractions: np.ndarray,
        dtype: type = np.float64,
    ) -> None:
        st = diode_parameters_at(sdp, g, t)
        n_t, n = g.shape
        m = fractions.size
        self.m = m
        self.n = n
        cur = st.photocurrent_A[:, :, None] * fractions  # (n_t, n, M)
        current = np.ascontiguousarray(cur.reshape(n_t, n * m).T)  # (C, n_t)
        volt = np.empty((n, n * m, n_t), dtype=dtype)
        step = max(1, (1 << 21) // max(n * m * n, 1))
        for k in range(0, n_t, step):
            sl = slice(k, min(k + step, n_t))
            st_k = st.map(lambda x, sl=sl: x[sl].T[:, None, :])  # (n, 1, steps)
            volt[:, :, sl] = _cell_voltage(st_k, current[None, :, sl], vf)
        self.volt = volt
        self.current = current.astype(dtype)

    def cols(self, members: np.ndarray) -> np.ndarray:
        return (np.asarray(members)[:, None] * self.m + np.arange(self.m)).ravel()

    def string_power(self, members: np.ndarray) -> np.ndarray:
        """(n_t,) MPP power [W] of the string of ``members`` (cell indices)."""
        cols = self.cols(members)
        v = self.volt[members[:, None], cols[None, :]].sum(axis=0)  # (K, n_t)
        return np.maximum((self.current[cols] * v).max(axis=0), 0.0).astype(float)


def _as_sdp(cell: SingleDiodeParameters | CellParameters | None) -> SingleDiodeParameters:
    from lusee_sim.string import _as_sdp as as_sdp

    return as_sdp(cell)


def fast_string_power_W(
    cell: SingleDiodeParameters | CellParameters | None,
    irradiance_W_m2: Any,
    temperature_C: Any,
    *,
    bypass_vf_V: float = 0.4,
    options: WiringOptions | None = None,
) -> NDArray[np.float64]:
    """MPP power of series strings with a bypass diode per cell, by the fast evaluator.

    The maximum of ``I * sum max(v_i(I), -vf)`` over currents just below every
    cell's photocurrent (module notes); compare :func:`lusee_sim.string.string_mpp`.

    Parameters
    ----------
    cell : SingleDiodeParameters or CellParameters or None
        The cell model (None: the default 3G30C).
    irradiance_W_m2 : array_like
        Irradiance [W m-2], shape ``(n_t, N)`` (steps, cells of one string).
    temperature_C : array_like
        Cell temperature [C], broadcastable to the irradiance.
    bypass_vf_V : float
        Bypass diode forward drop [V], >= 0.
    options : WiringOptions, optional
        ``n_fractions`` and ``min_gap`` set the candidate currents.

    Returns
    -------
    (n_t,) float
        String power [W] (0 in the dark).
    """
    options = options or WiringOptions()
    g = np.asarray(irradiance_W_m2, dtype=float)
    if g.ndim != 2 or g.shape[1] < 1:
        raise InputError(f"expected shape (n_t, n_cells), got {g.shape}", field="irradiance_W_m2")
    try:
        t = np.broadcast_to(np.asarray(temperature_C, dtype=float), g.shape)
    except ValueError:
        raise InputError(
            f"shape {np.shape(temperature_C)} does not broadcast to {g.shape}",
            field="temperature_C",
        ) from None
    if not (math.isfinite(bypass_vf_V) and bypass_vf_V >= 0.0):
        raise InputError(f"expected a number >= 0, got {bypass_vf_V!r}", field="bypass_vf_V")
    table = _Table(_as_sdp(cell), g, t, float(bypass_vf_V), options.fractions())
    return table.string_power(np.arange(g.shape[1]))


# --------------------------------------------------------------------------- search


class _Search:
    """Pairwise-swap local search on a :class:`_Table`; energies in W x steps."""

    def __init__(self, table: _Table, rel_tol: float) -> None:
        self.tab = table
        self.rel_tol = rel_tol

    def energy(self, groups: list[np.ndarray]) -> float:
        return float(sum(self.tab.string_power(g).sum() for g in groups))

    def _swapped(
        self, w: np.ndarray, members: np.ndarray, outs: np.ndarray, ins: np.ndarray
    ) -> np.ndarray:
        """Energies of the string ``members`` with ``outs[p]`` replaced by ``ins[p]``.

        ``w`` (n*M, n_t) the string's voltage sum at every candidate current;
        ``outs``, ``ins`` (P,) cell indices; returns (P,) energies [W x steps].
        """
        tab = self.tab
        vol, cur, m = tab.volt, tab.current, tab.m
        cols = tab.cols(members)  # (K,)
        # candidates of the members: w - v_out + v_in, without those of the cell leaving
        v = w[None, cols] - vol[outs[:, None], cols[None, :]] + vol[ins[:, None], cols[None, :]]
        p_mem = cur[None, cols] * v  # (P, K, n_t)
        owner = np.repeat(members, m)  # (K,)
        p_mem[outs[:, None] == owner[None, :]] = -np.inf
        # candidates of the incoming cell
        cols_in = tab.cols(ins).reshape(len(ins), m)  # (P, M)
        v_in = w[cols_in] - vol[outs[:, None], cols_in] + vol[ins[:, None], cols_in]
        p_in = (cur[cols_in] * v_in).max(axis=1)  # (P, n_t)
        p = np.maximum(p_mem.max(axis=1), p_in)
        return np.maximum(p, 0.0).sum(axis=1, dtype=float)

    def local_search(self, groups: list[np.ndarray], max_sweeps: int) -> list[np.ndarray]:
        tab = self.tab
        groups = [np.array(g) for g in groups]
        w = [tab.volt[g].sum(axis=0) for g in groups]
        e = [float(tab.string_power(g).sum()) for g in groups]
        n_s = len(groups)
        for _ in range(max_sweeps):
            improved = False
            for s in range(n_s):
                for r in range(s + 1, n_s):
                    for pos in range(len(groups[s])):
                        i = groups[s][pos]
                        cand = groups[r]
                        e_s = self._swapped(w[s], groups[s], np.full(len(cand), i), cand)
                        e_r = self._swapped(w[r], cand, cand, np.full(len(cand), i))
                        gain = e_s + e_r - (e[s] + e[r])
                        q = int(np.argmax(gain))
                        if gain[q] > self.rel_tol * max(sum(e), 1e-300):
                            j = groups[r][q]
                            w[s] += tab.volt[j] - tab.volt[i]
                            w[r] += tab.volt[i] - tab.volt[j]
                            groups[s][pos], groups[r][q] = j, i
                            e[s], e[r] = float(e_s[q]), float(e_r[q])
                            improved = True
            if not improved:
                break
        return [np.sort(g) for g in groups]

    def anneal(
        self,
        groups: list[np.ndarray],
        n_moves: int,
        t0: float,
        t1: float,
        rng: np.random.Generator,
    ) -> list[np.ndarray]:
        """Simulated annealing over random pairwise swaps (Metropolis acceptance,
        temperature geometric from ``t0`` to ``t1`` x the start's energy); returns
        the best wiring visited."""
        tab = self.tab
        groups = [np.array(g) for g in groups]
        n_s = len(groups)
        if n_s < 2:
            return groups
        w = [tab.volt[g].sum(axis=0) for g in groups]
        e = [float(tab.string_power(g).sum()) for g in groups]
        total = sum(e)
        temp0, temp1 = t0 * max(total, 1e-300), t1 * max(total, 1e-300)
        best, e_best = [g.copy() for g in groups], total
        first = rng.integers(0, n_s, n_moves)
        other = (first + 1 + rng.integers(0, n_s - 1, n_moves)) % n_s
        pos = rng.random((n_moves, 2))
        accept = rng.random(n_moves)
        for k in range(n_moves):
            s, r = int(first[k]), int(other[k])
            a = int(pos[k, 0] * len(groups[s]))
            b = int(pos[k, 1] * len(groups[r]))
            i, j = groups[s][a], groups[r][b]
            e_s = self._swapped(w[s], groups[s], np.array([i]), np.array([j]))[0]
            e_r = self._swapped(w[r], groups[r], np.array([j]), np.array([i]))[0]
            delta = e_s + e_r - e[s] - e[r]
            temp = temp0 * (temp1 / temp0) ** (k / n_moves)
            if delta >= 0.0 or accept[k] < math.exp(delta / temp):
                w[s] += tab.volt[j] - tab.volt[i]
                w[r] += tab.volt[i] - tab.volt[j]
                groups[s][a], groups[r][b] = j, i
                e[s], e[r] = float(e_s), float(e_r)
                total += delta
                if total > e_best:
                    best, e_best = [g.copy() for g in groups], total
        return best


def _chunked(order: np.ndarray, n_strings: int, length: int) -> list[np.ndarray]:
    return [np.sort(order[k * length : (k + 1) * length]) for k in range(n_strings)]


def _canonical(groups: list[np.ndarray]) -> tuple[tuple[int, ...], ...]:
    return tuple(sorted(tuple(int(x) for x in np.sort(g)) for g in groups))


# --------------------------------------------------------------------------- driver


def _select_cells(layout: Any, panel: str | None, cells: Sequence[str] | None) -> np.ndarray:
    if panel is not None and cells is not None:
        raise InputError("give a panel or cell ids, not both", source=_SOURCE, field="cells")
    if cells is not None:
        pos = {c: k for k, c in enumerate(layout.cell_id.tolist())}
        missing = [c for c in cells if c not in pos]
        if missing:
            raise InputError(
                f"cell id(s) {', '.join(map(repr, missing[:5]))} not in the layout",
                source=_SOURCE,
                field="cells",
            )
        if len(set(cells)) != len(cells):
            raise InputError("a cell id is listed twice", source=_SOURCE, field="cells")
        idx = np.sort(np.array([pos[c] for c in cells], dtype=np.intp))
    elif panel is not None:
        idx = np.flatnonzero(np.asarray(layout.panel) == panel)
        if idx.size == 0:
            raise InputError(
                f"no panel {panel!r}; expected one of {', '.join(layout.panels)}",
                source=_SOURCE,
                field="panel",
            )
    else:
        idx = np.arange(layout.n_cells)
    if idx.size < 2:
        raise InputError("expected at least 2 cells to wire", source=_SOURCE, field="cells")
    area = np.asarray(layout.area_m2)[idx]
    if not np.allclose(area, area[0], rtol=1e-9, atol=0.0):
        raise InputError(
            "the cells to wire have different areas; expected one cell size (a string's "
            "cell model is scaled to its mean cell area)",
            source=_SOURCE,
            field="cells",
        )
    return idx


def _drawn_groups(layout: Any, idx: np.ndarray) -> list[np.ndarray]:
    """The drawn strings of the selected cells, as indices into ``idx``."""
    sid = np.asarray(layout.string_id)[idx]
    out = []
    for s in dict.fromkeys(sid.tolist()):
        members = np.flatnonzero(sid == s)
        full = layout.strings[s]
        if len(full) != len(members):
            raise InputError(
                f"string {s!r} has cells inside and outside the set to wire; expected "
                "whole strings",
                source=_SOURCE,
                field="cells",
            )
        out.append(members)
    return out


def _shapes(options: WiringOptions, drawn: list[np.ndarray], n: int) -> list[tuple[int, int]]:
    if options.shapes is None:
        lengths = {len(g) for g in drawn}
        if len(lengths) != 1:
            raise InputError(
                f"the drawn strings have lengths {sorted(lengths)}; give options.shapes",
                source=_SOURCE,
                field="shapes",
            )
        return [(len(drawn), lengths.pop())]
    shapes = []
    for sh in options.shapes:
        try:
            k, length = (int(x) for x in sh)
        except (TypeError, ValueError):
            raise InputError(
                f"expected (n_strings, cells_per_string), got {sh!r}",
                source=_SOURCE,
                field="shapes",
            ) from None
        if k < 1 or length < 1 or k * length != n:
            raise InputError(
                f"{k} x {length} does not wire {n} cells; expected n_strings x "
                f"cells_per_string = {n}",
                source=_SOURCE,
                field="shapes",
            )
        shapes.append((k, length))
    if not shapes:
        raise InputError("expected at least one shape", source=_SOURCE, field="shapes")
    return shapes


def _effective(table: Any, layout: Any, config: Any, temperature_C: Any) -> tuple:
    """Irradiance and temperature the electrical model sees, as in ``lusee_sim.power``:
    (n_t, n_cells) each, plus the step [h]."""
    from lusee_sim.power import (
        _given_temperature_C,
        _step_h,
        cell_irradiance_W_m2,
        electrical_inputs,
    )

    table.check_matches(layout)
    table = table.reordered_to(layout)
    irr = cell_irradiance_W_m2(table, config)
    temp = _given_temperature_C(table, temperature_C)
    g, t = electrical_inputs(irr, temp, layout, config)
    return g, t, _step_h(table)


def _full_energy(cell, g, t, groups, bypass, vf) -> float:
    """Sum over strings and steps of the string MPP power (full model) [W x steps]."""
    from lusee_sim.string import string_mpp

    total = 0.0
    by_len: dict[int, list[np.ndarray]] = {}
    for grp in groups:
        by_len.setdefault(len(grp), []).append(grp)
    for members in by_len.values():
        cols = np.stack(members)
        op = string_mpp(cell, g[:, cols], t[:, cols], bypass_diodes=bypass, bypass_vf_V=vf)
        total += float(op.power_W.sum())
    return total


def _name_strings(
    groups: list[np.ndarray], drawn: list[np.ndarray], drawn_names: list[str], prefix: str
) -> list[str]:
    """Name each new string after the drawn string it shares most cells with
    (a one-to-one matching), or ``PREFIX-w1``... when the count differs."""
    if len(groups) != len(drawn):
        return [f"{prefix}-w{k + 1}" for k in range(len(groups))]
    from scipy.optimize import linear_sum_assignment

    overlap = np.array([[len(np.intersect1d(g, d)) for d in drawn] for g in groups])
    rows, cols = linear_sum_assignment(-overlap)
    names = [""] * len(groups)
    for r, c in zip(rows, cols, strict=True):
        names[r] = drawn_names[c]
    return names


def optimise_wiring(
    table: Any,
    layout: Any,
    config: Any = None,
    *,
    temperature_C: Any,
    panel: str | None = None,
    cells: Sequence[str] | None = None,
    options: WiringOptions | None = None,
) -> WiringResult:
    """Find the wiring of a set of cells into series strings with the most energy.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
        The shading table (matched to the layout by ``cell_id``).
    layout : lusee_geom.layout.Layout
        The cells and the drawn wiring (``string_id``).
    config : lusee_sim.power.PVConfig, optional
        The PV settings (cell, derates, converter, ``bypass_vf_V``); default
        :class:`lusee_sim.power.PVConfig`. ``config.model`` must be ``"electrical"``.
    temperature_C : float or (n_t,) or (n_t, n_cells) float
        PV temperature [C] in the layout's cell order (e.g.
        ``ModelChain.pv_temperature_C``).
    panel : str, optional
        Wire the cells of this panel.
    cells : sequence of str, optional
        Wire these cells (ids); default with no ``panel``: all cells. The set
        must consist of whole drawn strings and cells of one area.
    options : WiringOptions, optional

    Returns
    -------
    WiringResult

    Raises
    ------
    InputError
        Unknown panel or cells, strings cut by the set, cells of different
        areas, a shape that does not wire the cells, or the simple model.
    """
    from lusee_sim.cell import CellParameters
    from lusee_sim.power import PVConfig
    from lusee_sim.string import StringOptions, cell_mpp, string_mpp

    from lusee_geom.layout import Layout

    t_start = time.perf_counter()
    config = config or PVConfig()
    options = options or WiringOptions()
    if config.model != "electrical":
        raise InputError(
            f"the optimiser needs the electrical model, got {config.model!r}",
            source=_SOURCE,
            field="pv.model",
        )
    idx = _select_cells(layout, panel, cells)
    n = idx.size
    drawn = _drawn_groups(layout, idx)
    shapes = _shapes(options, drawn, n)
    vf = float(StringOptions.from_mapping(config.string, source="[pv.string]").bypass_vf_V)
    g_all, t_all, step_h = _effective(table, layout, config, temperature_C)
    g, t = g_all[:, idx], t_all[:, idx]
    cell = CellParameters.from_mapping(config.cell, source="[pv.cell]").scaled_to_area(
        float(np.asarray(layout.area_m2)[idx].mean())
    )
    sdp = _as_sdp(cell)
    scale = step_h * config.converter_efficiency  # W x steps -> Wh
    lit = np.flatnonzero(g.max(axis=1) > 0.0)
    search_steps = lit[:: options.search_stride]
    if search_steps.size == 0:
        raise InputError("no lit step: nothing to optimise", source=_SOURCE, field="table")
    stride_scale = lit.size / search_steps.size
    tab = _Table(sdp, g[search_steps], t[search_steps], vf, options.fractions(), np.float32)
    search = _Search(tab, options.rel_tol)
    rng = np.random.default_rng(options.seed)

    # clustering orders: by energy, and by the time-weighted centre of the shadow
    energy_rel = g[lit].sum(axis=0) / max(g[lit].sum(axis=0).max(), 1e-300)
    deficit = np.clip(1.0 - g[lit] / np.maximum(g[lit].max(axis=1, keepdims=True), 1e-300), 0, 1)
    weight = deficit.sum(axis=0)
    centre = (deficit * np.arange(lit.size)[:, None]).sum(axis=0) / np.maximum(weight, 1e-300)
    orders = {
        "by energy": np.argsort(energy_rel, kind="stable"),
        "by shadow time": np.lexsort((-weight, centre)),
    }
    starts: list[dict[str, Any]] = []
    seen: dict[tuple, float] = {}
    best: tuple[float, list[np.ndarray], tuple[int, int]] | None = None
    for k_str, length in shapes:
        inits: list[tuple[str, list[np.ndarray]]] = []
        if (k_str, length) == (len(drawn), len(drawn[0])) and all(len(d) == length for d in drawn):
            inits.append(("drawn", [d.copy() for d in drawn]))
        for name, order in orders.items():
            inits.append((name, _chunked(order, k_str, length)))
        for r in range(options.n_random_starts):
            inits.append((f"random {r + 1}", _chunked(rng.permutation(n), k_str, length)))
        for r in range(options.n_anneal):
            start = _chunked(rng.permutation(n), k_str, length)
            annealed = search.anneal(
                start, options.anneal_moves, options.anneal_t0, options.anneal_t1, rng
            )
            inits.append((f"anneal {r + 1}", annealed))
        for name, groups in inits:
            found = search.local_search(groups, options.max_sweeps)
            key = _canonical(found)
            if key not in seen:
                seen[key] = _full_energy(cell, g, t, found, "per-cell", vf) * scale
            e_full = seen[key]
            starts.append(
                {
                    "name": name,
                    "shape": [k_str, length],
                    "search_Wh": search.energy(found) * stride_scale * scale,
                    "energy_Wh": e_full,
                }
            )
            if best is None or e_full > best[0]:
                best = (e_full, found, (k_str, length))
    assert best is not None
    e_best, groups, shape = best
    e_drawn = _full_energy(cell, g, t, drawn, "per-cell", vf) * scale
    n_at_best = sum(1 for s in starts if s["energy_Wh"] >= e_best * (1.0 - 1e-6))
    # evaluator against the full model on the search steps, for the optimum
    e_fast = search.energy(groups)
    e_ref = _full_energy(cell, g[search_steps], t[search_steps], groups, "per-cell", vf)
    _, _, p_cell = cell_mpp(sdp, g, t)
    bound = float(p_cell.sum()) * scale
    order = np.argsort(-g, axis=1, kind="stable")
    g_sorted = np.take_along_axis(g, order, 1).reshape(g.shape[0], shape[0], shape[1])
    t_sorted = np.take_along_axis(t, order, 1).reshape(g.shape[0], shape[0], shape[1])
    per_step = string_mpp(sdp, g_sorted, t_sorted, bypass_vf_V=vf).power_W.sum() * scale
    no_bypass = {
        "drawn": _full_energy(cell, g, t, drawn, "none", vf) * scale,
        "optimised": _full_energy(cell, g, t, groups, "none", vf) * scale,
    }

    drawn_names = [str(layout.string_id[idx[d[0]]]) for d in drawn]
    prefix = str(layout.panel[idx[0]]) if panel is not None else "wired"
    names = _name_strings(groups, drawn, drawn_names, prefix)
    others = set(np.asarray(layout.string_id).tolist()) - set(drawn_names)
    clash = [s for s in names if s in others]
    if clash:
        names = [f"{prefix}-w{k + 1}" for k in range(len(groups))]
    new_sid = np.asarray(layout.string_id).astype(object).copy()
    local_sid = np.empty(n, dtype=object)
    for name, grp in zip(names, groups, strict=True):
        new_sid[idx[grp]] = name
        local_sid[grp] = name
    new_layout = Layout(
        layout.cell_id,
        new_sid.astype(str),
        layout.panel,
        layout.center_m,
        layout.u,
        layout.v,
        layout.width_m,
        layout.height_m,
        source=layout.source,
    )
    cid = np.asarray(layout.cell_id)[idx]
    order = np.argsort([names.index(s) for s in names])
    strings = {names[k]: tuple(cid[groups[k]].tolist()) for k in order}
    return WiringResult(
        cell_id=cid,
        drawn_string=np.asarray(layout.string_id)[idx],
        string_of_cell=local_sid.astype(str),
        strings=strings,
        shape=shape,
        bypass_diodes="per-cell",
        energy_drawn_Wh=e_drawn,
        energy_Wh=e_best,
        gain_Wh=e_best - e_drawn,
        gain_percent=100.0 * (e_best - e_drawn) / e_drawn if e_drawn > 0 else math.nan,
        upper_bound_Wh=bound,
        per_step_sorted_Wh=float(per_step),
        energy_no_bypass_Wh=no_bypass,
        starts=tuple(starts),
        n_starts_at_best=n_at_best,
        evaluator_error=(e_fast - e_ref) / e_ref if e_ref > 0 else 0.0,
        elapsed_s=time.perf_counter() - t_start,
        layout=new_layout,
    )
