"""The whole study from one call: every stage, its figures, the playback and a report.

:func:`run_study` is what ``lusee run`` does: geometry, sun track and events,
the shading table, PV power (aligned and at the misaligned corner), the
paper's constant-load SOC analysis, the ConOps simulation, the side-fraction
and tilt trades, the figures, the rerun playback, and ``report.md`` with
``summary.json``, all in one output directory.

Stages are cached in the output directory: each stage has a key, the content
hash of the scenario values it depends on (with the contents of the files
they name), the keys of the stages it uses and the toolkit's version. A stage
whose key is unchanged and whose files all still have the SHA-256 recorded
when they were written is loaded from ``DIR/.stages/NAME/`` (JSON, ``.npz``
and Parquet, never pickle: :mod:`lusee.stage_store`) instead of run, so a
rerun only redoes what changed (change ``pv.dust_derate`` and the shading
stays, the power and everything after it reruns); a changed, missing or
foreign file makes the stage run again, with a note in the stage log.

A run is a transaction (:class:`StageCache`): the stages write into
``DIR/.staging/`` and the visible results are replaced only when every stage
has succeeded, so after a failure or a kill ``DIR`` holds exactly the last
complete run, and the next run resumes after the last finished stage. A lock
(``DIR/.lock``) makes a second run into the same directory refuse at once.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import math
import os
import shutil
import stat
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lusee_geom import __version__
from lusee_geom.errors import InputError
from lusee_geom.fileio import (
    atomic_path,
    file_sha256,
    jsonable,
    write_table,
    write_text_atomic,
)

__all__ = ["STAGES", "StageCache", "run_study", "stage_key"]

_log = logging.getLogger(__name__)


#: Scenario sections each stage depends on (besides the stages it uses).
STAGES: dict[str, tuple[str, ...]] = {
    "geometry": ("assembly", "attitude", "layout"),
    "sun": ("site", "time"),
    "shading": ("site", "time", "assembly", "attitude", "layout", "shading"),
    "power": ("pv",),
    "misaligned": ("report.misalignment_deg",),
    "constant_loads": ("battery", "loads", "conops.soc_floor"),
    "conops": ("battery", "loads", "modes", "conops", "relay", "thermal", "data"),
    "trades": ("report.trades", "report.side_fractions", "report.tilts_deg", "report.trade_step"),
    "layouts": ("report.layout_tops", "report.layout_files"),
    "attribution": ("report.trade_step",),
    "figures": (),
    "playback": ("report.playback",),
    "year": ("site", "time", "assembly", "attitude", "layout", "shading", "pv", "report.year"),
}


def source_digest() -> str:
    """SHA-256 of the toolkit's Python sources (``lusee_geom``, ``lusee_sim``, ``lusee_viz``,
    ``lusee``).

    Part of every stage key, so an edited (editable-installed) toolkit never
    reuses results that older code computed.
    """

    import lusee_sim
    import lusee_viz

    import lusee
    import lusee_geom
    from lusee_geom.cache import source_digest as digest

    return digest(lusee_geom, lusee_sim, lusee_viz, lusee)


def stage_key(scenario, sections: Iterable[str], upstream: Iterable[str] = (), **extra) -> str:
    """Content key of a stage: its scenario values (and named files), upstream keys, version.

    Parameters
    ----------
    scenario : lusee.scenario.Scenario
    sections : iterable of str
        Scenario sections (``"pv"``) or single keys (``"report.trades"``).
    upstream : iterable of str
        Keys of the stages this one uses.
    """
    from lusee.scenario import PATH_KEYS, PATH_LIST_KEYS, input_file_digest
    from lusee_geom.cache import content_key

    sections = tuple(sections)
    values = {}
    for path, value in sorted(scenario.values.items()):
        if any(path == s or path.startswith(f"{s}.") for s in sections):
            values[path] = value
            if path in PATH_KEYS and value:
                values[f"{path}#sha256"] = input_file_digest(scenario.resolve_path(value))
            if path in PATH_LIST_KEYS:
                values[f"{path}#sha256"] = [
                    input_file_digest(scenario.resolve_path(v)) for v in value
                ]
            if path == "assembly.manifest" and not str(value).startswith("builtin:"):
                values[f"{path}#content"] = scenario.assembly().content_hash()
    return content_key(
        version=__version__,
        source=source_digest(),
        values=json.dumps(values, sort_keys=True, default=str),
        upstream=list(upstream),
        **extra,
    )


#: Names in DIR that belong to the run machinery, never to the visible results.
_PRIVATE = (".stages", ".staging", ".lock")


def _is_part(name: str) -> bool:
    """A temporary file of :func:`lusee_geom.fileio.atomic_path` (``.NAME.XXXX.part.EXT``)."""
    return name.startswith(".") and ".part" in name


def _regular_files(root: Path) -> dict[str, int]:
    """Regular files below ``root`` (relative posix path -> mtime [ns]), temporaries aside."""
    if not root.is_dir():
        return {}
    out = {}
    for p in root.rglob("*"):
        st = p.lstat()
        if stat.S_ISREG(st.st_mode) and not _is_part(p.name):
            out[p.relative_to(root).as_posix()] = st.st_mtime_ns
    return out


def _place(src: Path, dst: Path) -> None:
    """Put ``src``'s content at ``dst`` (a hard link where possible, else a copy), atomically."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp:
        tmp.unlink()
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copy2(src, tmp)


@dataclass
class StageCache:
    """The stage cache and the transaction of one ``lusee run`` into ``out_dir``.

    Layout of the directory:

    * the visible results (``report.md``, ``summary.json``, tables, figures):
      exactly the files of the last *complete* run;
    * ``.staging/``: where the stages of the current run write; its files move
      into the directory only when every stage has succeeded (:meth:`commit`);
    * ``.stages/NAME/``: each stage's result as JSON, ``.npz`` and Parquet
      (:mod:`lusee.stage_store`, no pickle), and ``.stages/manifest.json``
      with each stage's key and the SHA-256 of every file it wrote and of its
      stored result;
    * ``.lock``: held (``fcntl.flock``) by the run writing into the directory.

    A stage is reused only when its key is unchanged and every file recorded
    for it still has the recorded SHA-256 (found in ``.staging`` or among the
    visible results); otherwise it is recomputed and the log says why.
    """

    out_dir: Path
    progress: Any = None
    log: list[dict[str, Any]] = field(default_factory=list)
    #: False: recompute every stage (``lusee run --no-cache``), recording the new results.
    reuse: bool = True

    def __post_init__(self) -> None:
        self.out_dir = Path(self.out_dir)
        self.dir = self.out_dir / ".stages"
        self.staging = self.out_dir / ".staging"
        self.manifest_path = self.dir / "manifest.json"
        self.commit_path = self.dir / "commit.json"
        self.committed_path = self.dir / "committed.json"
        self._lock_fh: Any = None
        self.notes: list[str] = []
        self.manifest: dict[str, Any] = {}

    # --- the transaction ------------------------------------------------------------

    def open(self) -> StageCache:
        """Lock the directory, finish an interrupted commit, tidy up; returns ``self``.

        Raises
        ------
        InputError
            Another run holds the directory's lock, or ``out_dir`` is not a directory.
        """
        out = self.out_dir
        if out.exists() and not out.is_dir():
            raise InputError(f"{out} is not a directory; expected a directory", source="--out")
        out.mkdir(parents=True, exist_ok=True)
        fh = open(out / ".lock", "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            raise InputError(
                f"another lusee run is writing into {out} (its lock {out / '.lock'} is held); "
                "wait for it to finish or choose another --out",
                source="--out",
            ) from None
        self._lock_fh = fh
        self.dir.mkdir(exist_ok=True)
        self.staging.mkdir(exist_ok=True)
        if self.commit_path.exists():  # a kill during a commit: finish it
            self._finish_commit()
        for legacy in self.dir.glob("*.pkl"):  # pickles of older versions are never read
            legacy.unlink()
        for p in list(out.rglob(".*")):  # temporaries of killed runs
            if _is_part(p.name) and p.is_file() and not p.is_symlink():
                p.unlink()
        try:
            self.manifest = json.loads(self.manifest_path.read_text(encoding="utf-8"))
            if not isinstance(self.manifest, dict):
                raise ValueError("not a mapping")
        except (OSError, ValueError):
            self.manifest = {}
        self.manifest = {  # entries of another format (older versions) are dropped
            k: e
            for k, e in self.manifest.items()
            if isinstance(e, dict)
            and isinstance(e.get("key"), str)
            and isinstance(e.get("outputs"), dict)
            and isinstance(e.get("result"), dict)
        }
        recorded = {
            f
            for e in self.manifest.values()
            if isinstance(e, dict)
            for f in dict(e.get("outputs", {}))
        }
        for rel in _regular_files(self.staging):  # files no stage of the manifest wrote
            if rel not in recorded:
                (self.staging / rel).unlink()
        return self

    def close(self) -> None:
        """Release the lock (idempotent)."""
        if self._lock_fh is not None:
            self._lock_fh.close()
            self._lock_fh = None

    def __enter__(self) -> StageCache:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _committed(self) -> list[str]:
        try:
            files = json.loads(self.committed_path.read_text(encoding="utf-8"))
            return [str(f) for f in files] if isinstance(files, list) else []
        except (OSError, ValueError):
            return []

    def commit(self, files: Iterable[str]) -> None:
        """Replace the visible results with ``files`` (paths relative to ``.staging``).

        A journal (``.stages/commit.json``) is written first, so a kill in the
        middle is finished by the next run before anything else.
        """
        files = sorted(set(files))
        journal = {"files": files, "previous": self._committed()}
        write_text_atomic(self.commit_path, json.dumps(journal, indent=1) + "\n")
        self._finish_commit()

    def _finish_commit(self) -> None:
        journal = json.loads(self.commit_path.read_text(encoding="utf-8"))
        files = [str(f) for f in journal["files"]]
        for rel in files:
            if not _safe_rel(rel):
                continue
            src, dst = self.staging / rel, self.out_dir / rel
            if src.is_file():
                dst.parent.mkdir(parents=True, exist_ok=True)
                if dst.exists() and os.path.samefile(src, dst):
                    src.unlink()
                else:
                    os.replace(src, dst)
        keep = set(files)
        for rel in journal.get("previous", []):
            if rel not in keep and _safe_rel(rel):
                p = self.out_dir / rel
                if p.is_file() and not p.is_symlink():
                    p.unlink()
        write_text_atomic(self.committed_path, json.dumps(files, indent=1) + "\n")
        self.commit_path.unlink()
        for p in sorted(self.staging.rglob("*"), reverse=True):  # leftovers of this run
            if p.is_dir() and not p.is_symlink():
                with contextlib.suppress(OSError):
                    p.rmdir()
            else:
                p.unlink()

    # --- stages ---------------------------------------------------------------------

    def _verify(self, name: str, entry: dict[str, Any]) -> str | None:
        """None when every recorded file of the stage is intact (outputs placed in
        ``.staging``); else why not."""
        stored = self.dir / name
        for f, digest in dict(entry.get("result", {})).items():
            p = stored / f
            if not _safe_rel(f) or not p.is_file() or p.is_symlink():
                return f"its stored result {f} is missing"
            if file_sha256(p) != digest:
                return f"its stored result {f} differs from what was written"
        if not entry.get("result"):
            return "no stored result"
        for rel, digest in dict(entry.get("outputs", {})).items():
            if not _safe_rel(rel):
                return f"{rel} is outside the directory"
            staged, visible = self.staging / rel, self.out_dir / rel
            if staged.is_file() and not staged.is_symlink() and file_sha256(staged) == digest:
                continue
            if visible.is_file() and not visible.is_symlink() and file_sha256(visible) == digest:
                _place(visible, staged)
                continue
            return f"{rel} is missing or differs from what was written"
        return None

    def run(self, name: str, key: str, compute: Callable[[], Any]) -> Any:
        """The stage's result: reused when its key is unchanged and every file recorded
        for it is intact; otherwise computed (its outputs in ``.staging``, recorded)."""
        from lusee.stage_store import StoreError, load_result, save_result

        if self.progress is not None:
            self.progress.set_postfix_str(name)
        entry = self.manifest.get(name)
        t0 = time.perf_counter()
        note = None
        if self.reuse and isinstance(entry, dict) and entry.get("key") == key:
            why = self._verify(name, entry)
            if why is None:
                try:
                    result = load_result(self.dir / name)
                    self._done(name, "cached", t0, entry.get("elapsed_s", 0.0))
                    return result
                except StoreError as exc:
                    why = f"its stored result is unreadable ({exc})"
            note = f"recomputed: {why}"
            self.notes.append(f"stage {name} {note}")
        if name in self.manifest:  # never leave an entry describing files being replaced
            del self.manifest[name]
            self._write_manifest()
        before = _regular_files(self.staging)
        result = compute()
        after = _regular_files(self.staging)
        outputs = sorted(f for f, m in after.items() if before.get(f) != m)
        elapsed = time.perf_counter() - t0
        stored = save_result(result, self.dir / name)
        self.manifest[name] = {
            "key": key,
            "outputs": {f: file_sha256(self.staging / f) for f in outputs},
            "result": {f: file_sha256(self.dir / name / f) for f in stored},
            "elapsed_s": round(elapsed, 3),
        }
        self._write_manifest()
        self._done(name, "ran", t0, elapsed, note)
        return result

    def _write_manifest(self) -> None:
        write_text_atomic(self.manifest_path, json.dumps(self.manifest, indent=1) + "\n")

    def _done(
        self, name: str, status: str, t0: float, first_s: float, note: str | None = None
    ) -> None:
        entry = {
            "stage": name,
            "status": status,
            "seconds": round(time.perf_counter() - t0, 3),
            "compute_seconds": round(float(first_s), 3),
        }
        if note:
            entry["note"] = note
        self.log.append(entry)
        _log.debug(
            "stage %s %s in %.3f s%s", name, status, entry["seconds"], f" ({note})" if note else ""
        )
        if self.progress is not None:
            self.progress.update(1)


def _safe_rel(rel: str) -> bool:
    """A relative path inside the directory and outside its private parts."""
    parts = Path(rel).parts
    return (
        bool(parts)
        and not Path(rel).is_absolute()
        and ".." not in parts
        and (parts[0] not in _PRIVATE)
    )


# ---------------------------------------------------------------------------
# The stages
# ---------------------------------------------------------------------------


def _unless_unsupported(field: str, compute: Callable[[], Any]) -> tuple[Any, dict | None]:
    """``(compute(), None)``, or ``(None, {"skipped": reason})`` when the scenario's window
    cannot support the stage (an :class:`InputError` on ``field``); other errors propagate."""
    try:
        return compute(), None
    except InputError as exc:
        if exc.field != field:
            raise
        return None, {"skipped": str(exc)}


def _geometry(chain, out: Path) -> dict[str, Any]:
    from lusee.pipeline import geometry_summary

    g = geometry_summary(chain.scenario)
    write_text_atomic(out / "geometry.json", json.dumps(g, indent=2) + "\n")
    return g


def _sun(chain, out: Path):
    track = chain.sun_track()
    events = chain.sun_events()
    write_table(track, out / "sun.csv")
    write_table(events, out / "events.csv")
    return track, events


def _shading(chain, out: Path):
    from lusee_geom.table_io import write_shading_table

    table = chain.shading
    write_shading_table(table, out / "shading.parquet", layout=chain.layout)
    return table, chain.results.shading_info


def _power(chain, out: Path, name: str, losses: bool = False):
    power = chain.power
    power.save(out, name, ".parquet")
    days = chain.lunar_day_energy()
    write_table(days, out / f"{name}.lunar_days.csv")
    if not losses:
        return power, days
    cost = chain.shadow_losses()
    write_text_atomic(out / f"{name}.shadow_losses.json", json.dumps(cost, indent=2) + "\n")
    return power, days, cost


def _misaligned(chain, out: Path):
    yaw, pitch, roll = chain.scenario["report.misalignment_deg"]
    tilted = chain.with_overrides(
        {"attitude.yaw_deg": yaw, "attitude.pitch_deg": pitch, "attitude.roll_deg": roll},
        source="report.misalignment_deg",
    )
    return _power(tilted, out, "power_misaligned")


def _constant_loads(chain, out: Path):
    run, skipped = _unless_unsupported("night_hours", chain.constant_loads)
    if skipped:
        return skipped
    run.save(out, "soc", ".parquet")
    return run


def _conops(chain, out: Path):
    res, skipped = _unless_unsupported("shading.sun_csv", chain.conops)
    if skipped:
        return skipped
    res.save(out, "conops", ".parquet")
    return res


def _trades(chain, out: Path):
    from lusee.executors import SerialExecutor
    from lusee.trades import side_fraction_trade, tilt_trade

    scenario = chain.scenario
    if not scenario["report.trades"]:
        return {"skipped": "report.trades = false"}
    step = scenario["report.trade_step"]
    ex = SerialExecutor()
    d = out / "trades"
    try:
        res, skipped = _unless_unsupported(
            "time.stop",
            lambda: {
                "side_fraction": side_fraction_trade(
                    scenario, scenario["report.side_fractions"], ex, step=step
                ),
                "tilt": tilt_trade(scenario, scenario["report.tilts_deg"], ex, step=step),
            },
        )
    except InputError as exc:  # a layout file: these trades vary the generator's layout
        if exc.field not in ("layout.file", "layout.generator"):
            raise
        return {"skipped": str(exc)}
    if skipped:
        return skipped
    d.mkdir(parents=True, exist_ok=True)
    for r in res.values():
        r.write_table(d / f"{r.name}.csv")
        write_text_atomic(d / f"{r.name}_summary.json", json.dumps(r.summary(), indent=2) + "\n")
    return res


def _layout_specs(scenario) -> tuple[list[str], list[str]]:
    """Layouts of the report's comparison and their labels: the scenario's own when it
    names one (a file or another generator), each of ``report.layout_tops``, each of
    ``report.layout_files``."""
    specs, labels = [], []
    if scenario["layout.file"]:
        path = scenario.resolve_path(scenario["layout.file"])
        specs.append(str(path))
        labels.append(f"scenario ({path.stem})")
    elif scenario["layout.generator"] != "default":
        specs.append(scenario["layout.generator"])
        labels.append(f"scenario ({scenario['layout.generator']})")
    for top in scenario["report.layout_tops"]:
        specs.append(top)
        labels.append(top)
    for f in scenario["report.layout_files"]:
        path = scenario.resolve_path(f)
        if not path.is_file():
            raise InputError(
                f"layout file {path} does not exist; expected a layout CSV",
                source=scenario.source_label,
                field="report.layout_files",
            )
        specs.append(str(path))
        labels.append(path.stem if path.stem not in labels else str(path))
    return specs, labels


def _layouts(chain, out: Path) -> dict[str, Any]:
    """The layouts compared (:func:`lusee.compare.compare_layouts`): ``compare.csv`` and
    ``compare_strings.csv``; the figure is drawn with the others."""
    import dataclasses

    from lusee.compare import compare_layouts

    specs, labels = _layout_specs(chain.scenario)
    if not specs:
        return {"skipped": "no layouts to compare (report.layout_tops and report.layout_files "
                "are empty)"}  # fmt: skip
    res = compare_layouts(chain.scenario, specs, labels=labels, base=chain)
    write_table(res.table, out / "compare.csv")
    write_table(res.strings, out / "compare_strings.csv")
    return {"comparison": {f.name: getattr(res, f.name) for f in dataclasses.fields(res)}}


def _layout_summary(r: dict[str, Any]) -> dict[str, Any]:
    """summary.json's ``layouts``: per layout its energy, per panel its sunlight blocked
    (``shadow_loss_fraction``) and electrical loss, dawn/dusk power and flag."""
    if "comparison" not in r:
        return r
    c = r["comparison"]
    out: dict[str, Any] = {}
    for name, g in c["table"].groupby("layout", sort=False):
        panels = g[g["panel"] != "all"].set_index("panel")
        whole = g[g["panel"] == "all"].iloc[0]
        out[str(name)] = {
            "energy_window_Wh": float(whole["energy_Wh"]),
            "electrical_loss_all": float(whole["electrical_loss"]),
            "sunlight_blocked_all": float(whole["sunlight_blocked"]),
            "shadow_loss_fraction": panels["sunlight_blocked"].to_dict(),
            "electrical_loss": panels["electrical_loss"].to_dict(),
            **{k: whole[k] for k in whole.index if k.startswith(("dawn_", "dusk_"))},
            "flag": c["flags"].get(name, ""),
        }
    return out


def _layout_section(summary: dict[str, Any], out: Path) -> list[str]:
    """The report's layout section: the comparison table, flags and the figure."""
    lay = {k: v for k, v in summary["layouts"].items() if k != "skipped"}
    if not lay:
        skipped = summary["layouts"].get("skipped")
        return ["## Layouts", "", f"Skipped ({skipped}).", ""] if skipped else []
    lines = [
        "## Layouts",
        "",
        "The scenario's window, assembly and attitude with each layout (its own, "
        "`report.layout_tops` and `report.layout_files`; `lusee compare` does the same "
        "from the command line). Electrical loss against the same cells unshaded; PV "
        "power 1 / 6 / 24 h after sunrise and before sunset.",
        "",
        "| layout | energy over the window | electrical loss | sunlight blocked | "
        "dawn power | dusk power | per panel: electrical loss (sunlight blocked) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, v in lay.items():
        dawn = " / ".join(_num(v.get(f"dawn_{h}h_W"), ".1f") for h in ("1", "6", "24"))
        dusk = " / ".join(_num(v.get(f"dusk_{h}h_W"), ".1f") for h in ("1", "6", "24"))
        panels = ", ".join(
            f"{p} {v['electrical_loss'][p]:.1%} ({x:.2%})"
            for p, x in v["shadow_loss_fraction"].items()
        )
        mark = " (flagged)" if v.get("flag") else ""
        lines.append(
            f"| {name}{mark} | {v['energy_window_Wh'] / 1e3:.2f} kWh | "
            f"{v['electrical_loss_all']:.1%} | {v['sunlight_blocked_all']:.2%} | {dawn} W | "
            f"{dusk} W | {panels} |"
        )
    lines.append("")
    lines += [f"**{name}**: {v['flag']}." for name, v in lay.items() if v.get("flag")]
    lines += [
        "",
        "The worst cell of each string is in `compare_strings.csv`.",
        "",
    ]
    return lines


#: Figure file -> caption, in report order.
FIGURES: dict[str, str] = {
    "sun_track.png": "Sun track in the sky and altitude against hours from sunrise",
    "surface_temperature.png": "Lunar surface temperature and the PV thermal efficiency factor",
    "panel_power.png": "Power from the East, West and Top panels, aligned and misaligned",
    "layout_shading.png": "Hours shaded and energy lost per cell",
    "power_consumption.png": "Instrument power consumption (night and day loads)",
    "constant_load_soc.png": "SOC over the window with constant loads",
    "runtime.png": "Night runtime against minimum SOC",
    "trade_side_fraction.png": "Side-panel fraction trade",
    "trade_tilt.png": "Side-panel tilt trade",
    "conops.png": "ConOps: SOC, power draw, data volume, enclosure temperature",
    "occluders.png": "The part family that blocks the most sunlight on each cell",
    "layout_compare.png": "Layouts compared: sunlight blocked per cell on one colour scale, "
    "the occluders' outlines projected on each panel",
    "conops_year.png": "ConOps by lunation: relay pass hours, data, night science, dawn SOC, "
    "battery temperature",
}


def _extra_figures(chain, d: Path, r: dict[str, Any], skipped: dict[str, str]) -> None:
    """The attribution map and the layout comparison (issue 14)."""
    from lusee_viz import figures as f

    from lusee.compare import LayoutComparison
    from lusee.params import model_choices_caption

    att = r.get("attribution")
    if isinstance(att, dict) and "cells" in att:
        caption = model_choices_caption(chain.scenario, chain.scenario["report.trade_step"])
        f.dominant_occluder_map(chain.layout, att["cells"], d / "occluders.png", caption=caption)
    else:
        skipped["occluders.png"] = (att or {}).get("skipped", "no attribution")
    lay = r["layouts"]
    if "comparison" in lay:
        LayoutComparison(**lay["comparison"]).figure(d / "layout_compare.png")
    else:
        skipped["layout_compare.png"] = lay.get("skipped", "no layouts")


def _figures(chain, out: Path, r: dict[str, Any]) -> dict[str, str]:
    """Draw every figure whose inputs exist; returns file -> reason for those skipped."""
    from lusee_viz import figures as f

    from lusee.params import model_choices_caption

    scenario = chain.scenario
    cap = model_choices_caption(scenario)
    d = out / "figures"
    d.mkdir(parents=True, exist_ok=True)
    skipped: dict[str, str] = {}
    track, events = r["sun"]
    table, _ = r["shading"]
    power = r["power"][0]
    mis, _ = r["misaligned"]
    yaw, pitch, roll = scenario["report.misalignment_deg"]
    f.sun_track_figure(track, events, d / "sun_track.png", caption=cap)
    f.surface_temperature_figure(
        scenario.times(),
        scenario.site(),
        d / "surface_temperature.png",
        life=scenario["pv.life"],
        caption=cap,
    )
    f.panel_power_figure(
        power,
        d / "panel_power.png",
        misaligned=mis,
        labels=("aligned", f"yaw {yaw:+g}, pitch {pitch:+g}, roll {roll:+g} deg"),
        events=events,
        caption=cap,
    )
    f.layout_shading_map(table, chain.layout, d / "layout_shading.png", power=power, caption=cap)
    from lusee_sim.loads import constant_loads

    loads = constant_loads(scenario["loads.margin"], scenario["loads.component_power_W"])
    f.power_consumption_figure(d / "power_consumption.png", loads, caption=cap)
    cl = r["constant_loads"]
    if isinstance(cl, dict):
        skipped["constant_load_soc.png"] = skipped["runtime.png"] = cl["skipped"]
    else:
        floor = scenario["conops.soc_floor"]
        f.constant_load_soc_figure(
            cl, d / "constant_load_soc.png", conops_floor_soc=floor, caption=cap
        )
        f.runtime_figure(cl, d / "runtime.png", conops_floor_soc=floor, caption=cap)
    for name in ("side_fraction", "tilt"):
        if name in r["trades"]:
            trade_cap = model_choices_caption(scenario, scenario["report.trade_step"])
            f.trade_figure(r["trades"][name], d / f"trade_{name}.png", caption=trade_cap)
        else:
            skipped[f"trade_{name}.png"] = r["trades"]["skipped"]
    _extra_figures(chain, d, r, skipped)
    if isinstance(r["conops"], dict):
        skipped["conops.png"] = r["conops"]["skipped"]
    else:
        f.conops_figure(
            r["conops"].series,
            d / "conops.png",
            soc_floor=scenario["conops.soc_floor"],
            ssd_capacity_GB=scenario["data.capacity_GB"],
            caption=cap,
        )
    _year_figure(r["conops"], d, scenario, skipped, cap)
    return skipped


def _year_figure(conops, d: Path, scenario, skipped: dict[str, str], caption: str) -> None:
    """The ConOps year by lunation (``conops_year.png``)."""
    import pandas as pd
    from lusee_viz import figures as f

    if isinstance(conops, dict):
        skipped["conops_year.png"] = conops["skipped"]
        return
    plan = conops.summary.get("plan") or {}
    f.season_figure(
        pd.DataFrame(conops.summary["seasons"]),
        d / "conops_year.png",
        target_dawn_soc=plan.get("target_dawn_soc"),
        battery_min_C=scenario["battery.temperature_min_C"],
        caption=caption,
    )


def _playback(chain, out: Path, conops) -> dict[str, Any]:
    if not chain.scenario["report.playback"]:
        return {"skipped": "report.playback = false"}
    import pandas as pd

    series = None if isinstance(conops, dict) else conops.series
    seasons = None if isinstance(conops, dict) else conops.summary.get("seasons")
    year = pd.DataFrame(seasons) if seasons else None
    res = chain.playback(out / "playback.rrd", series=series, year=year)
    res.pop("path", None)
    from lusee_viz.playback_view import report_screenshots

    res["screenshots"] = report_screenshots(
        out / "playback.rrd", out / "figures", res["screenshot_times"]
    )
    return res


def _year(chain, out: Path, progress: bool = False) -> dict[str, Any]:
    """Every lunation of the scenario year (:meth:`lusee.chain.ModelChain.power_year`,
    with a progress bar over the lunations when ``progress``): ``year.csv``,
    ``year_summary.json`` and ``figures/year.png``."""
    from lusee_sim.power import year_summary
    from lusee_viz.figures import year_figure

    sc = chain.scenario
    if not sc["report.year"]:
        return {"skipped": "report.year = false"}
    if sc["shading.sun_csv"]:
        return {"skipped": "a body-frame sun CSV has no calendar (shading.sun_csv)"}
    frame = chain.power_year(progress=progress)
    summary = year_summary(frame)
    write_table(frame, out / "year.csv")
    write_text_atomic(out / "year_summary.json", json.dumps(jsonable(summary), indent=2) + "\n")
    (out / "figures").mkdir(parents=True, exist_ok=True)
    from lusee.params import model_choices_caption

    caption = model_choices_caption(sc).split(";", 1)[1].strip()  # the year, not the window
    year_figure(
        frame,
        out / "figures" / "year.png",
        caption=f"every lunation from {sc['time.start']} UTC at {sc['time.step']}; {caption}",
    )
    return {"lunations": frame, "summary": summary}


def _year_section(s: dict[str, Any], out: Path) -> list[str]:
    """The report's opening section: the worst lunation of the year and the spread."""
    y = s.get("year") or {}
    if not y:
        return []
    if "skipped" in y:
        return ["## The year", "", f"Skipped ({y['skipped']}).", ""]
    w, e, eol, night = y["worst"], y["energy_Wh"], y["energy_eol_Wh"], y["night_h"]
    lines = [
        "## The year: worst case first",
        "",
        f"Worst lunation of {y['n_lunations']}: number {w['lunation']}, sunrise "
        f"{w['sunrise_utc']}: **{w['energy_Wh'] / 1e3:.2f} kWh** per lunar day at BOL, "
        f"{w['energy_eol_Wh'] / 1e3:.2f} kWh at EOL (0.88 of the power, data sheet), "
        f"then a {w['night_h']:.1f} h night. Spread over the year: "
        f"{e['min'] / 1e3:.2f} to {e['max'] / 1e3:.2f} kWh at BOL ({e['spread']:.1%}), "
        f"{eol['min'] / 1e3:.2f} to {eol['max'] / 1e3:.2f} kWh at EOL; nights "
        f"{night['min']:.1f} to {night['max']:.1f} h.",
        "",
        "| lunation | sunrise (UTC) | energy BOL [kWh] | energy EOL [kWh] | night [h] "
        "| sun distance [au] | East 1 h after sunrise [W] | lost to the converter window [Wh] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in y.get("rows", []):
        lines.append(
            f"| {r['lunation']} | {str(r['sunrise_utc'])[:16]} | "
            f"{r['energy_total_Wh'] / 1e3:.2f} | {r['energy_total_eol_Wh'] / 1e3:.2f} | "
            f"{_num(r['night_h'], '.1f')} | {_num(r.get('distance_au'), '.4f')} | "
            f"{_num(r.get('dawn_east_1h_W'), '.1f')} | {_num(r.get('window_lost_Wh'), '.0f')} |"
        )
    lines.append("")
    if (out / "figures" / "year.png").exists():
        cap = "Energy per lunar day (BOL and EOL) and night length over the year"
        lines += [f"![{cap}](figures/year.png)", "", f"*{cap}.*", ""]
    return lines


def _year_text(s: dict[str, Any]) -> list[str]:
    """The year's worst case and spread for the terminal (nothing when skipped)."""
    y = s.get("year") or {}
    if "worst" not in y:
        return []
    w, e = y["worst"], y["energy_Wh"]
    return [
        f"year: {y['n_lunations']} lunations; worst lunar day {w['sunrise_utc'][:10]} "
        f"(lunation {w['lunation']}): {w['energy_Wh'] / 1e3:.2f} kWh BOL, "
        f"{w['energy_eol_Wh'] / 1e3:.2f} kWh EOL, then a {w['night_h']:.1f} h night; "
        f"spread {e['min'] / 1e3:.2f}-{e['max'] / 1e3:.2f} kWh ({e['spread']:.1%})",
        "",
    ]


def _window_rows(w: dict[str, Any] | None) -> list[tuple[str, str]]:
    """The report's rows on the converter's input window (none when it is not modelled)."""
    if not w:
        return [("Converter input window", "not modelled (pv.converter_window = false)")]
    why = ", ".join(
        f"{k.replace('_', ' ')} {v:.0f} Wh / {w['hours_h'][k]:.1f} h"
        for k, v in w["energy_lost_Wh"].items()
        if k != "total" and w["hours_h"][k] > 0
    )
    return [
        (
            "Lost to the converter input window (strings outside it)",
            f"{w['energy_lost_Wh']['total']:.0f} Wh ({w['energy_lost_fraction']:.2%}) over "
            f"{w['hours_h']['total']:.1f} h" + (f": {why}" if why else ""),
        )
    ]


def _year_summary(r: dict[str, Any]) -> dict[str, Any]:
    """``summary.json``'s ``year``: the stage's summary and one row per lunation."""
    y = r.get("year")
    if not isinstance(y, dict) or "skipped" in y:
        return y or {}
    cols = [c for c in y["lunations"].columns]
    rows = jsonable(y["lunations"][cols].to_dict("records"))
    return {**y["summary"], "rows": rows}


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------


def _num(x: Any, fmt: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return format(x, fmt)


def _summary(scenario, r: dict[str, Any], log, skipped, t0: float) -> dict[str, Any]:
    from lusee_sim.shadow_loss import sunlight_lost_fraction

    from lusee.pipeline import iso_utc_seconds
    from lusee_geom.sun import parse_step

    geometry = r["geometry"]
    track, events = r["sun"]
    table, shading_info = r["shading"]
    power, days, losses = r["power"]
    mis, _ = r["misaligned"]
    day = track["sun_alt_deg"].to_numpy() > 0
    step_h = parse_step(scenario["time.step"]) / 3.6e12
    e_aligned = float(power.total_power_W.sum() * power.step_h)
    e_mis = float(mis.total_power_W.sum() * mis.step_h)
    out: dict[str, Any] = {
        "lusee_version": __version__,
        "scenario": scenario.name,
        "scenario_source": scenario.source_label,
        "window": {
            "start_utc": scenario["time.start"],
            "stop_utc": scenario["time.stop"],
            "step": scenario["time.step"],
            "n_steps": len(track),
        },
        "site": {"lat_deg": scenario["site.lat_deg"], "lon_deg": scenario["site.lon_deg"]},
        "sun": {
            "max_alt_deg": float(track["sun_alt_deg"].max()),
            "hours_above_horizon": float(day.sum() * step_h),
            "events": [
                {
                    "event": e.event,
                    "time_utc": iso_utc_seconds(e.time_utc),
                    "sun_az_deg": float(e.sun_az_deg),
                }
                for e in events.itertuples(index=False)
            ],
        },
        "geometry_valid": geometry["layout"]["valid"],
        "pv_area_m2": {k: v["area_m2"] for k, v in geometry["layout"]["panels"].items()},
        "shading": {
            "method": table.metadata["method"],
            "from_cache": bool(shading_info["cache_hit"]),
            "shadow_loss_fraction": sunlight_lost_fraction(table, scenario.layout()),
            "electrical_loss": losses["electrical_loss"],
            "sunlight_blocked": losses["sunlight_blocked"],
        },
        "power": {
            "model": power.model,
            "energy_window_Wh": e_aligned,
            "peak_W": float(power.total_power_W.max()),
            "lunar_days": days.to_dict("records"),
            "misaligned_attitude_deg": list(scenario["report.misalignment_deg"]),
            "misaligned_energy_window_Wh": e_mis,
            "misaligned_energy_change": (e_mis / e_aligned - 1.0) if e_aligned > 0 else None,
            "converter_window": power.window_losses(),
        },
    }
    cl = r["constant_loads"]
    out["constant_loads"] = cl if isinstance(cl, dict) else cl.summary
    out["margins"] = _margins(scenario, cl, power, days)
    out["conops"] = r["conops"] if isinstance(r["conops"], dict) else r["conops"].summary
    out["trades"] = {
        k: (v.summary() if hasattr(v, "summary") else v) for k, v in r["trades"].items()
    }
    att = r["attribution"]
    out["attribution"] = jsonable(att["families"].to_dict("records")) if "families" in att else att
    if "groups" in att:
        out["attribution_by_group"] = jsonable(att["groups"].to_dict("records"))
        out["attribution_step"] = scenario["report.trade_step"]
    out["layouts"] = _layout_summary(r["layouts"])
    out["playback"] = {k: v for k, v in r["playback"].items() if k != "text"}
    out["year"] = _year_summary(r)
    out["figures_skipped"] = skipped
    out["stages"] = log
    out["elapsed_s"] = round(time.perf_counter() - t0, 3)
    return jsonable(out)


def _attribution(chain, out: Path):
    """What each family of parts costs (:meth:`lusee.chain.ModelChain.occluder_attribution`),
    at the trades' step; written to ``attribution.csv``."""
    step = chain.scenario["report.trade_step"]
    coarse = chain.with_overrides({"time.step": step}, "report.trade_step")
    frame = coarse.occluder_attribution()
    write_table(frame, out / "attribution.csv")
    groups = coarse.occluder_attribution_by_group()
    write_table(groups, out / "attribution_groups.csv")
    cells = coarse.occluder_shares()
    write_table(cells, out / "attribution_cells.csv")
    return {"families": frame, "groups": groups, "cells": cells}


def _attribution_section(s: dict[str, Any]) -> list[str]:
    """The report's attribution section: per part family and panel, the sunlight it blocks
    (alone, and its share of the whole) and the electrical energy it costs (alone, and at
    the margin), with how overlaps are shared."""
    from lusee_sim.shadow_loss import OVERLAP_RULE

    rows = s.get("attribution_by_group")
    if not rows:
        return []
    angles = sorted({r["turntable_deg"] for r in rows})
    lines = [
        "## Shadow cost by part",
        "",
        f"Per part family and panel at turntable {', '.join(f'{a:g}' for a in angles)} deg "
        f"(the scenario's angle), at `report.trade_step` ({s.get('attribution_step', '')}): "
        "sunlight blocked and electrical energy lost, as fractions of the panel's unshaded "
        "sunlight and electrical energy. Sunlight: "
        f"{OVERLAP_RULE}, so the shares add up to the sunlight blocked. Electrical: alone "
        "(only that family present) and at the margin (what removing it with all the "
        "others present gains); where shadows overlap, the costs alone add up to more than "
        "the whole and the margins to less. Per string: `attribution_groups.csv`; per "
        "cell: `attribution_cells.csv`.",
        "",
        "| turntable | family | panel | sunlight blocked alone | share of sunlight blocked "
        "| electrical alone | electrical at the margin |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        if r["level"] not in ("all", "panel") or (
            r["sunlight_alone"] == 0 and abs(r["electrical_alone"]) < 1e-6
        ):
            continue
        lines.append(
            f"| {r['turntable_deg']:g} deg | {r['family']} | {r['group']} | "
            f"{r['sunlight_alone']:.2%} | {r['sunlight_share']:.2%} | "
            f"{r['electrical_alone']:.2%} | {r['electrical_marginal']:.2%} |"
        )
    return [*lines, ""]


def _attribution_rows(rows: Any) -> list[tuple[str, str]]:
    """Report rows: the three costliest part families, electrical cost alone and at the
    margin, beside the sunlight they block."""
    if not isinstance(rows, list):
        return [("Shadow cost by part", f"skipped: {rows.get('skipped', '')}")] if rows else []
    fams = [r for r in rows if r["family"] not in ("all", "overlap")][:3]
    return [
        (
            f"Shadow cost of the {r['family']} ({r['parts']})",
            f"{r['electrical_alone']:.2%} of the energy alone, "
            f"{r['electrical_marginal']:.2%} at the margin; "
            f"blocks {r['sunlight_alone']:.2%} of the sunlight",
        )
        for r in fams
    ]


def _margins(scenario, cl, power, days) -> dict[str, Any]:
    """Battery and daylight margins (:mod:`lusee_sim.margins`), or why they are missing."""
    from lusee_sim.loads import constant_loads
    from lusee_sim.margins import battery_margins, daylight_margins

    from lusee.params import battery_parameters

    out: dict[str, Any] = {}
    if isinstance(cl, dict):
        out["battery"] = cl
    else:
        out["battery"] = battery_margins(cl, battery_parameters(scenario))
    if len(days):
        day_load = constant_loads(scenario["loads.margin"], scenario["loads.component_power_W"])
        out["daylight"] = daylight_margins(
            power, days["sunrise_utc"].iloc[0], days["sunset_utc"].iloc[0], day_load["day_load_W"]
        )
    else:
        out["daylight"] = {"skipped": "no complete lunar day in the window"}
    return out


def _margin_rows(m: dict[str, Any]) -> list[tuple[str, str]]:
    """Report rows of the margins."""
    rows: list[tuple[str, str]] = []
    b = m.get("battery", {})
    if "night_energy_needed_Wh" in b:
        rows += [
            (
                "Battery: night energy for continuous science vs usable above the floor",
                f"{b['night_energy_needed_Wh']:.0f} Wh needed, {b['usable_energy_Wh']:.0f} Wh "
                f"usable: {b['shortfall_Wh']:.0f} Wh short"
                if b["shortfall_Wh"] > 0
                else f"{b['night_energy_needed_Wh']:.0f} Wh needed, "
                f"{b['usable_energy_Wh']:.0f} Wh usable: it fits",
            ),
            (
                "Battery nameplate for continuous night science",
                f"{b['nameplate_for_continuous_science_Wh'] / 1e3:.1f} kWh",
            ),
            (
                "Constant loads over the window: unserved, spilled, hours at full charge",
                f"{b['unserved_Wh']:.0f} Wh, {b['spilled_Wh'] / 1e3:.1f} kWh, "
                f"{b['full_charge_h']:.0f} h",
            ),
        ]
    d = m.get("daylight", {})
    if "dawn_power_W" in d:
        rows += [
            (
                "PV power after sunrise (1 / 6 / 24 h)",
                " / ".join(_num(v, ".1f") for v in d["dawn_power_W"].values()) + " W",
            ),
            (
                "PV power before sunset (1 / 6 / 24 h)",
                " / ".join(_num(v, ".1f") for v in d["dusk_power_W"].values()) + " W",
            ),
            (
                f"First hour the PV covers the day load ({d['day_load_W']:.1f} W)",
                _num(d["first_covering_h"], ".2f") + " h after sunrise",
            ),
        ]
    return rows


def _conops_rows(c: dict[str, Any], plan: dict[str, Any]) -> list[tuple[str, str]]:
    """Report rows of a ConOps summary."""
    rows = [
        ("ConOps cycles", f"{c['cycles']} from {c['start_utc']} ({c['table_source']} table)"),
        (
            "Night spectrometer duty (planned)",
            _num(plan.get("night_duty"), ".1%")
            + f" (first night {_num(plan.get('first_night_duty'), '.1%')})",
        ),
        ("Science hours per night", ", ".join(f"{h:.1f}" for h in c["science_h_per_night"])),
        ("SOC at dawn", ", ".join(f"{x:.1%}" for x in c["dawn_soc"])),
        ("Minimum SOC", f"{c['min_soc']:.1%}"),
        (
            "Data returned / produced",
            f"{c['data_returned_GB']:.2f} / {c['data_produced_GB']:.2f} GB",
        ),
        (
            "Hours at full charge per day",
            ", ".join(f"{h:.1f}" for h in c["full_charge_h_per_day"]),
        ),
        (
            "Enclosure temperature",
            f"{c['min_temperature_C']:.1f} to {c['max_temperature_C']:.1f} C",
        ),
        (
            "Safe-mode entries (hours)",
            f"{c['safe_mode_entries']} ({c['safe_mode_h']:.1f} h)",
        ),
        (
            "PV used / available",
            f"{c['pv_used_Wh'] / 1e3:.2f} / {c['pv_available_Wh'] / 1e3:.2f} kWh",
        ),
        (
            "Battery "
            + (
                "(its own thermal node)"
                if c.get("battery_thermal_node")
                else "(at the enclosure temperature)"
            )
            + " outside "
            f"{c['battery_range_C'][0]:g}..{c['battery_range_C'][1]:g} C",
            f"{c['battery_out_of_range_h']:.1f} h",
        ),
    ]
    rows += _year_rows(c, plan)
    rows += [("Planner note", n) for n in plan.get("notes", [])]
    return rows


def _year_rows(c: dict[str, Any], plan: dict[str, Any]) -> list[tuple[str, str]]:
    """Report rows of the year plan: science hours, data returned, the worst cycle."""
    rows = []
    if plan.get("method") == "mission":
        rows.append(
            (
                "Mission plan",
                f"{c['cycles']} cycles planned at once (LP), "
                f"{plan.get('iterations', 0)} verifying run(s); plan objective "
                + _num(plan.get("objective_GB"), ".2f")
                + " GB",
            )
        )
    if "science_h" in c:
        rows.append(
            (
                "Science hours over the run",
                f"{c['science_h']:.0f} h ({c['night_science_h']:.0f} h at night)",
            )
        )
    w = c.get("worst_cycle")
    if w:
        rows.append(
            (
                "Worst cycle (least data returned)",
                f"cycle {w['cycle']} from {w['start_utc']}: {w['data_returned_GB']:.2f} GB "
                f"returned, {w['night_science_h']:.0f} h night science, dawn SOC "
                f"{w['dawn_soc']:.1%} ({w['why']})",
            )
        )
    low = [r for r in c.get("battery_out_of_range", []) if r["reason"] == "below_min"]
    if c.get("battery_thermal_node"):
        rows.append(
            (
                "Battery node (heater on a thermostat)",
                f"{c['min_battery_temperature_C']:.1f} to {c['max_battery_temperature_C']:.1f}"
                f" C, heater {c['heater_Wh']:.0f} Wh; below the minimum "
                f"{sum(r['hours'] for r in low):.1f} h",
            )
        )
    return rows


def _report(summary: dict[str, Any], out: Path) -> str:
    s = summary
    p = s["power"]
    rows = [
        (
            "Electrical energy lost to shadow (against the same cells unshaded)",
            f"{s['shading']['electrical_loss']['all']:.1%}: "
            + ", ".join(
                f"{k} {v:.1%}" for k, v in s["shading"]["electrical_loss"]["panel"].items()
            ),
        ),
        (
            "Electrical loss per string",
            ", ".join(
                f"{k} {v:.1%}" for k, v in s["shading"]["electrical_loss"]["string"].items()
            ),
        ),
        (
            "Sunlight blocked by shadows (direct beam, energy-weighted)",
            f"{s['shading']['sunlight_blocked']['all']:.2%}: "
            + ", ".join(f"{k} {v:.2%}" for k, v in s["shading"]["shadow_loss_fraction"].items()),
        ),
        ("PV area", ", ".join(f"{k} {v:.3f} m2" for k, v in s["pv_area_m2"].items())),
        ("PV energy over the window", f"{p['energy_window_Wh'] / 1e3:.2f} kWh"),
        ("Peak PV power", f"{p['peak_W']:.1f} W"),
        *_window_rows(p.get("converter_window")),
    ]
    for d in p["lunar_days"]:
        total = d.get("total_Wh", d.get("energy_total_Wh"))
        if total is not None:
            rows.append(
                (f"Lunar day from {str(d.get('sunrise_utc', ''))[:16]}", f"{total / 1e3:.2f} kWh")
            )
    change = p["misaligned_energy_change"]
    att = ", ".join(f"{a:+g}" for a in p["misaligned_attitude_deg"])
    rows.append((f"Misaligned ({att} deg) energy change", _num(change, "+.1%")))
    cl = s["constant_loads"]
    if "skipped" in cl:
        rows.append(("Constant loads", f"skipped: {cl['skipped']}"))
    else:
        rows += [
            ("Night load at the bus (margin incl.)", f"{cl['night_load_W']:.2f} W"),
            ("Battery draw at night", f"{cl['battery_draw_W']:.2f} W"),
            ("Night length", f"{cl['night_length_h']:.1f} h"),
            (
                f"Runtime to {cl['min_soc']:.0%} SOC",
                f"{cl['runtime_h_to_min_soc']:.1f} h (continuous night science "
                + ("possible)" if cl["continuous_night_feasible"] else "NOT possible)"),
            ),
            ("Daytime recharge to full", _num(cl.get("recharge_h"), ".1f") + " h"),
        ]
    rows += _margin_rows(s.get("margins", {}))
    rows += _attribution_rows(s.get("attribution", {}))
    c = s["conops"]
    plan = c.get("plan") or {}
    if "skipped" in c:
        rows.append(("ConOps", f"skipped: {c['skipped']}"))
    else:
        rows += _conops_rows(c, plan)
    if "skipped" in s["trades"]:
        rows.append(("Trades", f"skipped: {s['trades']['skipped']}"))
    for name, t in s["trades"].items():
        if isinstance(t, dict) and "preferred_case" in t:
            floor = t["preferred_min_power_W"]
            if t["preferred_case"] is None:
                pick = f"none keeps dawn and dusk power at {floor:.1f} W or more"
            else:
                pick = (
                    f"{t['preferred_case']} ({t['preferred_energy_day_Wh'] / 1e3:.2f} kWh per "
                    f"lunar day)"
                )
            rows.append(
                (f"Trade {name}: most energy with dawn and dusk power >= {floor:.1f} W", pick)
            )
        if isinstance(t, dict) and "max_energy_case" in t:
            best = f"{t['max_energy_case']} ({t['max_energy_day_Wh'] / 1e3:.2f} kWh per lunar day)"
            rows.append((f"Trade {name}: most energy (dawn and dusk ignored)", best))
    lines = [
        f"# LuSEE-Night study: {s['scenario']}",
        "",
        f"lusee {s['lusee_version']}; scenario: {s['scenario_source']}; window "
        f"{s['window']['start_utc']} to {s['window']['stop_utc']} UTC at {s['window']['step']} "
        f"({s['window']['n_steps']} steps); site {s['site']['lat_deg']} deg, "
        f"{s['site']['lon_deg']} deg E.",
        "",
        *_year_section(s, out),
        "## Summary",
        "",
        "| quantity | value |",
        "| --- | --- |",
        *(f"| {a} | {b} |" for a, b in rows),
        "",
        *_attribution_section(s),
        "## Figures",
        "",
    ]
    for name, caption in FIGURES.items():
        if name in s["figures_skipped"]:
            lines += [f"*{caption}: skipped ({s['figures_skipped'][name]}).*", ""]
        elif (out / "figures" / name).exists():
            lines += [f"![{caption}](figures/{name})", "", f"*{caption}.*", ""]
    lines += _layout_section(s, out)
    pb = s["playback"]
    lines += ["## Playback", ""]
    if "skipped" in pb:
        lines.append(f"Skipped ({pb['skipped']}).")
    else:
        lines.append(
            "`playback.rrd`: open with `rerun playback.rrd` (3D views of the shadows over the "
            "window beside power, SOC, mode, data and temperature; docs/playback.md)."
        )
        from lusee_viz.playback_view import report_lines

        lines += report_lines(pb.get("screenshots"))
    lines += [
        "",
        "## Stages",
        "",
        "| stage | status | seconds |",
        "| --- | --- | --- |",
        *(
            f"| {e['stage']} | {e['status']}"
            + (f" ({e['note']})" if e.get("note") else "")
            + f" | {e['seconds']:.2f} |"
            for e in s["stages"]
        ),
        "",
        "Files: `report.md`, `summary.json`, "
        + ", ".join(f"`{f}`" for f in s.get("files", []) if not f.startswith("figures/"))
        + ", and the figures in `figures/`.",
        "",
        *_assumptions_section(s),
    ]
    return "\n".join(lines)


def _run_stages(scenario, cache: StageCache) -> tuple[dict[str, Any], dict[str, str]]:
    """Every stage through ``cache``, writing into its staging area."""
    from lusee.chain import ModelChain

    out = cache.staging
    chain = ModelChain(scenario, use_cache=cache.reuse)
    keys: dict[str, str] = {}

    def key(name: str, *upstream: str) -> str:
        keys[name] = stage_key(scenario, STAGES[name], [keys[u] for u in upstream], stage=name)
        return keys[name]

    r: dict[str, Any] = {}
    # the sun first: a window outside the kernels fails before anything is written
    r["sun"] = cache.run("sun", key("sun"), lambda: _sun(chain, out))
    r["geometry"] = cache.run("geometry", key("geometry"), lambda: _geometry(chain, out))
    r["shading"] = cache.run("shading", key("shading"), lambda: _shading(chain, out))
    chain.results.shading, chain.results.shading_info = r["shading"]
    r["power"] = cache.run(
        "power", key("power", "shading"), lambda: _power(chain, out, "power", losses=True)
    )
    chain.results.power = r["power"][0]
    r["misaligned"] = cache.run(
        "misaligned", key("misaligned", "power"), lambda: _misaligned(chain, out)
    )
    r["constant_loads"] = cache.run(
        "constant_loads", key("constant_loads", "power"), lambda: _constant_loads(chain, out)
    )
    r["conops"] = cache.run("conops", key("conops", "power"), lambda: _conops(chain, out))
    r["trades"] = cache.run("trades", key("trades", "power"), lambda: _trades(chain, out))
    r["layouts"] = cache.run("layouts", key("layouts", "power"), lambda: _layouts(chain, out))
    r["attribution"] = cache.run(
        "attribution", key("attribution", "power"), lambda: _attribution(chain, out)
    )
    upstream = ("sun", "shading", "power", "misaligned", "constant_loads", "conops")
    upstream += ("trades", "layouts", "attribution")
    skipped = cache.run("figures", key("figures", *upstream), lambda: _figures(chain, out, r))
    r["year"] = cache.run(
        "year", key("year"), lambda: _year(chain, out, progress=cache.progress is not None)
    )
    r["playback"] = cache.run(
        "playback",
        key("playback", "conops", "shading"),
        lambda: _playback(chain, out, r["conops"]),
    )
    return r, skipped


def run_study(
    scenario,
    out_dir: str | Path,
    *,
    progress: bool = True,
    started: float | None = None,
    use_cache: bool = True,
) -> dict[str, Any]:
    """Run every stage on a scenario into ``out_dir`` (see the module docstring).

    Parameters
    ----------
    scenario : lusee.scenario.Scenario
        What to run.
    out_dir : str or pathlib.Path
        The output directory (and its stage cache).
    progress : bool
        Report progress on stderr (:func:`lusee.console.progress_bar`).
    started : float, optional
        ``time.perf_counter()`` when the caller started, so the reported
        ``elapsed_s`` includes what came before (the command line passes its own
        start: imports and the scenario's loading count). Default: now.
    use_cache : bool
        False: recompute every stage and the shading (neither the stage cache in
        ``out_dir`` nor the result cache is read; both are written).

    Returns
    -------
    dict
        ``summary`` (what ``summary.json`` holds), ``text`` (printable) and
        ``stages`` (name, ran or cached, seconds).
    """
    from lusee.chain import progress_bar
    from lusee.pipeline import format_events, format_geometry

    t0 = time.perf_counter() if started is None else float(started)
    out = Path(out_dir)
    with StageCache(out, reuse=use_cache) as cache:
        bar = progress_bar(len(STAGES), "lusee run", unit="stage") if progress else None
        cache.progress = bar
        try:
            r, skipped = _run_stages(scenario, cache)
        finally:
            if bar is not None:
                bar.close()
        work = cache.staging
        summary = _summary(scenario, r, cache.log, skipped, t0)
        written = {f for name in STAGES for f in cache.manifest[name]["outputs"]}
        summary["files"] = sorted(f for f in written if (work / f).is_file())
        if cache.notes:
            summary["notes"] = list(cache.notes)
        assumed = _assumptions(scenario, work)
        summary["assumptions"] = assumed
        write_text_atomic(work / "summary.json", json.dumps(summary, indent=2) + "\n")
        write_text_atomic(work / "report.md", _report(summary, work))
        cache.commit([*summary["files"], "summary.json", "report.md", *assumed["files"]])
    ran = [e["stage"] for e in cache.log if e["status"] != "cached"]
    cached = [e["stage"] for e in cache.log if e["status"] == "cached"]
    text = "\n".join(
        [
            *(f"note: {n}" for n in cache.notes),
            format_geometry(r["geometry"]),
            "",
            format_events(r["sun"][1]),
            "",
            *_year_text(summary),
            _report_text(summary),
            "",
            f"stages run: {', '.join(ran) or 'none'}; "
            f"from the cache: {', '.join(cached) or 'none'}",
            f"wrote report.md, summary.json, figures/ and the stage outputs to {out} in "
            f"{summary['elapsed_s']:.1f} s",
        ]
    )
    return {"summary": summary, "text": text, "stages": cache.log}


def _assumptions(scenario, work: Path) -> dict[str, Any]:
    """``assumptions.csv`` and ``.json`` (:mod:`lusee.assumptions`) in the staging area;
    the table's rows and files for the summary."""
    from lusee.assumptions import assumptions_table, write_assumptions

    table = assumptions_table(scenario)
    files = write_assumptions(table, work)
    return {
        "files": [f.name for f in files],
        "rows": jsonable(table.to_dict("records")),
    }


def _assumptions_section(s: dict[str, Any]) -> list[str]:
    """The report's assumptions: every value and model choice with its source, and the
    inputs with their SHA-256 (``assumptions.csv``)."""
    a = s.get("assumptions")
    if not a:
        return []

    def cell(x: Any) -> str:
        return str(x).replace("|", "\\|")

    lines = [
        "## Assumptions",
        "",
        "Every value and model choice the numbers depend on (`assumptions.csv`, "
        "`assumptions.json`): its source (the scenario, an override, or the default) and, "
        "for a default, the model field or constant it comes from; then the layout, the "
        "assembly and every input file with its SHA-256.",
        "",
        "| category | name | value | unit | source | origin |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in a["rows"]:
        value = cell(r["value"])
        if len(value) > 70:
            value = value[:67] + "..."
        lines.append(
            f"| {r['category']} | `{r['name']}` | {value} | {cell(r['unit'])} | "
            f"{cell(r['source'])} | {cell(r['origin'])} |"
        )
    return [*lines, ""]


def _report_text(s: dict[str, Any]) -> str:
    """The report's summary table as plain text."""
    md = _report(s, Path("."))
    start = md.index("| quantity | value |")
    end = md.index("\n## ", start)
    rows = [r.strip("| ").split(" | ") for r in md[start:end].strip().splitlines()[2:]]
    width = max(len(a) for a, _ in rows)
    return "\n".join(f"{a:<{width}}  {b}" for a, b in rows)
