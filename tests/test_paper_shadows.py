"""The paper's qualitative shadow findings, on the crossed plates and the full instrument.

Saliwanchik et al. (sec. "Top Panel Layout"): morning shadows fall to the west,
evening shadows to the east, the midday shadow is short and to the south; the
two-stripe layout loses less to shadow than the border layout; the empty
annular margin around the turntable reduces the shadow loss.
"""

from __future__ import annotations

import numpy as np
import pytest

from lusee_geom import frames, sun
from lusee_geom.assembly import load_assembly
from lusee_geom.layout import Layout
from lusee_geom.layout_generators import border_top_layout, stripes_top_layout
from lusee_geom.shading import ShadowScene, compute_shading


@pytest.fixture(scope="module")
def day():
    """The first lunar day of 2026 at the site, hourly, sun above the horizon."""
    times = sun.time_grid("2026-01-10T21:00", "2026-01-25T17:00", "1h")
    pos = sun.sun_position(times)
    keep = pos.alt_deg > 0.5
    return pos.alt_deg[keep], pos.az_deg[keep], frames.body_from_enu(pos.enu[keep])


def probe_grid(step_m: float = 0.02) -> Layout:
    """Small cells tiling the whole top face: a map of where shadow falls."""
    c = np.arange(-0.5 + step_m / 2, 0.5, step_m)
    gx, gy = np.meshgrid(c, c)
    n = gx.size
    return Layout(
        cell_id=[f"g{i}" for i in range(n)],
        string_id=["g"] * n,
        panel=["top"] * n,
        center_m=np.stack([gx.ravel(), gy.ravel(), np.zeros(n)], axis=1),
        u=np.tile([1.0, 0, 0], (n, 1)),
        v=np.tile([0, 1.0, 0], (n, 1)),
        width_m=np.full(n, step_m),
        height_m=np.full(n, step_m),
    )


def shadow_loss(assembly_name: str, layout: Layout, s_body) -> float:
    """Fraction of the top layout's direct-sun energy lost to shadow over the day."""
    scene = ShadowScene.from_assembly(load_assembly(assembly_name), layout)
    res = compute_shading(scene, s_body)
    full = res.cos_incidence * layout.area_m2
    return float(((1 - res.lit_fraction) * full).sum() / full.sum())


@pytest.mark.parametrize("assembly", ["builtin:crossed_plates", "builtin:lusee_night"])
def test_morning_west_evening_east_midday_short_and_south(day, assembly):
    alt, az, s = day
    probe = probe_grid()
    scene = ShadowScene.from_assembly(load_assembly(assembly), probe)
    x, y = probe.center_m[:, 0], probe.center_m[:, 1]
    outside = np.hypot(x, y) > 0.21  # beyond every footprint (deployers end at 0.2 m)
    morning = np.flatnonzero((az > 45) & (az < 135) & (alt < 20))
    evening = np.flatnonzero((az > 225) & (az < 315) & (alt < 20))
    noon = np.array([int(np.argmax(alt))])
    shade = {}
    for name, idx in (("morning", morning), ("evening", evening), ("noon", noon)):
        lit = compute_shading(scene, s[idx]).lit_fraction
        shade[name] = ((1 - lit) * probe.area_m2).sum(axis=0) * outside
    west, east = x < 0, x > 0
    assert shade["morning"][west].sum() > 10 * shade["morning"][east].sum()
    assert shade["evening"][east].sum() > 10 * shade["evening"][west].sum()
    if assembly == "builtin:crossed_plates":
        # noon: shadow only south of the plates' ends, and short
        shaded = shade["noon"] > 1e-9
        north, south = shade["noon"][y > 0].sum(), shade["noon"][y < 0].sum()
        assert south > 0 and north < 0.02 * south
        assert np.hypot(x[shaded], y[shaded]).max() < 0.2 + 0.104 / np.tan(np.radians(60))
    else:
        # the full instrument: the noon shadow is displaced south of what casts it
        # (monopoles, deployers): more shaded area south of the x axis than north
        assert shade["noon"][y < 0].sum() > shade["noon"][y > 0].sum()
        assert shade["noon"].sum() < 0.02  # m2: short shadows


@pytest.mark.parametrize("assembly", ["builtin:crossed_plates", "builtin:lusee_night"])
def test_stripes_lose_less_than_border(day, assembly):
    _, _, s = day
    border = shadow_loss(assembly, border_top_layout(), s)
    stripes = shadow_loss(assembly, stripes_top_layout(), s)
    assert border > 0.005 and 0 <= stripes < border  # the paper: "little or no shadowing"


def test_annular_margin_reduces_shadow_loss(day):
    _, _, s = day
    border = border_top_layout()
    k = 0.72  # the same pattern pushed in toward the turntable, no margin
    inner = Layout(
        cell_id=border.cell_id,
        string_id=border.string_id,
        panel=border.panel,
        center_m=border.center_m * [k, k, 1.0],
        u=border.u,
        v=border.v,
        width_m=border.width_m * k,
        height_m=border.height_m * k,
    )
    assert np.hypot(*inner.corners_m[..., :2].transpose(2, 0, 1)).min() < 0.25
    for assembly in ("builtin:crossed_plates", "builtin:lusee_night"):
        assert shadow_loss(assembly, border, s) < shadow_loss(assembly, inner, s)
