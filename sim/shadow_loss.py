"""Sunlight lost to shadow: the one definition of each shadow-loss metric.

* :func:`sunlight_lost_per_cell`: incident and lost optical energy per cell
  [Wh] (``sum_t (1 - lit) x E0 x A x dt``), and their ratio.
* :func:`sunlight_lost_fraction`: the same summed per panel (or string, or in
  total): the fraction of the unshaded direct sunlight that shadows block
  (``sum (1 - lit) cos_i A d / r^2 / sum cos_i A d / r^2``, ``d`` the disk
  fraction, ``r`` the sun distance [au]). This is sunlight blocked, not the
  electrical loss (a partly shaded cell in a series string costs more).
* :func:`electrical_loss_fraction`: the electrical energy shadows cost against
  the same cells fully lit (``1 - E / E_unshaded``): with a bypass diode per
  cell a partly shaded cell costs its whole share of the string, so this is
  the number that decides a layout.
* :func:`shading_hours_per_cell`: hours each cell faces the sun and is shaded.
* :func:`sunlight_lost_shares`: the sunlight each occluder blocks on each cell,
  alone and as its share of the combined shadow (:data:`OVERLAP_RULE`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from lusee_geom.errors import InputError

if TYPE_CHECKING:
    from lusee_sim.power import PowerResult

    from lusee_geom.layout import Layout
    from lusee_geom.tables import ShadingTable

__all__ = [
    "OVERLAP_RULE",
    "electrical_loss_fraction",
    "shading_hours_per_cell",
    "shadow_losses",
    "step_h_of",
    "sunlight_lost_fraction",
    "sunlight_lost_per_cell",
    "sunlight_lost_shares",
]

#: How :func:`sunlight_lost_shares` shares sunlight that several occluders block at once.
OVERLAP_RULE = (
    "where shadows overlap, the sunlight blocked on a cell at a step is shared among the "
    "occluders in proportion to what each blocks there alone; where they do not overlap, "
    "each occluder's share is what it blocks alone"
)


def step_h_of(index: NDArray[Any], index_name: str, step_h: float | None = None) -> float:
    """Hours per step: ``step_h`` if given (checked), else the median step of a
    time index, 1 h per step for a step index."""
    if step_h is not None:
        s = float(step_h)
        if not (np.isfinite(s) and s > 0):
            raise InputError(f"expected a positive step, got {step_h!r}", field="step_h")
        return s
    if index_name != "time_utc" or len(index) < 2:
        return 1.0
    dt = np.diff(np.asarray(index).astype("datetime64[ns]").astype(np.int64))
    return float(np.median(dt)) / 3.6e12


def _cell_frame(layout: Layout) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "cell_id": np.asarray(layout.cell_id),
            "panel": np.asarray(layout.panel),
            "string_id": np.asarray(layout.string_id),
        }
    )


def shading_hours_per_cell(
    table: ShadingTable,
    layout: Layout,
    *,
    step_h: float | None = None,
    lit_tol: float = 0.0,
) -> pd.DataFrame:
    """Hours each cell faces the sun and hours it is (partly) shaded.

    A step counts as *sun-facing* for a cell when part of the solar disk is
    above the horizon (``disk_fraction > 0``) and the sun is in front of the
    cell (``cos_incidence > 0``); as *shaded* when it is sun-facing and
    ``lit_fraction < 1 - lit_tol``. Each step counts ``step_h`` hours.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
        Matched to the layout by cell id.
    layout : lusee_geom.layout.Layout
    step_h : float, optional [h]
        Hours per step; default the median step of a time-indexed table (1 h
        per step for a step-indexed one).
    lit_tol : float [-]
        Lit fractions within this of 1 count as fully lit (default 0: any
        shadow counts).

    Returns
    -------
    pandas.DataFrame
        One row per cell in layout order: ``cell_id``, ``panel``,
        ``string_id``, ``sun_facing_h`` [h], ``shaded_h`` [h],
        ``shaded_fraction`` (``shaded_h / sun_facing_h``, 0 when never
        facing the sun) [-], ``mean_lit_facing`` (mean lit fraction over the
        sun-facing steps, 1 when none) [-].

    Raises
    ------
    InputError
        Cells of the table and layout do not match; a bad ``step_h``.
    """
    t = table.reordered_to(layout)
    dt = step_h_of(t.index, t.index_name, step_h)
    facing = (t.disk_fraction[:, None] > 0.0) & (t.cos_incidence > 0.0)
    shaded = facing & (t.lit_fraction < 1.0 - float(lit_tol))
    n_facing = facing.sum(axis=0)
    out = _cell_frame(layout)
    out["sun_facing_h"] = n_facing * dt
    out["shaded_h"] = shaded.sum(axis=0) * dt
    with np.errstate(divide="ignore", invalid="ignore"):
        out["shaded_fraction"] = np.where(n_facing > 0, shaded.sum(axis=0) / n_facing, 0.0)
        lit_sum = np.where(facing, t.lit_fraction, 0.0).sum(axis=0)
        out["mean_lit_facing"] = np.where(n_facing > 0, lit_sum / n_facing, 1.0)
    return out


def _beam_from_power(t: ShadingTable, layout: Layout, power: PowerResult) -> NDArray[np.float64]:
    """Per-step normal-incidence irradiance [W m-2] the power run used
    (:attr:`lusee_sim.power.PowerResult.beam_W_m2`)."""
    if power.index_name != t.index_name or not np.array_equal(power.index, t.index):
        raise InputError("the power run's time steps differ from the shading table's",
                         field="power")  # fmt: skip
    missing = sorted(set(layout.cell_id.tolist()) - set(np.asarray(power.cell_id).tolist()))
    if missing:
        raise InputError(f"the power run has no cell {missing[0]!r} of the layout",
                         field="power")  # fmt: skip
    return np.asarray(power.beam_W_m2, dtype=float)


def sunlight_lost_per_cell(
    table: ShadingTable,
    layout: Layout,
    *,
    power: PowerResult | None = None,
    step_h: float | None = None,
) -> pd.DataFrame:
    """Sunlight lost to shadow on each cell over the table [Wh].

    ``lost_Wh = sum_t (1 - lit) x E0 x A x dt``, with ``E0`` the unshaded
    plane-of-array irradiance on the cell
    (:func:`lusee_sim.irradiance.plane_of_array_irradiance` with ``lit = 1``:
    ``S (1 au / r)^2 x disk_fraction x max(cos i, 0)``), ``A`` the cell area
    and ``dt`` the step. This is incident optical energy, not electrical
    energy (multiply by about 0.27 for the electrical loss of an unshaded
    string; mismatch in series strings can lose more).

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
    layout : lusee_geom.layout.Layout
    power : lusee_sim.power.PowerResult, optional
        A power run on this table and layout: its irradiance (after shading)
        gives the per-step beam it used (e.g. a fixed ``irradiance_W_m2`` for
        a sun-CSV run) and its step; by default the beam comes from the table.
    step_h : float, optional [h]
        Hours per step (default: the power run's, else the table's median
        step, 1 h per step for a step-indexed table).

    Returns
    -------
    pandas.DataFrame
        One row per cell in layout order: ``cell_id``, ``panel``,
        ``string_id``, ``area_m2`` [m2], ``incident_Wh`` (unshaded, [Wh]),
        ``lost_Wh`` [Wh], ``lost_fraction`` (``lost / incident``, 0 when
        nothing is incident) [-].

    Raises
    ------
    InputError
        Cells or steps of the table, layout and power run do not match.
    """
    from lusee_sim.irradiance import plane_of_array_irradiance

    t = table.reordered_to(layout)
    if power is not None:
        beam = _beam_from_power(t, layout, power)
        e0 = beam[:, None] * np.clip(t.cos_incidence, 0.0, 1.0)
        dt = float(power.step_h) if step_h is None else step_h_of(t.index, t.index_name, step_h)
    else:
        e0 = plane_of_array_irradiance(1.0, t.cos_incidence, t.disk_fraction, t.distance_au)
        dt = step_h_of(t.index, t.index_name, step_h)
    area = np.asarray(layout.area_m2, dtype=float)
    incident = (e0 * area[None, :]).sum(axis=0) * dt
    lost = ((1.0 - t.lit_fraction) * e0 * area[None, :]).sum(axis=0) * dt
    out = _cell_frame(layout)
    out["area_m2"] = area
    out["incident_Wh"] = incident
    out["lost_Wh"] = lost
    with np.errstate(divide="ignore", invalid="ignore"):
        out["lost_fraction"] = np.where(incident > 0, lost / np.where(incident > 0, incident,
                                                                     1.0), 0.0)  # fmt: skip
    return out


def sunlight_lost_fraction(table, layout, by: str = "panel") -> dict[str, float]:
    """Fraction of the direct sunlight on each group of cells that shadows block.

    Parameters
    ----------
    table : lusee_geom.tables.ShadingTable
    layout : lusee_geom.layout.Layout
    by : {"panel", "string", "all"}
        Group cells by panel, by string, or all together (key ``"all"``).

    Returns
    -------
    dict
        Group -> ``sum lost_Wh / sum incident_Wh`` over its cells
        (:func:`sunlight_lost_per_cell`) [-]; 0 for a group that receives no sun.
    """
    if by not in ("panel", "string", "all"):
        raise InputError(f"expected panel, string or all, got {by!r}", field="by")
    cells = sunlight_lost_per_cell(table, layout)
    key = {"panel": cells["panel"], "string": cells["string_id"], "all": "all"}[by]
    sums = cells.assign(group=key).groupby("group", sort=False)[["incident_Wh", "lost_Wh"]].sum()
    return {
        str(g): float(r.lost_Wh / r.incident_Wh) if r.incident_Wh > 0 else 0.0
        for g, r in sums.iterrows()
    }


def electrical_loss_fraction(power, unshaded, by: str = "panel") -> dict[str, float]:
    """Fraction of the electrical energy shadows cost: ``1 - E / E_unshaded`` per group.

    With one bypass diode per cell a partly shaded cell costs its whole share of
    the string, so this is larger than the sunlight blocked
    (:func:`sunlight_lost_fraction`).

    Parameters
    ----------
    power, unshaded : lusee_sim.power.PowerResult
        The PV power with the shading, and of the same cells fully lit
        (``lusee.chain.ModelChain.unshaded``), on the same steps.
    by : {"panel", "string", "all"}

    Returns
    -------
    dict
        Group -> loss [-] (0 for a group with no unshaded energy).
    """
    if by not in ("panel", "string", "all"):
        raise InputError(f"expected panel, string or all, got {by!r}", field="by")
    if not np.array_equal(power.index, unshaded.index):
        raise InputError("the two power runs have different steps", field="unshaded")
    e = power.power_W.sum(axis=0) * power.step_h  # (n_strings,)
    e0 = unshaded.power_W.sum(axis=0) * unshaded.step_h
    if by == "string":
        keys = np.asarray(power.string_id).astype(str)
    elif by == "panel":
        keys = np.asarray(power.string_panel).astype(str)
    else:
        keys = np.full(e.shape, "all")
    out = {}
    for k in dict.fromkeys(keys.tolist()):
        sel = keys == k
        ref = float(e0[sel].sum())
        out[k] = float(1.0 - e[sel].sum() / ref) if ref > 0 else 0.0
    return out


def shadow_losses(table, layout, power, unshaded) -> dict[str, dict[str, float]]:
    """Both shadow-loss metrics per panel, per string and in total.

    Returns
    -------
    dict
        ``electrical_loss`` and ``sunlight_blocked``, each ``{"panel": {...},
        "string": {...}, "all": float}`` [-].
    """
    return {
        "electrical_loss": {
            "panel": electrical_loss_fraction(power, unshaded, "panel"),
            "string": electrical_loss_fraction(power, unshaded, "string"),
            "all": electrical_loss_fraction(power, unshaded, "all")["all"],
        },
        "sunlight_blocked": {
            "panel": sunlight_lost_fraction(table, layout, "panel"),
            "string": sunlight_lost_fraction(table, layout, "string"),
            "all": sunlight_lost_fraction(table, layout, "all")["all"],
        },
    }


def sunlight_lost_shares(
    alone: dict[str, ShadingTable], combined: ShadingTable, layout: Layout
) -> pd.DataFrame:
    """The sunlight each occluder blocks on each cell, alone and as its share of the whole.

    With ``a_k = 1 - lit_k`` the fraction of a cell that occluder ``k`` shades alone at a
    step and ``u = 1 - lit`` the fraction all of them shade together, occluder ``k``'s share
    is ``a_k u / sum_j a_j`` (:data:`OVERLAP_RULE`): the shares add up to ``u`` exactly;
    where no two shadows overlap (``sum_j a_j = u``) each share is ``a_k``. Energies are
    weighted by the unshaded direct sunlight on the cell (:func:`sunlight_lost_per_cell`).

    Parameters
    ----------
    alone : dict of str to lusee_geom.tables.ShadingTable
        Occluder (a part or a family of parts) -> the table with only it present.
    combined : lusee_geom.tables.ShadingTable
        The table with all of them present (same steps and cells).
    layout : lusee_geom.layout.Layout

    Returns
    -------
    pandas.DataFrame
        One row per cell and occluder, cells in layout order: ``cell_id``, ``panel``,
        ``string_id``, ``occluder``, ``incident_Wh`` (unshaded, [Wh]), ``alone_Wh``
        (blocked with only it present [Wh]), ``share_Wh`` (its share of the combined
        loss [Wh]), ``combined_Wh`` (blocked with all present [Wh]).

    Raises
    ------
    InputError
        No occluders, or tables whose steps or cells differ.
    """
    from lusee_sim.irradiance import plane_of_array_irradiance

    if not alone:
        raise InputError("expected at least one occluder", field="alone")
    t = combined.reordered_to(layout)
    tables = {}
    for name, table in alone.items():
        a = table.reordered_to(layout)
        if a.lit_fraction.shape != t.lit_fraction.shape or not np.array_equal(a.index, t.index):
            raise InputError(f"the table of {name!r} has other steps or cells than the "
                             "combined table", field="alone")  # fmt: skip
        tables[name] = a
    dt = step_h_of(t.index, t.index_name)
    e0 = plane_of_array_irradiance(1.0, t.cos_incidence, t.disk_fraction, t.distance_au)
    w = e0 * np.asarray(layout.area_m2, dtype=float)[None, :] * dt  # (n_t, n_c) [Wh]
    u = 1.0 - t.lit_fraction
    a = {k: 1.0 - v.lit_fraction for k, v in tables.items()}
    total = np.sum(list(a.values()), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(total > 0, u / np.where(total > 0, total, 1.0), 0.0)
    frames = []
    for name, ak in a.items():
        f = _cell_frame(layout)
        f["occluder"] = name
        f["incident_Wh"] = w.sum(axis=0)
        f["alone_Wh"] = (ak * w).sum(axis=0)
        f["share_Wh"] = (ak * scale * w).sum(axis=0)
        f["combined_Wh"] = (u * w).sum(axis=0)
        frames.append(f)
    return pd.concat(frames, ignore_index=True)
