"""The interval-Newton string MPP against the grid-and-golden-section search and a
20 001-point brute force, and the compiled kernels against the same code run by
Python and against the vectorised NumPy path."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from lusee_sim import string as S
from lusee_sim.cell import CellParameters, diode_parameters_at, fit_single_diode

from lusee_geom.errors import InputError

SDP = fit_single_diode(CellParameters())
N = 13
HAVE_NUMBA = importlib.util.find_spec("numba") is not None
PY_KERNELS = S._build_kernels(lambda f: f)  # the kernels' code, run by Python


def _shaded_strings(n_rows: int, seed: int, g_min: float = 0.0):
    """Random partial shading: 1-4 cells of each string at their own irradiance."""
    rng = np.random.default_rng(seed)
    g_full = rng.uniform(max(g_min, 300.0), 1361.0, (n_rows, 1))
    g = np.repeat(g_full, N, axis=1)
    t = np.repeat(rng.uniform(-150.0, 120.0, (n_rows, 1)), N, axis=1)
    for r in range(n_rows):
        k = rng.integers(1, 5)
        cells = rng.choice(N, k, replace=False)
        g[r, cells] = rng.uniform(g_min, 1.0, k) * g_full[r, 0]
        if rng.uniform() < 0.3:  # some strings also see a warmer cell
            t[r, cells[0]] += 15.0
    return g, t


def _numpy_power(st, current):
    """I V(I) by the vectorised NumPy cell solver (independent of the kernels)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(S.BACKEND_ENV, "numpy")
        return current * S.string_voltage(st, current)


def _kernel_mpp(kernels, g, t):
    st = diode_parameters_at(SDP, g, t)
    return S._mpp_kernel_rows(kernels, st, True, 0.4)


def test_interval_newton_against_grid_golden_and_brute_force(monkeypatch):
    g, t = _shaded_strings(24, seed=11, g_min=0.05)
    st = diode_parameters_at(SDP, g, t)
    i_new, v_new, p_new = _kernel_mpp(PY_KERNELS, g, t)
    monkeypatch.setenv(S.BACKEND_ENV, "numpy")
    old = S.string_mpp(SDP, g, t)
    # the reported point lies on the curve (an independent solve at its current)
    p_at = _numpy_power(st, i_new[:, None])[:, 0]
    np.testing.assert_allclose(p_new, p_at, rtol=1e-9)
    np.testing.assert_allclose(i_new * v_new, p_new, rtol=1e-15)
    # never below the brute force over 20 001 currents from 0 to the largest IL
    grid = np.linspace(0.0, 1.0, 20_001)[None, :] * st.photocurrent_A.max(axis=1)[:, None]
    p_brute = _numpy_power(st, grid).max(axis=1)
    assert np.all(p_new >= p_brute * (1.0 - 1e-9))
    # and never below the grid-and-golden-section search, equal to 1e-9 where that
    # search did not miss the peak
    assert np.all(p_new >= old.power_W * (1.0 - 1e-9))
    same = p_new <= old.power_W * (1.0 + 1e-6)
    assert same.mean() > 0.8
    np.testing.assert_allclose(p_new[same], old.power_W[same], rtol=1e-9)


def test_interval_newton_dark_cells_and_one_class(monkeypatch):
    # dark cells in lit strings, fully lit strings (one class), and a string whose
    # lit cells cannot beat the diode drops of the dark ones
    g = np.full((4, N), 1361.0)
    t = np.full((4, N), 20.0)
    g[1, :4] = 0.0
    g[2, 1:] = 0.0
    g[3, :6] = 20.0
    i_new, v_new, p_new = _kernel_mpp(PY_KERNELS, g, t)
    monkeypatch.setenv(S.BACKEND_ENV, "numpy")
    old = S.string_mpp(SDP, g, t)
    p1 = float(S.cell_mpp(SDP, 1361.0, 20.0)[2])  # golden section: 4e-12 below
    assert p_new[0] == pytest.approx(N * p1, rel=1e-10) and p_new[0] >= N * p1
    np.testing.assert_allclose(p_new[[0, 1, 3]], old.power_W[[0, 1, 3]], rtol=1e-9)
    # one lit cell and 12 dark ones: only the sub-uW shunt peak before the
    # bypass diodes conduct (P = V^2 / (4 * 12 Rsh) at microamps)
    assert 0.0 <= p_new[2] < 1e-6
    assert np.all(np.isfinite(v_new)) and np.all(i_new >= 0.0)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_compiled_kernels_match_python_and_numpy(monkeypatch):
    g, t = _shaded_strings(40, seed=5)
    monkeypatch.setenv(S.BACKEND_ENV, "numba")
    assert S.string_backend() == "numba"
    compiled = S.string_mpp(SDP, g, t)
    _, _, p_py = _kernel_mpp(PY_KERNELS, g, t)
    np.testing.assert_allclose(compiled.power_W, p_py, rtol=1e-13)
    # the string voltage: compiled kernel against the vectorised solver (whose
    # residual tolerance of 1e-12 A times Rsh allows ~1e-8 V per cell)
    st = diode_parameters_at(SDP, g, t)
    cur = np.linspace(0.0, 1.0, 33)[None, :] * st.photocurrent_A.max(axis=1)[:, None]
    v_fast = S.string_voltage(st, cur)
    monkeypatch.setenv(S.BACKEND_ENV, "numpy")
    assert S.string_backend() == "numpy"
    v_ref = S.string_voltage(st, cur)
    np.testing.assert_allclose(v_fast, v_ref, rtol=0, atol=N * 2e-8)
    # and the vectorised MPP search agrees with the compiled one where it finds the peak
    ref = S.string_mpp(SDP, g, t).power_W
    assert np.all(compiled.power_W >= ref * (1.0 - 1e-9))


def test_backend_choice_is_checked(monkeypatch):
    monkeypatch.setenv(S.BACKEND_ENV, "fast")
    with pytest.raises(InputError, match=S.BACKEND_ENV):
        S.string_backend()
    monkeypatch.setenv(S.BACKEND_ENV, "numpy")
    assert S.string_backend() == "numpy"


def test_kernels_reuse_only_an_identical_previous_string():
    """Consecutive identical strings (the kernels reuse the previous row's result) give
    the results of the strings searched alone; a repeat with another interval, top
    current or a permuted cell order is handled too."""
    g, t = _shaded_strings(6, seed=4, g_min=0.05)
    g = np.repeat(g, 2, axis=0)
    t = np.repeat(t, 2, axis=0)
    g[3] = g[3][::-1]  # the same cells in another order: the same string
    st = diode_parameters_at(SDP, g, t)
    search = S.CompiledStrings(PY_KERNELS, st, True, 0.4)
    i_all, _, p_all = search.peak()
    alone = [search.peak(np.array([r])) for r in range(g.shape[0])]
    np.testing.assert_array_equal(p_all, [a[2][0] for a in alone])
    np.testing.assert_array_equal(i_all, [a[0][0] for a in alone])
    np.testing.assert_allclose(p_all[2], p_all[3], rtol=1e-12)
    # the same string twice with different intervals: each its own maximum
    rows = np.array([0, 0])
    lo, hi = np.array([0.0, 0.2 * i_all[0]]), np.array([np.inf, 0.3 * i_all[0]])
    i_w, _, p_w = search.peak(rows, lo, hi)
    assert i_w[0] == i_all[0] and lo[1] <= i_w[1] <= hi[1] and p_w[1] < p_w[0]
    top = st.photocurrent_A.max(axis=1)[rows] * np.array([1.001, 1e-3])
    e = search.edge(rows, top, 20.0)
    assert e[1] == top[1] and e[0] > 10 * top[1]


def test_segment_bound_is_above_the_curve_and_below_the_old_bound():
    """The kernel prunes a segment when its tangent bound (I times the shunt-free
    string voltage) is at or below the best power found: it must lie above the string's
    power everywhere on the segment (a 2001-point brute force by the NumPy solver),
    never above the old bound hi * sum w Vup(lo), and within 10 % of a fully lit string's peak."""
    g, t = _shaded_strings(12, seed=21, g_min=0.02)
    g[0] = 1361.0  # one fully lit string (one segment)
    g[1, :3] = 0.0  # dark cells
    st = diode_parameters_at(SDP, g, t)
    k = PY_KERNELS
    vbr, bf, m = st.breakdown_voltage_V, st.breakdown_factor, st.breakdown_exp
    checked = 0
    for r in range(g.shape[0]):
        il, lg = st.photocurrent_A[r], st.log_saturation_current[r]
        gsh, a, rs = 1.0 / st.resistance_shunt_ohm[r], st.nNsVth_V[r], st.resistance_series_ohm[r]
        i0, w = np.exp(lg), np.ones(N)
        levels = np.unique(il[il > 0.0])
        prev = 0.0
        for upper in levels:
            done = il <= prev  # exceeded: in the bypass transition, then clamped
            clamps = [k.clamp_current(il[j], lg[j], i0[j], gsh[j], a[j], rs[j], vbr, bf, m, 0.4)
                      for j in np.flatnonzero(done)]  # fmt: skip
            low = min(max([prev, *clamps]), upper)
            for lo, hi, clamped in ((prev, low, 0.0), (low, upper, -0.4 * done.sum())):
                if hi <= lo:
                    continue
                bound = k.seg_bound(il, lg, i0, a, rs, w, lo, hi, clamped)
                cur = np.linspace(lo, hi, 2001)[None, :]
                p = _numpy_power(st.map(lambda x, r=r: x[[r]]), cur)[0]
                assert bound >= p.max() * (1.0 + 1e-12) or bound >= p.max() + 1e-15
                fwd = il > lo
                vup = a[fwd] * (np.log(il[fwd] - lo + i0[fwd]) - lg[fwd]) - lo * rs[fwd]
                assert bound <= hi * (vup.sum() + clamped) * (1.0 + 1e-12)
                if r == 0:  # fully lit: a useful bound (the tangent after one step)
                    assert bound <= p.max() * 1.1
                checked += 1
            prev = upper
    assert checked > 30


def _sweeping_strings(n_steps: int, n_strings: int, seed: int):
    """Strings over consecutive steps: the sun rises and sets, shadows creep over a
    few cells of each string and some steps are dark (rows ordered step-major)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.05, np.pi - 0.05, n_steps)
    g = np.repeat((1361.0 * np.sin(t))[:, None, None], n_strings, axis=1)
    g = np.repeat(g, N, axis=2).copy()
    temp = np.repeat((-60.0 + 160.0 * np.sin(t))[:, None, None], n_strings, axis=1)
    temp = np.repeat(temp, N, axis=2).copy()
    for s in range(n_strings):
        cells = rng.choice(N, rng.integers(1, 4), replace=False)
        edge = rng.uniform(0.2, 0.8, cells.size)
        speed = rng.uniform(0.5, 3.0, cells.size)
        for j, c in enumerate(cells):  # the lit part of a cell grows over the day
            g[:, s, c] *= np.clip(edge[j] + speed[j] * (t - t.mean()), 0.0, 1.0)
        temp[:, s, cells[0]] += 10.0
    g[n_steps // 3] = 0.0  # a dark step (an eclipse by the lander's own mast, say)
    return g, temp


@pytest.mark.parametrize("kernels_kind", ["python", "numba"])
def test_starting_at_the_previous_steps_peak_finds_the_same_peaks_and_edges(kernels_kind):
    """``stride`` only moves where the Newton searches begin (the previous step's peak
    or window edge of the same string): the peaks equal those of the unstarted search
    within 1e-12 of the power (the search stops within _MPP_PTOL), never below a
    20 001-point brute force, and the window edges lie on the target voltage."""
    if kernels_kind == "numba" and not HAVE_NUMBA:
        pytest.skip("numba not installed (the fast extra)")
    kernels = PY_KERNELS if kernels_kind == "python" else S._compiled_kernels()
    if kernels is None:
        pytest.skip(f"{S.BACKEND_ENV}=numpy")
    n_steps, n_strings = (30, 3) if kernels_kind == "python" else (400, 6)
    g, t = _sweeping_strings(n_steps, n_strings, seed=5)
    st = diode_parameters_at(SDP, g.reshape(-1, N), t.reshape(-1, N))
    assert S._step_stride((n_steps, n_strings)) == n_strings
    plain = S.CompiledStrings(kernels, st, True, 0.4)
    started = S.CompiledStrings(kernels, st, True, 0.4, stride=n_strings)
    lit = np.flatnonzero(st.photocurrent_A.max(axis=1) > 0.0)
    i0, _, p0 = plain.peak(lit)
    i1, v1, p1 = started.peak(lit)
    np.testing.assert_allclose(p1, p0, rtol=1e-12)
    np.testing.assert_allclose(i1, i0, rtol=1e-6)
    np.testing.assert_allclose(i1 * v1, p1, rtol=1e-15)
    sub = lit[:: max(1, lit.size // 60)]
    rows = np.searchsorted(lit, sub)
    grid = np.linspace(0.0, 1.0, 20_001)[None, :] * st.photocurrent_A.max(axis=1)[sub, None]
    ref = _numpy_power(st.map(lambda x: x[sub]), grid).max(axis=1)
    assert np.all(p1[rows] >= ref * (1.0 - 1e-9))
    # the window edges (the converter's input limits) from the previous step's root
    top = st.photocurrent_A.max(axis=1)[lit] * 1.001 + 1e-12
    for target in (3.0, 6.5):
        e0, e1 = plain.edge(lit, top, target), started.edge(lit, top, target)
        on = (e1 > 0.0) & (e1 < top)
        assert on.sum() > lit.size // 4
        at = lit[on]
        v_at = S.string_voltage(st.map(lambda x, at=at: x[at]), e1[on][:, None])[:, 0]
        np.testing.assert_allclose(v_at, target, atol=1e-9)
        np.testing.assert_array_equal(e0 > 0.0, e1 > 0.0)
        np.testing.assert_allclose(e1, e0, rtol=1e-6, atol=1e-12)


def test_any_start_gives_the_global_peak():
    """The kernel's peak does not depend on where a segment's search starts: starts
    injected at random fractions of the largest photocurrent (including ones left of a
    segment whose maximum is its low end) give the unstarted search's powers."""
    g, t = _shaded_strings(40, seed=31, g_min=0.02)
    g = np.repeat(g, 2, axis=0)  # row 2k + 1 is searched, row 2k holds its start
    t = np.repeat(t, 2, axis=0)
    st = diode_parameters_at(SDP, g, t)
    il, lg, rsh, a, rs = S._kernel_args(st)
    odd = np.arange(1, g.shape[0], 2)
    scal = (st.breakdown_voltage_V, st.breakdown_factor, st.breakdown_exp, True, 0.4)
    lo, hi = np.zeros(odd.size), np.full(odd.size, np.inf)
    ref = np.zeros((odd.size, 3))
    none = np.full(1, np.nan)
    PY_KERNELS.mpp_rows(il, lg, rsh, a, rs, odd, *scal, S._MPP_PTOL, lo, hi, 0, none, ref)
    # and on intervals that start past the peak (a converter window's low current
    # edge): the maximum is often the interval's low end, found from starts right of it
    lo_past = 1.02 * ref[:, 0]
    past = np.zeros((odd.size, 3))
    PY_KERNELS.mpp_rows(il, lg, rsh, a, rs, odd, *scal, S._MPP_PTOL, lo_past, hi, 0, none, past)
    ref_past = past
    assert np.sum(np.abs(ref_past[:, 0] - lo_past) <= 1e-12 * lo_past) >= 10
    rng = np.random.default_rng(3)
    top = il[odd].max(axis=1)
    for low, want in ((lo, ref), (lo_past, ref_past)):
        for _ in range(3):
            found = np.full(g.shape[0], np.nan)
            found[odd - 1] = rng.uniform(np.minimum(low / top, 1.0), 1.0)
            out = np.zeros((odd.size, 3))
            PY_KERNELS.mpp_rows(
                il, lg, rsh, a, rs, odd, *scal, S._MPP_PTOL, low, hi, 1, found, out
            )
            np.testing.assert_allclose(out[:, 2], want[:, 2], rtol=1e-12)


#: A string at about 0.03 W/m2 and -35 C (two cells warmer and a little darker), where
#: the safeguarded Newton on dP/dI fell into a two-point cycle: after its 100
#: iterations it reported a current with the voltage of the other point of the cycle,
#: 24 % above the curve (found by review). The search now bisects when a step does
#: not halve the step before last, and reports the voltage at its final current.
_CYCLING_G = [0.03317584424104715] * 3 + [0.02393064713614634] + [0.03317584424104715] * 3
_CYCLING_G += [0.03251370732149587] + [0.03317584424104715] * 5
_CYCLING_T = [-35.17776847511112] * 3 + [-34.25967144081359] + [-35.17776847511112] * 3
_CYCLING_T += [-23.485271289175127] + [-35.17776847511112] * 5


@pytest.mark.parametrize("kernels_kind", ["python", "numba"])
def test_a_cycling_newton_search_still_reports_a_point_on_the_curve(kernels_kind):
    if kernels_kind == "numba" and not HAVE_NUMBA:
        pytest.skip("numba not installed (the fast extra)")
    kernels = PY_KERNELS if kernels_kind == "python" else S._compiled_kernels()
    if kernels is None:
        pytest.skip(f"{S.BACKEND_ENV}=numpy")
    g, t = np.array([_CYCLING_G]), np.array([_CYCLING_T])
    st = diode_parameters_at(SDP, g, t)
    i_p, v_p, p_p = S._mpp_kernel_rows(kernels, st, True, 0.4)
    np.testing.assert_allclose(i_p * v_p, p_p, rtol=1e-15)
    # on the curve: an independent (vectorised) solve at the reported current
    np.testing.assert_allclose(p_p, _numpy_power(st, i_p[:, None])[:, 0], rtol=1e-9)
    grid = np.linspace(0.0, 1.0, 200_001)[None, :] * st.photocurrent_A.max()
    ref = _numpy_power(st, grid).max()
    assert ref * (1.0 - 1e-9) <= p_p[0] <= ref * (1.0 + 1e-6)
    # and the same point when the previous step (1 % brighter) starts the search
    two = diode_parameters_at(SDP, np.vstack([1.01 * g, g]), np.vstack([t, t]))
    _, _, p_two = S.CompiledStrings(kernels, two, True, 0.4, stride=1).peak()
    np.testing.assert_allclose(p_two[1], p_p[0], rtol=1e-12)


def test_low_light_peaks_do_not_depend_on_the_previous_step():
    """From sunrise (1e-7 rad of sun, 1e-4 W/m2) to 27 W/m2 at -150 to 40 C, where the
    shunt current is comparable to the photocurrent and a bypass-transition segment can
    hold two local maxima: the started search (which falls back to the default start
    there) gives the unstarted search's powers within 1e-12."""
    if not HAVE_NUMBA or S._compiled_kernels() is None:
        pytest.skip("the compiled kernels (numba) make 72 000 low-light strings cheap")
    kernels = S._compiled_kernels()
    rng = np.random.default_rng(12)
    for temp0 in (-150.0, -60.0, 40.0):
        sun = np.geomspace(1e-7, 0.02, 2000)
        g = np.repeat(np.repeat((1361.0 * np.sin(sun))[:, None, None], 6, 1), N, 2).copy()
        t = np.full_like(g, temp0) + 160.0 * np.sin(sun)[:, None, None]
        for s in range(6):
            cells = rng.choice(N, rng.integers(1, 5), replace=False)
            g[:, s, cells] *= rng.uniform(0.1, 0.9, cells.size)
            t[:, s, cells[0]] += 10.0
        st = diode_parameters_at(SDP, g.reshape(-1, N), t.reshape(-1, N))
        p0 = S.CompiledStrings(kernels, st, True, 0.4).peak()[2]
        p1 = S.CompiledStrings(kernels, st, True, 0.4, stride=6).peak()[2]
        np.testing.assert_allclose(p1, p0, rtol=1e-12, atol=1e-300)


def test_string_mpp_and_the_converter_start_each_string_at_its_previous_step(monkeypatch):
    """The callers pass the strings per step (time first), and the starts cut the work:
    fewer string-voltage evaluations for the same peaks (the kernels' code run by
    Python, counted)."""
    from lusee_sim.converter import track_string_in_window

    seen = []
    real = S.CompiledStrings.__init__

    def spy(self, kernels, state, bypass, vf, stride=0):
        seen.append(stride)
        real(self, kernels, state, bypass, vf, stride)

    monkeypatch.setattr(S.CompiledStrings, "__init__", spy)
    monkeypatch.setattr(S, "_compiled_kernels", lambda: PY_KERNELS)
    g, t = _sweeping_strings(12, 3, seed=8)
    S.string_mpp(SDP, g, t)
    track_string_in_window(SDP, g, t)
    assert seen and set(seen) == {3}
    S.string_mpp(SDP, g[:, 0], t[:, 0])  # one string over time: every row is the next step
    assert seen[-1] == 1
    monkeypatch.undo()
    # the work: string_g evaluations counted on the kernels' Python code
    import sys

    g, t = _sweeping_strings(120, 3, seed=8)  # 1.5 deg of sun a step
    st = diode_parameters_at(SDP, g.reshape(-1, N), t.reshape(-1, N))
    lit = np.flatnonzero(st.photocurrent_A.max(axis=1) > 0.0)
    calls = {}
    for stride in (0, 3):
        n = [0]

        def count(frame, event, arg, n=n):
            if event == "call" and frame.f_code.co_name == "string_g":
                n[0] += 1

        sys.setprofile(count)
        try:
            p = S.CompiledStrings(PY_KERNELS, st, True, 0.4, stride=stride).peak(lit)[2]
        finally:
            sys.setprofile(None)
        calls[stride] = (n[0], p)
    np.testing.assert_allclose(calls[3][1], calls[0][1], rtol=1e-12)
    assert calls[3][0] < 0.8 * calls[0][0], calls
