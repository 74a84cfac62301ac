"""``lusee_viz.playback``: rerun recordings of the instrument, read back headless."""

from __future__ import annotations

import shutil
import subprocess
from collections import defaultdict

import numpy as np
import pandas as pd
import pytest

rr = pytest.importorskip("rerun")
from lusee_viz import playback  # noqa: E402
from lusee_viz.playback import (  # noqa: E402
    default_sunrise,
    lit_colors,
    record_playback,
    shadow_outlines,
)
from rerun.chunk import RrdReader  # noqa: E402

from lusee.chain import ModelChain, lunar_day_window  # noqa: E402
from lusee.scenario import load_scenario  # noqa: E402
from lusee_geom.errors import InputError  # noqa: E402
from lusee_geom.frames import vector_from_az_el  # noqa: E402
from lusee_geom.times import iso_utc_seconds  # noqa: E402

# the first sunrise of 2026 at the site is at 2026-01-10T20:51:51 UTC
WINDOW = {"time.start": "2026-01-10T19:00", "time.stop": "2026-01-11T03:00", "time.step": "1h"}
RERUN = shutil.which("rerun")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(None).with_overrides(WINDOW)


@pytest.fixture(scope="module")
def exact(scenario):
    table = ModelChain(scenario).shading
    return scenario.assembly(), scenario.layout(), table


@pytest.fixture(scope="module")
def rays(scenario):
    sc = scenario.with_overrides({"shading.method": "rays", "shading.resolution_mm": 8.0})
    return ModelChain(sc).shading


def conops_frame(table) -> pd.DataFrame:
    n = table.n_steps
    return pd.DataFrame(
        {
            "time_utc": table.index,
            "mode": ["science"] * 2 + ["maintenance"] * (n - 4) + ["transmission"] * 2,
            "load_W": np.full(n, 40.0),
            "pv_power_W": np.linspace(0.0, 120.0, n),
            "soc": np.linspace(0.6, 0.7, n),
            "bus_voltage_V": np.full(n, 30.0),
            "stored_GB": np.linspace(1.0, 1.1, n),
            "enclosure_temperature_C": np.linspace(5.0, 20.0, n),
            "in_pass": np.arange(n) % 3 == 0,
        }
    )


def chunks(path):
    """entity path -> list of (is_static, timeline names, record batch)."""
    out = defaultdict(list)
    for c in RrdReader(path).stream():
        out[c.entity_path].append((c.is_static, set(c.timeline_names), c.to_record_batch()))
    return out


def temporal(found, entity):
    rows = [b for static, _, b in found[entity] if not static]
    assert rows, f"no temporal data on {entity}"
    return rows


def column(batches, name):
    values = []
    for b in batches:
        if name in b.schema.names:
            values += b.column(b.schema.get_field_index(name)).to_pylist()
    return values


def verify(path):
    assert RERUN is not None, "the rerun CLI should be on PATH (rerun-sdk)"
    done = subprocess.run(
        [RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr


def test_recording_verifies_with_geometry_series_and_timelines(tmp_path, exact):
    assembly, layout, table = exact
    out = tmp_path / "run.rrd"
    got = record_playback(
        out, assembly=assembly, layout=layout, table=table, series=conops_frame(table)
    )
    assert got == out and out.is_file()
    assert not [p for p in tmp_path.iterdir() if p != out], "temporary files left behind"
    verify(out)
    reader = RrdReader(out)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    views = set()
    for c in reader.stream(store=reader.blueprints()[0]):
        b = c.to_record_batch()
        if "ViewBlueprint:class_identifier" in b.schema.names:
            views.update(v[0] for v in b.column("ViewBlueprint:class_identifier").to_pylist())
    assert views == {"3D", "2D", "TimeSeries", "StateTimeline"}
    found = chunks(out)

    # static geometry, logged once, never on a timeline
    for part in assembly.parts:
        base = "world/lander/turntable/parts" if part.on_turntable else "world/lander/parts"
        entity = f"/{base}/{part.name}"
        assert [s for s, _, _ in found[entity]] == [True], entity
    assert [s for s, _, _ in found["/world/lander/turntable"]] == [True]
    cells = found["/world/lander/cells"]
    static = [b for s, _, b in cells if s]
    assert len(static) == 1
    assert "Mesh3D:vertex_positions" in static[0].schema.names
    assert "Mesh3D:vertex_colors" not in static[0].schema.names

    # per step: cell colours on both timelines, changing over the window
    rows = temporal(found, "/world/lander/cells")
    assert all(tl == {"time", "hours_from_sunrise"} for s, tl, _ in cells if not s)
    colors = column(rows, "Mesh3D:vertex_colors")
    assert len(colors) == table.n_steps
    assert all(len(c) == 4 * layout.n_cells for c in colors)
    assert len({tuple(c) for c in colors}) > 2
    night = int(np.flatnonzero(table.disk_fraction == 0)[0])
    assert set(colors[night]) == {playback._NIGHT_RGBA}

    for entity in ("/world/lander/sun", "/world/lander/light", "/world/lander/shadows"):
        assert len(column(temporal(found, entity), "rerun.controls.RowId")) == table.n_steps
    strips = column(temporal(found, "/world/lander/shadows"), "LineStrips3D:strips")
    assert not strips[night] and any(strips)

    # series: every numeric column, the mode as state changes
    for entity in (
        "/series/power/load_W",
        "/series/power/pv_power_W",
        "/series/soc/soc",
        "/series/voltage/bus_voltage_V",
        "/series/data/stored_GB",
        "/series/temperature/enclosure_temperature_C",
        "/series/flags/in_pass",
        "/shading/lit_fraction/top",
        "/shading/disk_fraction",
    ):
        assert len(column(temporal(found, entity), "Scalars:scalars")) == table.n_steps, entity
    states = column(temporal(found, "/series/state/mode"), "StateChange:state")
    assert states == [["science"], ["maintenance"], ["transmission"]]


def test_hours_from_sunrise_starts_at_first_light_step_or_given_sunrise(tmp_path, exact):
    assembly, layout, table = exact
    rise = default_sunrise(table)
    assert rise == np.datetime64("2026-01-10T21:00")
    given = ("2026-01-10T20:51:51Z", np.datetime64("2026-01-10T20:51:51"))
    for sunrise, zero in ((None, rise), given):
        out = tmp_path / "h.rrd"
        record_playback(out, assembly=assembly, layout=layout, table=table, sunrise_utc=sunrise)
        rows = temporal(chunks(out), "/shading/disk_fraction")
        hours = pd.to_timedelta(column(rows, "hours_from_sunrise")).to_numpy()
        times = pd.to_datetime(column(rows, "time")).to_numpy()
        np.testing.assert_array_equal(times, table.index)
        np.testing.assert_array_equal(hours, table.index - zero)


def test_masks_as_subsampled_points(tmp_path, exact, rays):
    assembly, layout, _ = exact
    out = tmp_path / "rays.rrd"
    record_playback(
        out, assembly=assembly, layout=layout, table=rays, outlines=False, max_mask_points=500
    )
    verify(out)
    found = chunks(out)
    static = [b for s, _, b in found["/world/lander/masks"] if s]
    (positions,) = column(static, "Points3D:positions")
    assert 104 <= len(positions) <= 500 + 104
    classes = column(temporal(found, "/world/lander/masks"), "Points3D:class_ids")
    assert len(classes) == rays.n_steps
    assert all(len(c) == len(positions) for c in classes)
    seen = {k for c in classes for k in c}
    assert seen == {0, 1, 2}  # no sun, lit and shaded samples
    assert "/world/lander/shadows" not in found


def test_shadow_outlines_lie_on_the_cell_planes(exact):
    assembly, layout, table = exact
    from lusee_geom.frames import vector_from_az_el

    sun = vector_from_az_el(table.sun_az_deg, table.sun_el_deg)
    up = table.disk_fraction > 0
    strips, counts = shadow_outlines(assembly, layout, sun, active=up)
    assert len(strips) == counts.sum() and np.all(counts[~up] == 0)
    top = layout.panel == "top"
    partly = (table.lit_fraction[:, top] < 1) & (table.cos_incidence[:, top] > 0)
    assert np.all(counts[partly.any(axis=1) & up] > 0)
    z_top = layout.center_m[top, 2].max()
    for ring in strips:
        assert np.allclose(ring[0], ring[-1])  # closed
        on_top = np.allclose(ring[:, 2], z_top + playback.OUTLINE_LIFT_M, atol=1e-6)
        on_side = np.allclose(np.abs(ring[:, 0]), np.abs(ring[0, 0]), atol=1e-6)
        assert on_top or on_side


def test_step_indexed_table_uses_a_step_timeline(tmp_path):
    sun = tmp_path / "sun.csv"
    sun.write_text("az_deg,el_deg\n90,5\n180,30\n270,10\n")
    sc = load_scenario(None).with_overrides({"shading.sun_csv": str(sun)})
    table = ModelChain(sc).shading
    out = tmp_path / "s.rrd"
    series = pd.DataFrame({"mode": ["a", None, "b"], "x_W": [1.0, 2.0, 3.0]})
    record_playback(out, assembly=sc.assembly(), layout=sc.layout(), table=table, series=series)
    verify(out)
    found = chunks(out)
    assert all(tl == {"step"} for s, tl, _ in found["/world/lander/cells"] if not s)
    assert column(temporal(found, "/series/state/mode"), "StateChange:state") == [["a"], [], ["b"]]


def test_run_playback_on_a_short_window_adds_pv_power(tmp_path, scenario, exact, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "job.rrd"
    conops = conops_frame(exact[2])
    result = ModelChain(scenario).playback(out, series=conops, spawn=True)
    assert result["path"] == out and result["n_steps"] == 9 and not result["spawned"]
    verify(out)
    found = chunks(out)
    assert "/series/power/power_total_W" in found
    for panel in ("top", "east", "west"):
        assert f"/series/power_parts/power_{panel}_W" in found
    assert "/series/soc/soc" in found and "/series/state/mode" in found


def test_lunar_day_window_brackets_the_first_day():
    sc = load_scenario(None)
    events = ModelChain(sc).sun_events()
    rise = events[events.event == "sunrise"].time_utc.iloc[0]
    sunset = events[events.event == "sunset"].time_utc.iloc[0]
    w = lunar_day_window(sc, margin_h=1.0)
    start, stop = pd.Timestamp(w["time.start"]), pd.Timestamp(w["time.stop"])
    assert abs(start - (rise - pd.Timedelta("1h"))) < pd.Timedelta("1s")
    assert abs(stop - (sunset + pd.Timedelta("1h"))) < pd.Timedelta("1s")
    day = sc.with_overrides(w)
    assert day["time.start"] == w["time.start"]


def test_spawn_starts_a_viewer_only_with_a_display(tmp_path, exact, monkeypatch):
    assembly, layout, table = exact
    calls = []
    monkeypatch.setattr(playback.subprocess, "Popen", lambda *a, **k: calls.append(a))
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "v.rrd"
    kw = dict(assembly=assembly, layout=layout, table=table, outlines=False)
    record_playback(out, spawn=True, **kw)
    assert out.is_file() and calls == []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(playback.shutil, "which", lambda name: "/opt/fake/rerun")
    record_playback(out, spawn=True, **kw)
    assert calls == [(["/opt/fake/rerun", str(out)],)]


def test_bad_out_path_and_inputs(tmp_path, exact):
    assembly, layout, table = exact
    kw = dict(assembly=assembly, layout=layout, table=table)
    with pytest.raises(InputError, match=r"\.rrd") as err:
        record_playback(tmp_path / "run.txt", **kw)
    assert err.value.source == "--out"
    folder = tmp_path / "d.rrd"
    folder.mkdir()
    with pytest.raises(InputError, match="directory"):
        record_playback(folder, **kw)
    with pytest.raises(InputError, match="rows") as err:
        record_playback(tmp_path / "a.rrd", series=pd.DataFrame({"soc": [0.5, 0.6]}), **kw)
    assert err.value.source == "series"
    with pytest.raises(InputError) as err:
        record_playback(tmp_path / "a.rrd", turntable_deg=30.0, **kw)
    assert err.value.field == "turntable_deg"
    with pytest.raises(InputError) as err:
        record_playback(tmp_path / "a.rrd", sunrise_utc="not a time", **kw)
    assert err.value.field == "sunrise_utc"
    assert list(tmp_path.iterdir()) == [folder]


def test_a_failed_recording_keeps_the_previous_file(tmp_path, exact, monkeypatch):
    assembly, layout, table = exact
    out = tmp_path / "keep.rrd"
    record_playback(out, assembly=assembly, layout=layout, table=table, outlines=False)
    before = out.read_bytes()

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(playback, "_log_table_series", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        record_playback(out, assembly=assembly, layout=layout, table=table, outlines=False)
    assert out.read_bytes() == before
    assert list(tmp_path.iterdir()) == [out]


def test_lit_colors_map_shade_light_and_night():
    lit = np.array([[0.0, 1.0, 0.5, 1.0]])
    cos = np.array([[0.5, 0.5, 0.5, 0.0]])
    c = lit_colors(lit, cos, np.array([1.0]))
    assert c.dtype == np.uint32 and len(set(c[0, :3].tolist())) == 3
    assert c[0, 3] == playback._NIGHT_RGBA
    assert np.all(lit_colors(lit, cos, np.array([0.0])) == playback._NIGHT_RGBA)


def test_series_groups_by_name_and_dtype():
    groups = {
        "mode": "state",
        "load_W": "power",
        "pv_power_W": "power",
        "power_total_W": "power",
        "power_top_W": "power_parts",
        "soc": "soc",
        "bus_voltage_V": "voltage",
        "stored_GB": "data",
        "enclosure_temperature_C": "temperature",
        "unserved_Wh": "energy",
        "tx_fraction": "other",
    }
    assert {c: playback.series_group(c) for c in groups} == groups
    assert playback.series_group("in_pass", np.dtype(bool)) == "flags"
    assert playback.series_group("phase", pd.StringDtype()) == "state"


def test_cli_playback_with_conops_series(tmp_path, capsys):
    from lusee.cli import main

    out = tmp_path / "run.rrd"
    args = ["playback", "--start", "2026-01-10T19:00", "--stop", "2026-01-12T00:00"]
    rc = main([*args, "--step", "1h", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    verify(out)
    found = chunks(out)
    assert any(e.startswith("/world/lander/parts") for e in found)
    soc = [e for e in found if e.startswith("/series/") and e.endswith("/soc")]
    assert soc, sorted(found)
    assert temporal(found, soc[0])
    rc = main([*args, "--step", "1h", "--no-conops", "--out", str(tmp_path / "run.mp4")])
    assert rc == 2 and "--out" in capsys.readouterr().err
    rc = main([*args, "--days", "0", "--out", str(out)])
    assert rc == 2 and "--days" in capsys.readouterr().err


def test_cli_playback_screenshots_and_days(tmp_path, capsys):
    from lusee.cli import main

    out = tmp_path / "day.rrd"
    args = ["playback", "--start", "2026-01-10T19:00", "--stop", "2026-01-28T00:00"]
    rc = main([*args, "--step", "12h", "--days", "1", "--no-conops", "--no-outlines",
               "--out", str(out), "--screenshots", str(tmp_path / "shots")])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "drawn by rerun on" in printed
    names = sorted(p.name for p in (tmp_path / "shots").iterdir())
    assert "playback.open.png" in names and "playback.3d.png" in names
    assert len(names) == 2 + 3  # and the morning, noon and evening of the day
    # the first lunar day only: from 1 h before the first sunrise to 1 h after its sunset
    t = times_of(temporal(chunks(out), "/world/lander/cells"))
    assert pd.Timestamp(t.min()) >= pd.Timestamp("2026-01-10T19:00")
    assert pd.Timestamp(t.max()) < pd.Timestamp("2026-01-26T00:00")


# ------------------------------------------------------------ readable on open
def blueprint_views(path):
    """view entity -> {component column: values} of the recording's default blueprint."""
    reader = RrdReader(path)
    views = defaultdict(dict)
    for c in reader.stream(store=reader.blueprints()[0]):
        if not c.entity_path.startswith("/view/"):
            continue
        view = "/".join(c.entity_path.split("/")[:3])
        b = c.to_record_batch()
        for name in b.schema.names:
            if ":" in name:
                views[view][name] = b.column(name).to_pylist()[-1]
    return views


def times_of(batches):
    t = np.concatenate([b.column("time").to_numpy() for b in batches])
    return t.astype("datetime64[ns]")


def test_blueprint_shows_the_whole_window_and_the_3d_spans_it(tmp_path, exact):
    from rerun.blueprint.components import Corner2D

    assembly, layout, table = exact
    out = tmp_path / "run.rrd"
    record_playback(out, assembly=assembly, layout=layout, table=table, series=conops_frame(table))
    views = blueprint_views(out)
    kinds = {v: c["ViewBlueprint:class_identifier"][0] for v, c in views.items()}
    plots = [v for v, k in kinds.items() if k in ("TimeSeries", "StateTimeline")]
    assert len(plots) >= 6
    for v in plots:
        # unbounded (infinite) on both ends of every timeline: the whole window,
        # not rerun's default of a minute or so around the cursor
        ranges = views[v]["VisibleTimeRanges:ranges"]
        assert {r["timeline"] for r in ranges} == {"time", "hours_from_sunrise"}, v
        assert all(r["range"] == {"start": None, "end": None} for r in ranges), v
        assert views[v]["TimeAxis:view_range"] == [{"start": None, "end": None}], v
    # legends in a top corner with room above the data
    for v in (v for v, k in kinds.items() if k == "TimeSeries"):
        corner = views[v]["PlotLegend:corner"][0]
        assert corner in (Corner2D.LeftTop.value, Corner2D.RightTop.value), v
    # two 3D eyes: one east of the lander (sees the East panel), one west of it
    eyes = [views[v]["EyeControls3D:position"][0] for v, k in kinds.items() if k == "3D"]
    assert sorted(np.sign(e[0]) for e in eyes) == [-1.0, 1.0]
    assert all(e[2] > 0.5 for e in eyes), "both look down on the top panel"
    assert "2D" in kinds.values(), "the lit-fraction colour bar"

    found = chunks(out)
    for entity in ("/world/lander/cells", "/world/lander/sun", "/series/soc/soc"):
        t = times_of(temporal(found, entity))
        assert t.min() == table.index[0] and t.max() == table.index[-1], entity
    bar = [b for s, _, b in found["/legend/lit_fraction/bar"] if s]
    assert bar, "colour bar logged as a static image"


def test_the_year_by_lunation_spans_the_year_beyond_the_3d_window(tmp_path, exact):
    from lusee_viz.playback import year_group

    assembly, layout, table = exact
    starts = np.datetime64("2026-01-03T00:00") + np.arange(13) * np.timedelta64(708, "h")
    year = pd.DataFrame(
        {
            "cycle": np.arange(1, 14),
            "start_utc": starts,
            "data_returned_GB": np.linspace(9.0, 4.9, 13),
            "night_pass_h": np.linspace(61.0, 206.0, 13),
            "dawn_soc": np.full(13, 0.352),
            "worst": ["no"] * 13,  # text: not a series
        }
    )
    out = tmp_path / "year.rrd"
    record_playback(out, assembly=assembly, layout=layout, table=table, year=year)
    verify(out)
    found = chunks(out)
    for col, group in (
        ("data_returned_GB", "data"),
        ("night_pass_h", "hours"),
        ("dawn_soc", "other"),
    ):
        assert year_group(col) == group
        batches = temporal(found, f"/year/{group}/{col}")
        t = times_of(batches)
        np.testing.assert_array_equal(np.sort(t), starts.astype("datetime64[ns]"))
        assert t.max() > np.asarray(table.index).max(), "the year runs past the 3D window"
        values = np.asarray(column(batches, "Scalars:scalars"), dtype=float).ravel()
        np.testing.assert_allclose(values, year[col].to_numpy(), rtol=0, atol=1e-12)
    assert not [e for e in found if e.startswith("/year/") and "worst" in e]
    views = blueprint_views(out)
    by_origin = {
        str(c.get("ViewBlueprint:space_origin")): str(c.get("ViewBlueprint:display_name"))
        for c in views.values()
    }
    for group, title in (("data", "data [GB]"), ("hours", "hours [h]"), ("other", "other")):
        (name,) = [n for o, n in by_origin.items() if o.strip("[]'\"/").endswith(f"year/{group}")]
        assert f"year by lunation: {title}" in name
    with pytest.raises(InputError, match="start_utc"):
        record_playback(
            out, assembly=assembly, layout=layout, table=table, year=year.drop(columns="start_utc")
        )


def test_legend_room_keeps_the_legend_above_the_data():
    rising = np.linspace(0.0, 10.0, 60)
    corner, (lo, hi) = playback.legend_room([rising, rising / 2])
    assert corner == "LeftTop"  # the data are low on the left
    assert lo < 0.0 and hi == pytest.approx(10.0 + 2 * playback.LEGEND_ROW_FRACTION * 10.0)
    corner, _ = playback.legend_room([rising[::-1]])
    assert corner == "RightTop"
    assert playback.legend_room([np.full(5, np.nan)]) == ("LeftTop", None)


def test_write_playback_leaves_out_series_rows_outside_the_window(tmp_path, exact):
    assembly, layout, table = exact
    frame = conops_frame(table)
    later = frame.tail(2).assign(time_utc=table.index[-1] + np.timedelta64(3, "h"))
    out = tmp_path / "run.rrd"
    res = playback.write_playback(
        out, assembly=assembly, layout=layout, table=table,
        series=pd.concat([frame, later], ignore_index=True), outlines=False, progress=False,
    )  # fmt: skip
    t = times_of(temporal(chunks(out), "/series/soc/soc"))
    assert t.max() == table.index[-1] and len(t) == table.n_steps
    assert res["screenshot_times"] == [
        iso_utc_seconds(t) for t in playback.screenshot_times(table)
    ]


def test_days_cuts_the_window_to_whole_lunar_days():
    sc = load_scenario(None).with_overrides(
        {"time.start": "2026-01-10T18:00", "time.stop": "2026-03-20T00:00", "time.step": "6h"}
    )
    events = ModelChain(sc).sun_events()
    rises = events[events.event == "sunrise"].time_utc
    sets = events[events.event == "sunset"].time_utc
    w = lunar_day_window(sc, days=2)
    second = pd.Timedelta("1s")
    assert abs(pd.Timestamp(w["time.start"]) - (rises.iloc[0] - pd.Timedelta("1h"))) < second
    assert abs(pd.Timestamp(w["time.stop"]) - (sets.iloc[1] + pd.Timedelta("1h"))) < second
    # more days than the window holds: up to the window's end
    assert lunar_day_window(sc, days=9)["time.stop"].startswith("2026-03-20T00:00")
    for bad in (0, -1, 1.5, True):
        with pytest.raises(InputError) as err:
            lunar_day_window(sc, days=bad)
        assert err.value.field == "--days"


def test_screenshot_times_bracket_the_day(exact):
    _, _, table = exact
    got = playback.screenshot_times(table, elevation_deg=0.0)
    el = np.asarray(table.sun_el_deg)
    assert got and all(el[np.searchsorted(table.index, t)] > 0.0 for t in got)
    assert got[0] == table.index[int(np.flatnonzero(el > 0.0)[0])]
    assert playback.screenshot_times(table, elevation_deg=80.0) == []


# ------------------------------------------------------------ headless screenshots
LIT_RGB = (252, 225, 56)  # lit_colors(1)
OUTLINE_RGB = (0x00, 0xE5, 0xFF)


def pixels_near(image, rgb, tol=30.0):
    a = np.asarray(image.convert("RGB"), dtype=float)
    return int((np.linalg.norm(a - np.array(rgb, dtype=float), axis=-1) < tol).sum())


def test_headless_screenshots_show_the_recording_as_rerun_draws_it(tmp_path, exact):
    from lusee_viz.playback_view import screenshot_playback
    from PIL import Image

    assembly, layout, table = exact
    out = tmp_path / "run.rrd"
    record_playback(out, assembly=assembly, layout=layout, table=table, series=conops_frame(table))
    # the sun-up step with the most shadow outlines, and a step with fully lit cells
    sun = vector_from_az_el(table.sun_az_deg, table.sun_el_deg)
    _, counts = shadow_outlines(assembly, layout, sun, active=table.disk_fraction > 0)
    shadowed = int(np.argmax(counts))
    assert counts[shadowed] > 0 and (table.lit_fraction[shadowed] == 1.0).any()
    shots = screenshot_playback(out, tmp_path / "shots", times_utc=[table.index[shadowed]])

    opened = Image.open(shots["open"])
    assert opened.size == shots["size"] == (1600, 900)
    assert shots["views"].count("from the south-east (East panel, top)") == 1
    view_night = Image.open(shots["view_3d"])  # opens on the first step: before sunrise
    view_day = Image.open(shots["views_3d"][0])
    assert shots["n_views_3d"] == 2 and view_day.size == view_night.size
    half = view_day.width // 2
    east, west = (
        view_day.crop((0, 0, half, view_day.height)),
        view_day.crop((half, 0, view_day.width, view_day.height)),
    )
    # not blank: many distinct colours in both
    assert len(np.unique(np.asarray(view_day.convert("RGB")).reshape(-1, 3), axis=0)) > 200
    # lit cells drawn yellow by day, none at night (only the colour bar is yellow on open)
    assert pixels_near(view_day, LIT_RGB) > 300
    assert pixels_near(east, LIT_RGB) > 100 and pixels_near(west, LIT_RGB) > 100
    assert pixels_near(view_night, LIT_RGB) < 20
    assert pixels_near(opened, LIT_RGB) > 100, "the colour bar's lit end"
    # the cyan shadow outlines show by day
    assert pixels_near(view_day, OUTLINE_RGB, tol=60.0) > 20
    assert pixels_near(view_night, OUTLINE_RGB, tol=60.0) < 5
    assert shots["renderer"] != "an unknown adapter"


def test_serve_web_serves_the_web_viewer(tmp_path, exact):
    import socket
    import time
    import urllib.request

    from lusee_viz.playback_view import serve_web, stop_server, web_url

    assembly, layout, table = exact
    out = tmp_path / "run.rrd"
    record_playback(out, assembly=assembly, layout=layout, table=table, outlines=False)
    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    server = serve_web(out, web_port=ports[0], grpc_port=ports[1])
    try:
        page = ""
        for _ in range(100):
            try:
                with urllib.request.urlopen(web_url(*ports), timeout=2) as r:
                    page = r.read().decode(errors="replace")
                break
            except OSError:
                assert server.poll() is None, "rerun --serve-web exited"
                time.sleep(0.2)
        assert "<html" in page.lower() and "rerun" in page.lower()
        # and the recording's data behind it, on the gRPC port the URL names
        with socket.create_connection(("127.0.0.1", ports[1]), timeout=5):
            pass
    finally:
        stop_server(server)
    assert server.poll() is not None
    with pytest.raises(InputError):
        serve_web(tmp_path / "missing.rrd")


def test_screenshots_without_a_vulkan_adapter_say_what_to_install(tmp_path, exact, monkeypatch):
    from lusee_viz.playback_view import report_lines, report_screenshots, screenshot_playback

    assembly, layout, table = exact
    out = tmp_path / "run.rrd"
    record_playback(out, assembly=assembly, layout=layout, table=table, outlines=False)
    # no Vulkan driver, and only Vulkan allowed: no graphics adapter on any machine
    monkeypatch.setenv("VK_ICD_FILENAMES", str(tmp_path / "no_driver.json"))
    monkeypatch.setenv("WGPU_BACKEND", "vulkan")
    with pytest.raises(InputError) as err:
        screenshot_playback(out, tmp_path / "shots")
    assert "mesa-vulkan-drivers" in str(err.value) and "exited" in str(err.value)
    got = report_screenshots(out, tmp_path / "shots")
    assert "mesa-vulkan-drivers" in got["skipped"]
    assert "No screenshots of the playback" in "\n".join(report_lines(got))
    assert not list((tmp_path / "shots").glob("*.png"))
    with pytest.raises(InputError):
        screenshot_playback(tmp_path / "missing.rrd", tmp_path / "shots")
