"""The model chain: one scenario, sun -> geometry -> shading -> irradiance -> PV temperature
-> cell/string/panel power -> battery -> ConOps, every intermediate kept.

In the manner of pvlib's ``ModelChain``: build it once from a scenario, ask
for any result, and it computes what that result needs, once, keeping every
intermediate in one :class:`ChainResults` (units in the names). It can be
entered mid-way: from a shading table (:meth:`ModelChain.from_shading`), from
a body-frame sun CSV (the scenario's ``shading.sun_csv``), or from a PV power
series (:meth:`ModelChain.from_power`). Every command, the study, the
playback, the constant-load analysis, the ConOps and every trade case run
through it; none re-derives an upstream result.

Example
-------
>>> from lusee.chain import ModelChain
>>> chain = ModelChain()  # the built-in default scenario
>>> power = chain.power  # sun, shading, irradiance, temperature, then power
>>> chain.results.shading.n_steps == power.total_power_W.size
True
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lusee_geom import __version__
from lusee_geom.errors import InputError

__all__ = [
    "ChainResults",
    "ModelChain",
    "SunInput",
    "lunar_day_window",
    "progress_bar",
    "read_sun_csv",
]

_log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------
# Sun input
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SunInput:
    """Sun directions for a shading run, from the ephemeris or from a file.

    Attributes
    ----------
    index_name : str
        ``"time_utc"`` (ephemeris) or ``"step"`` (rows of a sun CSV).
    index : (n_t,) datetime64[ns] or int64
    sun_body : (n_t, 3) float
        Unit vectors to the sun in the lander body frame.
    disk_fraction : (n_t,) float
        Fraction of the solar disk above the horizon (1 for a sun CSV).
    distance_au : (n_t,) float [au]
    angular_radius_deg : (n_t,) float [deg]
    source : str
        ``"ephemeris"`` or the CSV path.
    position : lusee_geom.sun.SunPosition or None
        The site-frame sun (ephemeris only): altitude, azimuth, ENU vector.
    """

    index_name: str
    index: np.ndarray
    sun_body: np.ndarray
    disk_fraction: np.ndarray
    distance_au: np.ndarray
    angular_radius_deg: np.ndarray
    source: str
    position: Any = None


def read_sun_csv(path) -> SunInput:
    """Body-frame sun directions from a CSV with columns ``az_deg,el_deg`` (one row per step).

    Raises
    ------
    InputError
        Missing file or column, non-numeric values, azimuth outside
        [-360, 360] or elevation outside [-90, 90] (naming the row).
    """
    from lusee_geom.constants import SUN_ANGULAR_RADIUS_1AU_DEG
    from lusee_geom.fileio import read_csv_columns
    from lusee_geom.frames import vector_from_az_el

    cols = read_csv_columns(
        path, {"az_deg": (-360.0, 360.0), "el_deg": (-90.0, 90.0)}, what="sun directions"
    )
    n = len(cols["az_deg"])
    return SunInput(
        index_name="step",
        index=np.arange(n, dtype=np.int64),
        sun_body=vector_from_az_el(cols["az_deg"], cols["el_deg"]),
        disk_fraction=np.ones(n),
        distance_au=np.ones(n),
        angular_radius_deg=np.full(n, SUN_ANGULAR_RADIUS_1AU_DEG),
        source=str(path),
    )


def progress_bar(total: int, desc: str, unit: str = "step"):
    """Progress on stderr: a bar on a terminal, log lines otherwise
    (:func:`lusee.console.progress_bar`)."""
    from lusee.console import progress_bar as _bar

    return _bar(total, desc, unit)


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


@dataclass
class ChainResults:
    """Every intermediate of one run of the chain (None until computed).

    Attributes
    ----------
    sun : SunInput
        Body-frame sun directions, disk fraction and distance per step.
    shading : lusee_geom.tables.ShadingTable
        Lit fraction and incidence per step and cell.
    shading_info : dict
        ``cache_hit``, ``elapsed_s``, ``rays_traced``, ``rays_brute_force``.
    pv_temperature_C : (n_t,) float [C]
        PV temperature per step (the surface model, a user table, or fixed).
    power : lusee_sim.power.PowerResult
        Per-cell irradiance [W m-2], per-string operating points, per-panel
        and total power [W].
    constant_loads : lusee_sim.constant_loads.ConstantLoadRun
        The paper's constant-load battery analysis.
    conops : lusee_sim.conops.ConOpsResult
        Operations over lunar cycles: modes, SOC, data, temperature.
    """

    sun: SunInput | None = None
    shading: Any = None
    shading_info: dict[str, Any] = field(default_factory=dict)
    pv_temperature_C: np.ndarray | None = None
    power: Any = None
    constant_loads: Any = None
    conops: Any = None

    @property
    def irradiance_W_m2(self) -> np.ndarray | None:
        """(n_t, n_cells) plane-of-array direct irradiance per cell [W m-2]."""
        return None if self.power is None else self.power.irradiance_W_m2

    def save(self, directory: str | Path, stem: str = "", suffix: str = ".parquet") -> dict:
        """Write every computed result into ``directory`` (file names as the study's).

        Returns
        -------
        dict
            Result name -> {table name -> Path}.
        """
        from lusee_geom.table_io import write_shading_table

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        pre = f"{stem}." if stem else ""
        out: dict[str, Any] = {}
        if self.shading is not None:
            out["shading"] = {
                "table": write_shading_table(self.shading, d / f"{pre}shading{suffix}")
            }
        if self.power is not None:
            out["power"] = self.power.save(d, f"{pre}power", suffix)
        if self.constant_loads is not None:
            out["constant_loads"] = self.constant_loads.save(d, f"{pre}soc", suffix)
        if self.conops is not None:
            out["conops"] = self.conops.save(d, f"{pre}conops", suffix)
        return out


# --------------------------------------------------------------------------------------
# The chain
# --------------------------------------------------------------------------------------


class ModelChain:
    """The scenario-to-results chain.

    Parameters
    ----------
    scenario : lusee.scenario.Scenario, str, path or None
        A validated scenario, a scenario file, or None for the built-in default.
    use_cache : bool
        Read the result cache for the shading (a fresh result is always stored).
    progress : bool
        Progress bars on stderr for the long stages.
    results : ChainResults, optional
        Results already known (entering the chain mid-way).

    Attributes
    ----------
    scenario : lusee.scenario.Scenario
    results : ChainResults
    """

    def __init__(
        self,
        scenario: Any = None,
        *,
        use_cache: bool = True,
        progress: bool = False,
        results: ChainResults | None = None,
    ) -> None:
        from lusee.scenario import Scenario, load_scenario

        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.use_cache = use_cache
        self.progress = progress
        self.results = results or ChainResults()
        self._assembly = None
        self._layout = None
        self._pv_config = None
        self._families: Any = None

    # ---- entry points ------------------------------------------------------------------

    @classmethod
    def from_shading(cls, scenario: Any, table, *, layout=None, **kwargs: Any) -> ModelChain:
        """A chain entered at the shading table (power and what follows from ``table``).

        ``layout`` is the scenario's layout when the caller has it built already.

        Raises
        ------
        InputError
            The table's cells do not match the scenario's layout.
        """
        chain = cls(scenario, **kwargs)
        chain._layout = layout
        table.check_matches(chain.layout)
        chain.results.shading = table
        chain.results.shading_info = {"cache_hit": False, "source": "given"}
        return chain

    @classmethod
    def from_power(cls, scenario: Any, power, **kwargs: Any) -> ModelChain:
        """A chain entered at the PV power (battery and ConOps from ``power``)."""
        chain = cls(scenario, **kwargs)
        chain.results.power = power
        return chain

    def with_overrides(self, overrides: dict[str, Any], source: str = "override") -> ModelChain:
        """A new chain on the scenario with ``overrides`` (nothing computed carried over)."""
        return ModelChain(
            self.scenario.with_overrides(overrides, source=source),
            use_cache=self.use_cache,
            progress=self.progress,
        )

    def _derived(self, scenario: Any = None, results: ChainResults | None = None) -> ModelChain:
        """A chain on the same geometry (assembly and layout as built here)."""
        chain = ModelChain(
            scenario if scenario is not None else self.scenario,
            use_cache=self.use_cache,
            progress=self.progress,
            results=results,
        )
        chain._assembly, chain._layout = self._assembly, self._layout
        return chain

    def with_pv(self, overrides: dict[str, Any], source: str = "pv variant") -> ModelChain:
        """A chain with other ``pv.*`` settings on this chain's sun and shading (and PV
        temperature, unless a setting it depends on changes,
        :func:`lusee_sim.power.temperature_inputs`): a PV variant computes only the power
        again.

        Raises
        ------
        InputError
            A key outside ``pv``.
        """
        bad = [k for k in overrides if not k.startswith("pv.")]
        if bad:
            raise InputError(f"expected only pv.* keys, got {bad[0]!r}", field=bad[0])
        from lusee_sim.power import temperature_inputs

        chain = self._derived(
            self.scenario.with_overrides(overrides, source=source),
            ChainResults(
                sun=self.results.sun,
                shading=self.shading,
                shading_info=dict(self.results.shading_info),
            ),
        )
        if temperature_inputs(chain.pv_config) == temperature_inputs(self.pv_config):
            chain.results.pv_temperature_C = self.results.pv_temperature_C
        return chain

    def unshaded(self) -> ModelChain:
        """The same chain with every cell fully lit (``lit_fraction = 1``): the reference
        for the electrical loss to shadow. Sun and incidence are shared; so is the PV
        temperature unless it depends on the irradiance (the ``panel`` model: an
        unshaded panel runs warmer)."""
        from lusee_sim.power import temperature_depends_on_irradiance

        table = self.shading
        return self._derived(
            results=ChainResults(
                sun=self.results.sun,
                shading=table.replace(lit_fraction=np.ones_like(table.lit_fraction)),
                shading_info={"cache_hit": False, "source": "unshaded reference"},
                pv_temperature_C=(
                    None
                    if temperature_depends_on_irradiance(self.pv_config)
                    else self.results.pv_temperature_C
                ),
            )
        )

    # ---- geometry ----------------------------------------------------------------------

    @property
    def assembly(self):
        """The scenario's assembly (loaded once)."""
        if self._assembly is None:
            self._assembly = self.scenario.assembly()
        return self._assembly

    @property
    def layout(self):
        """The scenario's PV layout (built once)."""
        if self._layout is None:
            self._layout = self.scenario.layout()
        return self._layout

    # ---- sun ---------------------------------------------------------------------------

    @property
    def sun(self) -> SunInput:
        """The sun in the body frame: the scenario's ``shading.sun_csv``, else the ephemeris
        over its window turned into the body frame by its attitude."""
        if self.results.sun is None:
            sc = self.scenario
            if sc["shading.sun_csv"]:
                self.results.sun = read_sun_csv(sc.resolve_path(sc["shading.sun_csv"]))
            else:
                from lusee_geom.frames import body_from_enu
                from lusee_geom.sun import sun_position

                pos = sun_position(sc.times(), sc.site())
                self.results.sun = SunInput(
                    index_name="time_utc",
                    index=pos.time_utc,
                    sun_body=body_from_enu(pos.enu, **sc.attitude()),
                    disk_fraction=pos.disk_fraction,
                    distance_au=pos.distance_au,
                    angular_radius_deg=pos.angular_radius_deg,
                    source="ephemeris",
                    position=pos,
                )
        return self.results.sun

    def sun_track(self) -> pd.DataFrame:
        """The site-frame sun track (``time_utc, sun_alt_deg, sun_az_deg, sun_e, sun_n,
        sun_u, distance_au, disk_fraction``), from the chain's ephemeris sun.

        Raises
        ------
        InputError
            The chain's sun is a body-frame CSV (no site track).
        """
        pos = self.sun.position
        if pos is None:
            raise InputError("a body-frame sun CSV has no site track", field="shading.sun_csv")
        return pos.to_frame()

    def sun_events(self) -> pd.DataFrame:
        """Sunrise, sunset, first/last light and noon in the window
        (``event, time_utc, sun_az_deg``)."""
        from lusee_geom.sun import sun_events

        sc = self.scenario
        return sun_events(sc["time.start"], sc["time.stop"], sc.site())

    # ---- shading -----------------------------------------------------------------------

    @property
    def shading(self):
        """The shading table of the layout under the chain's sun (cached by content)."""
        if self.results.shading is None:
            self.results.shading, self.results.shading_info = self._shade()
        return self.results.shading

    def _shade(self):
        from lusee_geom.cache import ResultCache, content_key
        from lusee_geom.frames import az_el_from_vector
        from lusee_geom.shading import ShadowScene, compute_shading, engine_source_digest
        from lusee_geom.tables import CellMasks, ShadingTable

        t0 = time.perf_counter()
        sc = self.scenario
        assembly, layout, sun = self.assembly, self.layout, self.sun
        method = sc["shading.method"]
        sun_disk = sc["shading.sun_disk"]
        resolution = sc["shading.resolution_mm"] if method == "rays" else None
        turntable = sc["assembly.turntable_deg"]
        geometry_hash = assembly.content_hash()
        layout_hash = layout.content_hash()
        key = content_key(
            kind="shading",
            geometry=geometry_hash,
            layout=layout_hash,
            turntable_deg=turntable,
            sun_body=sun.sun_body,
            angular_radius_deg=sun.angular_radius_deg if sun_disk == "disk" else None,
            method=method,
            resolution_mm=resolution,
            sun_disk=sun_disk,
            backend=sc["shading.backend"] if method == "rays" else None,
            through_holes=sc["shading.through_holes"] if method in ("auto", "sampled") else None,
            code=engine_source_digest(),
        )
        cache = ResultCache()
        hit = cache.get(key, "shading") if self.use_cache else None
        if hit is not None:
            _log.info(
                "shadows: %d steps from the result cache %s", len(sun.index), cache.directory
            )
        info = {"cache_hit": hit is not None, "rays_traced": 0, "rays_brute_force": 0}
        if hit is not None:
            lit, cos_inc = hit["lit_fraction"], hit["cos_incidence"]
            used = str(hit["method_used"]) if "method_used" in hit else method
            masks = None
            if "mask_packed" in hit:
                masks = CellMasks(
                    shapes=hit["mask_shapes"],
                    offsets=hit["mask_offsets"],
                    packed=hit["mask_packed"],
                    resolution_mm=float(resolution),
                )
        else:
            scene = ShadowScene.from_assembly(assembly, layout, turntable)
            buried = scene.buried_cells()
            if buried:
                first = buried[0]
                raise InputError(
                    f"{len(buried)} cell(s) lie inside a solid part, e.g. {first['cell_id']} "
                    f"under {first['part']} ({first['fraction']:.0%} of its area); move the "
                    "cells or the part (lusee geometry lists them all)",
                    source=sc.source_label,
                    field="layout",
                )
            bar = progress_bar(len(sun.index), f"shadows ({method})") if self.progress else None
            try:
                result = compute_shading(
                    scene,
                    sun.sun_body,
                    method=method,
                    resolution_mm=sc["shading.resolution_mm"],
                    sun_disk=sun_disk,
                    angular_radius_deg=sun.angular_radius_deg,
                    backend=sc["shading.backend"],
                    through_holes=sc["shading.through_holes"],
                    progress=bar.update if bar is not None else None,
                )
            finally:
                if bar is not None:
                    bar.close()
            lit, cos_inc, masks = result.lit_fraction, result.cos_incidence, result.masks
            used = result.method
            _log.debug(
                "shadows: %d steps x %d cells by %s (%s)",
                len(sun.index), layout.n_cells, used, result.info.get("reason", "requested"),
            )  # fmt: skip
            info["rays_traced"] = result.rays_traced
            info["rays_brute_force"] = result.rays_brute_force
            info["method_reason"] = result.info.get("reason", "")
            arrays = {"lit_fraction": lit, "cos_incidence": cos_inc, "method_used": np.array(used)}
            if masks is not None:
                arrays.update(
                    mask_shapes=masks.shapes, mask_offsets=masks.offsets, mask_packed=masks.packed
                )
            cache.put(key, "shading", arrays)
        az, el = az_el_from_vector(sun.sun_body)
        metadata = {
            "lusee_version": __version__,
            "scenario": sc.name,
            "scenario_source": sc.source_label,
            "geometry_hash": geometry_hash,
            "layout_hash": layout_hash,
            "sun_hash": content_key(sun_body=sun.sun_body, index=sun.index.astype("int64")),
            "sun_source": sun.source,
            "method": used,
            "method_requested": method,
            "resolution_mm": "" if resolution is None else f"{resolution:g}",
            "sun_disk": sun_disk,
            "turntable_deg": f"{turntable:g}",
            **{k: f"{v:g}" for k, v in sc.attitude().items()},
            "cache_key": key,
        }
        table = ShadingTable(
            index_name=sun.index_name,
            index=sun.index,
            cell_id=np.asarray(layout.cell_id),
            panel=np.asarray(layout.panel),
            string_id=np.asarray(layout.string_id),
            lit_fraction=lit,
            cos_incidence=cos_inc,
            disk_fraction=sun.disk_fraction,
            sun_az_deg=az,
            sun_el_deg=el,
            distance_au=sun.distance_au,
            metadata=metadata,
            masks=masks,
        )
        info["elapsed_s"] = time.perf_counter() - t0
        return table, info

    # ---- PV ----------------------------------------------------------------------------

    @property
    def pv_temperature_C(self) -> np.ndarray:
        """(n_t,) or (n_t, n_cells) PV temperature [C] by the scenario's
        ``pv.temperature_model`` (:func:`lusee_sim.power.pv_temperature_C`): each panel's
        energy balance on the chain's irradiance (``panel``, the default) or the
        regolith surface, from the chain's sun (no second ephemeris run) and, for the
        panel normals, the lander attitude.

        Raises
        ------
        InputError
            A step-indexed table (a body-frame sun CSV) has no times.
        """
        if self.results.pv_temperature_C is None:
            from lusee_sim.power import (
                cell_irradiance_W_m2,
                pv_temperature_C,
                temperature_depends_on_irradiance,
            )

            from lusee_geom.frames import enu_from_body

            config = self.pv_config
            sun = self.results.sun
            needs_irradiance = temperature_depends_on_irradiance(config)
            if needs_irradiance or self.results.shading is not None:
                table = self.shading.reordered_to(self.layout)
                index_name, index = table.index_name, table.index
            else:  # the regolith or a user table: the sun's times suffice
                index_name, index = self.sun.index_name, self.sun.index
            irradiance = cell_irradiance_W_m2(table, config) if needs_irradiance else None
            if index_name != "time_utc":
                raise InputError(
                    "a step-indexed shading table (from --sun-csv) has no times: give a fixed "
                    "temperature (--temperature-C)",
                    field="temperature_C",
                )
            same_grid = (
                sun is not None and sun.position is not None and np.array_equal(sun.index, index)
            )
            normal_enu = self.layout.normal @ enu_from_body(**self.scenario.attitude()).T
            self.results.pv_temperature_C = pv_temperature_C(
                index,
                self.layout,
                irradiance,
                config,
                self.scenario.site(),
                sun=sun.position if same_grid else None,
                normal_elevation_deg=np.degrees(np.arcsin(np.clip(normal_enu[:, 2], -1, 1))),
            )
        return self.results.pv_temperature_C

    @property
    def pv_config(self):
        """The PV model's settings (:class:`lusee_sim.power.PVConfig`)."""
        if self._pv_config is None:
            from lusee.params import pv_config

            self._pv_config = pv_config(self.scenario)
        return self._pv_config

    @property
    def power(self):
        """PV power per string, panel and in total (:class:`lusee_sim.power.PowerResult`)."""
        if self.results.power is None:
            self.results.power = self.run_power()
        return self.results.power

    def run_power(
        self,
        *,
        irradiance_W_m2: float | None = None,
        temperature_C: float | None = None,
        config=None,
    ):
        """The PV model on the chain's shading table, optionally with a fixed irradiance
        [W m-2] or temperature [C] or another :class:`lusee_sim.power.PVConfig`; the default
        call is :attr:`power`."""
        from lusee_sim.power import run_power

        table = self.shading
        temp = temperature_C if temperature_C is not None else self.pv_temperature_C
        return run_power(
            table,
            self.layout,
            config or self.pv_config,
            irradiance_W_m2=irradiance_W_m2,
            temperature_C=temp,
        )

    def shadow_losses(self) -> dict[str, dict[str, Any]]:
        """What shadows cost, per panel, per string and in total: the electrical energy
        against the same cells fully lit (:meth:`unshaded`), and the sunlight blocked
        (:func:`lusee_sim.shadow_loss.shadow_losses`)."""
        from lusee_sim.shadow_loss import shadow_losses

        return shadow_losses(self.shading, self.layout, self.power, self.unshaded().power)

    def with_parts(self, names: Any, source: str = "part subset") -> ModelChain:
        """The same chain with only the occluder parts ``names`` (sun shared; shading,
        power and what follows computed again)."""
        from lusee_geom.assembly import Assembly

        keep = set(names)
        asm = self.assembly
        parts = [p for p in asm.parts if p.name in keep]
        chain = self._derived(results=ChainResults(sun=self.results.sun))
        chain._assembly = Assembly(f"{asm.name} ({source})", parts, asm.source)
        return chain

    def occluder_attribution(self) -> pd.DataFrame:
        """What each family of occluder parts costs (monopoles, deployers, turntable,
        S-band, preamps, enclosure, user parts: the part name before its first ``_``
        or ``/``), alone and at the margin.

        For every family: the sunlight it blocks and the electrical energy it costs
        with only that family present (``alone``), and the difference its removal
        makes with all the others present (``marginal``), as fractions of the
        unshaded energy, per panel and in total. Where shadows overlap, the
        ``alone`` shares add up to more than the total and the ``marginal`` shares to
        less; the ``overlap`` row holds ``total - sum(marginal)``. A family that is
        the only one casts the whole loss.

        Returns
        -------
        pandas.DataFrame
            One row per family (largest electrical cost alone first) and the rows
            ``all`` and ``overlap``: ``family``, ``parts``, ``electrical_alone``,
            ``electrical_marginal``, ``sunlight_alone``, ``sunlight_marginal``
            (totals [-]), and ``electrical_alone_<panel>`` per panel.
        """
        from lusee_sim.shadow_loss import electrical_loss_fraction, sunlight_lost_fraction

        names = [p.name for p in self.assembly.parts]
        families, alone, without = self._family_chains()
        ref = self.unshaded().power

        def cost(chain: ModelChain) -> tuple[float, dict[str, float], float]:
            e = electrical_loss_fraction(chain.power, ref, "panel")
            total = electrical_loss_fraction(chain.power, ref, "all")["all"]
            sun = sunlight_lost_fraction(chain.shading, chain.layout, "all")["all"]
            return total, e, sun

        e_all, e_all_panel, s_all = cost(self)
        rows = []
        for fam, members in families.items():
            e_alone, e_alone_panel, s_alone = cost(alone[fam])
            if without[fam] is not None:
                e_wo, _, s_wo = cost(without[fam])
            else:
                e_wo, s_wo = 0.0, 0.0
            rows.append(
                {
                    "family": fam,
                    "parts": ", ".join(members),
                    "electrical_alone": e_alone,
                    "electrical_marginal": e_all - e_wo,
                    "sunlight_alone": s_alone,
                    "sunlight_marginal": s_all - s_wo,
                    **{f"electrical_alone_{k}": v for k, v in e_alone_panel.items()},
                }
            )
        frame = pd.DataFrame(rows).sort_values("electrical_alone", ascending=False)
        total = {
            "family": "all",
            "parts": ", ".join(names),
            "electrical_alone": e_all,
            "electrical_marginal": e_all,
            "sunlight_alone": s_all,
            "sunlight_marginal": s_all,
            **{f"electrical_alone_{k}": v for k, v in e_all_panel.items()},
        }
        overlap = {
            "family": "overlap",
            "parts": "",
            "electrical_marginal": e_all - frame["electrical_marginal"].sum(),
            "sunlight_marginal": s_all - frame["sunlight_marginal"].sum(),
        }
        return pd.concat([frame, pd.DataFrame([total, overlap])], ignore_index=True)

    def _family_chains(self) -> tuple[dict[str, list[str]], dict[str, Any], dict[str, Any]]:
        """The part families (name before the first ``_`` or ``/``), and for each the chain
        with only it and the chain without it (None when it is the only family); built
        once per chain and shared by the attribution methods."""
        if getattr(self, "_families", None) is None:
            names = [p.name for p in self.assembly.parts]
            families: dict[str, list[str]] = {}
            for n in names:
                families.setdefault(re.split(r"[_/]", n, maxsplit=1)[0], []).append(n)
            alone = {f: self.with_parts(m, f) for f, m in families.items()}
            without = {
                f: (
                    self.with_parts([n for n in names if n not in m], f"without {f}")
                    if len(m) < len(names)
                    else None
                )
                for f, m in families.items()
            }
            self._families = (families, alone, without)
        return self._families

    def occluder_shares(self) -> pd.DataFrame:
        """The sunlight each part family blocks on each cell, alone and as its share of the
        combined shadow (:func:`lusee_sim.shadow_loss.sunlight_lost_shares`, overlaps shared by
        :data:`lusee_sim.shadow_loss.OVERLAP_RULE`), with the turntable angle.

        Returns
        -------
        pandas.DataFrame
            One row per cell and family: ``turntable_deg`` [deg], ``cell_id``, ``panel``,
            ``string_id``, ``occluder``, ``incident_Wh``, ``alone_Wh``, ``share_Wh``,
            ``combined_Wh`` [Wh].
        """
        from lusee_sim.shadow_loss import sunlight_lost_shares

        _, alone, _ = self._family_chains()
        cells = sunlight_lost_shares(
            {f: c.shading for f, c in alone.items()}, self.shading, self.layout
        )
        cells.insert(0, "turntable_deg", float(self.scenario["assembly.turntable_deg"]))
        return cells

    def occluder_attribution_by_group(self) -> pd.DataFrame:
        """What each part family costs per panel, per string and in total, at the
        scenario's turntable angle.

        Geometric: the sunlight it blocks alone and its share of the combined shadow
        (:meth:`occluder_shares`; the shares of all families add up to the sunlight
        blocked). Electrical: the energy it costs alone and at the margin (removing it
        with all the others present), against the same cells unshaded.

        Returns
        -------
        pandas.DataFrame
            ``turntable_deg`` [deg], ``family``, ``level`` (``all``, ``panel`` or
            ``string``), ``group``, ``sunlight_alone``, ``sunlight_share``,
            ``sunlight_blocked`` (all families together), ``electrical_alone``,
            ``electrical_marginal``, ``electrical_loss`` (all together) [-], fractions
            of the group's unshaded sunlight / electrical energy.
        """
        from lusee_sim.shadow_loss import electrical_loss_fraction

        families, alone, without = self._family_chains()
        ref = self.unshaded().power
        cells = self.occluder_shares()
        rows = []
        for level, key in (("all", None), ("panel", "panel"), ("string", "string_id")):
            g = cells.assign(group="all" if key is None else cells[key])
            sums = g.groupby(["occluder", "group"], sort=False)[
                ["incident_Wh", "alone_Wh", "share_Wh", "combined_Wh"]
            ].sum()
            e_all = electrical_loss_fraction(self.power, ref, level)
            for fam in families:
                e_alone = electrical_loss_fraction(alone[fam].power, ref, level)
                e_wo = (
                    electrical_loss_fraction(without[fam].power, ref, level)
                    if without[fam] is not None
                    else dict.fromkeys(e_all, 0.0)
                )
                for grp, r in sums.loc[fam].iterrows():
                    inc = r.incident_Wh if r.incident_Wh > 0 else np.inf
                    rows.append(
                        {
                            "turntable_deg": float(self.scenario["assembly.turntable_deg"]),
                            "family": fam,
                            "level": level,
                            "group": str(grp),
                            "sunlight_alone": r.alone_Wh / inc,
                            "sunlight_share": r.share_Wh / inc,
                            "sunlight_blocked": r.combined_Wh / inc,
                            "electrical_alone": e_alone.get(str(grp), 0.0),
                            "electrical_marginal": e_all.get(str(grp), 0.0)
                            - e_wo.get(str(grp), 0.0),
                            "electrical_loss": e_all.get(str(grp), 0.0),
                        }
                    )
        return pd.DataFrame(rows)

    def optimise_wiring(self, panel: str | None = "top", options: Any = None):
        """The string wiring of a panel's cells that maximises the window's electrical
        energy, on the chain's irradiance and PV temperature
        (:func:`lusee_sim.wiring.optimise_wiring`).

        Returns
        -------
        lusee_sim.wiring.WiringResult
            The wiring, its energy against the drawn one, the bounds and the restarts.
        """
        from lusee_sim.wiring import optimise_wiring

        return optimise_wiring(
            self.shading,
            self.layout,
            self.pv_config,
            temperature_C=self.pv_temperature_C,
            panel=panel,
            options=options,
        )

    def lunar_day_energy(self) -> pd.DataFrame:
        """Energy per complete lunar day of the window, per panel and in total."""
        from lusee_sim.power import lunar_day_energy

        return lunar_day_energy(self.power, self.scenario.site())

    # ---- a year of lunations -------------------------------------------------------------

    def lunations(self, year: int | None = None) -> pd.DataFrame:
        """Every lunation whose sunrise falls in a calendar year (default: the year of
        ``time.start``): about 12-13.

        Returns
        -------
        pandas.DataFrame
            ``lunation`` (1, 2, ...), ``sunrise_utc``, ``sunset_utc``,
            ``next_sunrise_utc``, ``daylight_h`` and ``night_h`` (sunset to the next
            sunrise) [h].
        """
        from lusee_geom.sun import lunar_days

        sc = self.scenario
        y = int(str(sc["time.start"])[:4]) if year is None else int(year)
        # the next year's first lunar day closes the last night of this one
        days = lunar_days(f"{y}-01-01T00:00", f"{y + 1}-02-15T00:00", sc.site())
        rise = days["sunrise_utc"].to_numpy(dtype="M8[ns]")
        nxt = np.append(rise[1:], np.datetime64("NaT", "ns"))
        sets = days["sunset_utc"].to_numpy(dtype="M8[ns]")
        keep = rise < np.datetime64(f"{y + 1}-01-01", "ns")
        night = (nxt - sets) / np.timedelta64(1, "s") / 3600.0
        return pd.DataFrame(
            {
                "lunation": np.arange(1, int(keep.sum()) + 1),
                "sunrise_utc": rise[keep],
                "sunset_utc": sets[keep],
                "next_sunrise_utc": nxt[keep],
                "daylight_h": days["daylight_h"].to_numpy()[keep],
                "night_h": np.where(np.isnat(nxt[keep]), np.nan, night[keep]),
            }
        )

    def lunation_chain(self, sunrise_utc: Any, sunset_utc: Any) -> ModelChain:
        """This scenario on one lunar day's window, on the same geometry: from
        :data:`lusee_sim.power.DAY_MARGIN_H` before the sunrise to as long after the sunset
        (what :func:`lusee_sim.power.lunar_day_energy` counts)."""
        from lusee_sim.power import DAY_MARGIN_H

        from lusee_geom.times import utc_scalar

        margin = np.timedelta64(int(DAY_MARGIN_H * 3600), "s")

        def iso(t: Any) -> str:
            return np.datetime_as_string(np.datetime64(t, "s"), unit="s")

        start = utc_scalar(sunrise_utc, "sunrise_utc").astype("datetime64[s]") - margin
        stop = utc_scalar(sunset_utc, "sunset_utc").astype("datetime64[s]") + margin
        window = {"time.start": iso(start), "time.stop": iso(stop)}
        return self._derived(self.scenario.with_overrides(window, source="lunation"))

    def power_year(self, year: int | None = None, *, progress: bool | None = None):
        """PV energy per lunar day over every lunation of a year, at BOL and EOL.

        Each lunation runs the chain on its own lunar-day window
        (:meth:`lunation_chain`: its own shading, cached by content, PV temperature
        and power); EOL is the same chain with ``pv.life = "eol"`` (the data
        sheet's 0.88 of the power after 1e15 e/cm2,
        :data:`lusee_sim.efficiency.EOL_POWER_FRACTION`, with the dust derate only).

        Parameters
        ----------
        year : int, optional
            Calendar year (default: the year of ``time.start``).
        progress : bool, optional
            A progress bar over the lunations (default: the chain's setting).

        Returns
        -------
        pandas.DataFrame
            :meth:`lunations`'s columns, then ``energy_<panel>_Wh`` and
            ``energy_total_Wh`` (BOL), ``energy_total_eol_Wh``, ``peak_power_W``,
            ``distance_au`` (mean over the day), the dawn figures of
            :func:`lusee_sim.power.dawn_power` (``dawn_<panel>_1h_W``,
            ``dawn_total_first24h_Wh``) and, with the converter window, the
            ``window_lost_Wh`` and ``window_lost_h`` of the BOL run.
        """
        from lusee_sim.power import dawn_power, lunar_day_energy

        frame = self.lunations(year)
        bar = (
            progress_bar(len(frame), "year")
            if (self.progress if progress is None else progress)
            else None
        )
        if bar is not None:
            bar.unit = "lunation"
        rows = []
        life = self.scenario["pv.life"]
        try:
            for lun in frame.itertuples(index=False):
                c = self.lunation_chain(lun.sunrise_utc, lun.sunset_utc)
                bol = c if life == "bol" else c.with_pv({"pv.life": "bol"}, source="BOL")
                eol = c if life == "eol" else c.with_pv({"pv.life": "eol"}, source="EOL")
                p = bol.power
                day = lunar_day_energy(p, self.scenario.site())
                row: dict[str, Any] = {}
                if len(day):
                    d = day.iloc[0]
                    row.update({k: float(d[k]) for k in day.columns if k.startswith("energy_")})
                    row["peak_power_W"] = float(d["peak_power_W"])
                day_eol = lunar_day_energy(eol.power, self.scenario.site())
                row["energy_total_eol_Wh"] = (
                    float(day_eol["energy_total_Wh"].iloc[0]) if len(day_eol) else math.nan
                )
                dist = np.asarray(bol.shading.distance_au, dtype=float)
                lit = np.asarray(bol.shading.disk_fraction, dtype=float) > 0
                row["distance_au"] = float(dist[lit].mean()) if lit.any() else math.nan
                row.update({f"dawn_{k}": v for k, v in dawn_power(p, lun.sunrise_utc).items()})
                w = p.window_losses()
                if w is not None:
                    row["window_lost_Wh"] = w["energy_lost_Wh"]["total"]
                    row["window_lost_h"] = w["hours_h"]["total"]
                rows.append(row)
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        return pd.concat([frame, pd.DataFrame(rows, index=frame.index)], axis=1)

    # ---- battery -----------------------------------------------------------------------

    def constant_loads(self, *, min_soc: float | None = None, night_hours: float | None = None):
        """The paper's constant-load analysis on the chain's PV power
        (:class:`lusee_sim.constant_loads.ConstantLoadRun`).

        Parameters
        ----------
        min_soc : float, optional [-]
            SOC floor for the runtime (default ``conops.soc_floor``).
        night_hours : float, optional [h]
            Night length (default: the first complete night of the window).
        """
        from lusee_sim.constant_loads import constant_load_run
        from lusee_sim.loads import constant_loads

        from lusee.params import battery_parameters
        from lusee_geom.sun import lunar_days, lunar_nights

        sc = self.scenario
        site = sc.site()
        start, stop = sc["time.start"], sc["time.stop"]
        source = "ephemeris"
        if night_hours is None:
            nights = lunar_nights(start, stop, site)
            if nights.empty:
                raise InputError(
                    f"no complete lunar night between {start} and {stop}: widen the window "
                    "or give the night length",
                    field="night_hours",
                )
            night_hours = float(nights["night_h"].iloc[0])
        else:
            source = "given"
        power = self.power
        days = lunar_days(start, stop, site)
        day_window = None
        if not days.empty:
            day_window = (
                np.datetime64(days["sunrise_utc"].iloc[0], "ns"),
                np.datetime64(days["sunset_utc"].iloc[0], "ns"),
            )
        run = constant_load_run(
            power,
            sun_up=self.sun.disk_fraction > 0,
            loads=constant_loads(sc["loads.margin"], sc["loads.component_power_W"]),
            battery=battery_parameters(sc),
            night_hours=night_hours,
            night_length_source=source,
            min_soc=sc["conops.soc_floor"] if min_soc is None else min_soc,
            day_window=day_window,
        )
        self.results.constant_loads = run
        return run

    # ---- operations --------------------------------------------------------------------

    def relay_passes(self, start: Any, stop: Any) -> pd.DataFrame:
        """The scenario's relay passes over a window: its pass file, or the orbit (cached)."""
        from lusee_sim import relay as relay_module
        from lusee_sim.relay import RelayOrbit, read_pass_file, relay_passes

        from lusee.params import relay_settings
        from lusee_geom.cache import ResultCache, content_key, source_digest

        sc = self.scenario
        if sc["relay.pass_file"]:
            return read_pass_file(sc.resolve_path(sc["relay.pass_file"]))
        site = sc.site()
        orbit = RelayOrbit()
        settings = relay_settings(sc)
        key = content_key(
            kind="relay",
            start=str(np.datetime64(start, "ns")),
            stop=str(np.datetime64(stop, "ns")),
            site=[site.lat_deg, site.lon_deg, site.height_m],
            orbit=repr(orbit),
            mask_deg=settings["mask_deg"],
            step=settings["step"],
            rotation=settings["rotation"],
            code=source_digest(relay_module),
        )
        cache = ResultCache()
        hit = cache.get(key, "relay")
        if hit is not None:
            s = hit["start_ns"].astype("datetime64[ns]")
            e = hit["end_ns"].astype("datetime64[ns]")
            return pd.DataFrame(
                {
                    "start_utc": s,
                    "end_utc": e,
                    "duration_h": (e - s).astype(np.int64) / 3.6e12,
                    "max_elevation_deg": hit["max_elevation_deg"],
                }
            )
        passes = relay_passes(start, stop, site, orbit, **settings)
        cache.put(
            key,
            "relay",
            {
                "start_ns": passes["start_utc"].to_numpy("datetime64[ns]").astype(np.int64),
                "end_ns": passes["end_utc"].to_numpy("datetime64[ns]").astype(np.int64),
                "max_elevation_deg": passes["max_elevation_deg"].to_numpy(float),
            },
        )
        return passes

    def conops(self, *, cycles: int | None = None, table: Any = None, max_iterations: int = 4):
        """Operations over ``cycles`` lunar cycles from the first sunrise at or after the
        scenario's start (:class:`lusee_sim.conops.ConOpsResult`).

        The PV power comes from a chain over the ConOps grid (the cycles' own
        window); ``table`` is a :class:`lusee_sim.conops.ConOpsTable` or a CSV path
        (default ``conops.table``, else the planner's).

        Raises
        ------
        InputError
            Fewer than 1 cycle; a body-frame sun CSV (the ConOps needs times).
        """
        from lusee_sim.conops import operate_conops
        from lusee_sim.conops_table import read_conops_table

        sc = self.scenario
        if sc["shading.sun_csv"]:
            raise InputError(
                "the ConOps needs the ephemeris sun on its own time grid; a sun CSV cannot "
                "be used",
                field="shading.sun_csv",
            )
        n_cycles = int(cycles if cycles is not None else sc["conops.cycles"])
        if n_cycles < 1:
            raise InputError(f"expected at least 1 cycle, got {n_cycles}", field="--cycles")
        inputs = self._conops_inputs(n_cycles)
        if table is None and sc["conops.table"]:
            table = sc.resolve_path(sc["conops.table"])
        if isinstance(table, str | Path):
            table = read_conops_table(table)
        result = operate_conops(**inputs, table=table, max_iterations=max_iterations)
        self.results.conops = result
        return result

    def _conops_inputs(self, n_cycles: int) -> dict[str, Any]:
        """The keyword arguments of :func:`lusee_sim.conops.operate_conops` but the table."""
        from lusee_sim.conops_table import lunar_cycles
        from lusee_sim.relay import pass_fraction

        from lusee import params

        sc = self.scenario
        lc = lunar_cycles(sc["time.start"], n_cycles, sc["time.step"], sc.site())
        step_end = lc.times[-1] + np.timedelta64(round(lc.step_h * 3.6e12), "ns")
        passes = self.relay_passes(lc.times[0], step_end)
        grid = self._on_grid(lc.times)
        return {
            "cycles": lc,
            "pv_power_W": grid.power.total_power_W,
            "sun_up": grid.shading.disk_fraction > 0.0,
            "pass_fraction": pass_fraction(lc.times, sc["time.step"], passes),
            "passes": passes,
            "modes": params.mode_set(sc),
            "battery": params.battery_parameters(sc),
            "thermal": params.enclosure_thermal(sc),
            "limits": params.conops_limits(sc),
            "data": params.data_rates(sc),
            "planner": params.planner_settings(sc),
            "soc0": sc["conops.initial_soc"],
            "name": sc.name,
            "battery_thermal": params.battery_thermal(sc),
        }

    def conops_robustness(
        self, perturbations: list[str], *, cycles: int | None = None
    ) -> list[dict[str, Any]]:
        """The ConOps plan (:meth:`conops`, run first if needed) rerun, table fixed,
        against each named perturbation (:func:`lusee_sim.perturb.parse_perturbation`).

        Returns
        -------
        list of dict
            Per perturbation: ``perturbation``, ``breaks`` (every broken
            constraint, earliest first, see :func:`lusee_sim.perturb.constraint_breaks`),
            ``first`` (the earliest or None), ``data_returned_GB``,
            ``safe_mode_h``, ``lowest_dawn_soc``.
        """
        from lusee_sim.conops import operate_conops
        from lusee_sim.perturb import apply_perturbation, constraint_breaks, parse_perturbation

        wanted = [parse_perturbation(p) for p in perturbations]
        nominal = self.results.conops
        n = int(cycles if cycles is not None else self.scenario["conops.cycles"])
        if nominal is None or nominal.summary["cycles"] != n:
            nominal = self.conops(cycles=n)
        inputs = self._conops_inputs(n)
        lim, rates = inputs["limits"], inputs["data"]
        plan = nominal.summary.get("plan") or {}
        target = plan.get("target_dawn_soc", lim.soc_floor + inputs["planner"].dawn_margin)
        full = lim.storage_full_fraction * rates.capacity_GB
        rng = inputs["battery"].operating_range_C
        out = []
        for p in [None, *wanted]:
            if p is None:
                res = nominal
            else:
                pv, frac, th = apply_perturbation(
                    p,
                    inputs["cycles"],
                    inputs["pv_power_W"],
                    inputs["pass_fraction"],
                    inputs["thermal"],
                )
                res = operate_conops(
                    **{**inputs, "pv_power_W": pv, "pass_fraction": frac, "thermal": th},
                    table=nominal.table,
                )
            breaks = constraint_breaks(res, target, full, rng)
            out.append(
                {
                    "perturbation": "none" if p is None else p.label,
                    "breaks": breaks,
                    "first": breaks[0] if breaks else None,
                    "data_returned_GB": res.summary["data_returned_GB"],
                    "safe_mode_h": res.summary["safe_mode_h"],
                    "lowest_dawn_soc": float(min(res.summary["dawn_soc"])),
                }
            )
        return out

    def _on_grid(self, times: np.ndarray) -> ModelChain:
        """This chain if its sun is on ``times``, else a chain over that window."""
        sun = self.results.sun
        if sun is not None and np.array_equal(sun.index, times):
            return self
        grid = self.with_overrides(
            {
                "time.start": np.datetime_as_string(times[0], unit="ns"),
                "time.stop": np.datetime_as_string(times[-1], unit="ns"),
            },
            source="conops window",
        )
        if grid.shading.index.size != times.size or np.any(grid.shading.index != times):
            raise InputError(
                "the ConOps needs the ephemeris sun on its own time grid", field="time.step"
            )
        return grid

    # ---- playback ----------------------------------------------------------------------

    def playback(
        self,
        out_path: str | Path,
        *,
        days: int | None = None,
        power: bool = True,
        series: pd.DataFrame | None = None,
        outlines: bool = True,
        spawn: bool = False,
        year: pd.DataFrame | None = None,
    ) -> dict[str, Any]:
        """The ``lusee playback`` job: a rerun recording of the chain's shading and power.

        Parameters
        ----------
        out_path : str or path
            ``.rrd`` file.
        days : int, optional
            Cut the window to its first ``days`` lunar days (:func:`lunar_day_window`),
            on a chain of its own; default the whole window. Series rows outside the
            recorded window are left out, so the plots and the 3D cover the same time.
        power : bool
            Add the PV power per panel and in total (time-indexed tables only).
        series : pandas.DataFrame, optional
            More series (e.g. ConOps), see :func:`lusee_viz.playback.record_playback`.
        outlines, spawn : bool
            Exact shadow outlines; start the viewer when there is a display.
        year : pandas.DataFrame, optional
            One row per lunation (the ConOps seasonal view), drawn per lunation over
            the whole year, see :func:`lusee_viz.playback.record_playback`.

        Returns
        -------
        dict
            As :func:`lusee_viz.playback.write_playback`.
        """
        from lusee_viz.playback import write_playback

        chain = self
        if days is not None and not self.scenario["shading.sun_csv"]:
            chain = self.with_overrides(
                lunar_day_window(self.scenario, days=days), source="--days"
            )
        table = chain.shading
        return write_playback(
            out_path,
            assembly=chain.assembly,
            layout=chain.layout,
            table=table,
            turntable_deg=chain.scenario["assembly.turntable_deg"],
            power=chain.power if power and table.index_name == "time_utc" else None,
            series=series,
            outlines=outlines,
            spawn=spawn,
            progress=self.progress,
            from_cache=bool(chain.results.shading_info.get("cache_hit")),
            year=year,
        )

    # ---- the whole chain ---------------------------------------------------------------

    def run(self, through: str = "power") -> ChainResults:
        """Run the chain up to ``through`` (``"sun"``, ``"shading"``, ``"power"``,
        ``"constant_loads"`` or ``"conops"``) and return :attr:`results`."""
        order = ("sun", "shading", "power", "constant_loads", "conops")
        if through not in order:
            raise InputError(
                f"expected one of {', '.join(order)}, got {through!r}", field="through"
            )
        want = order[: order.index(through) + 1]
        if "sun" in want and self.results.shading is None:
            _ = self.sun
        if "shading" in want:
            _ = self.shading
        if "power" in want:
            _ = self.power
        if "constant_loads" in want:
            self.constant_loads()
        if "conops" in want:
            self.conops()
        return self.results


def lunar_day_window(scenario: Any, margin_h: float = 1.0, days: int = 1) -> dict[str, str]:
    """Scenario overrides that cut its window to the first ``days`` lunar days in it.

    From ``margin_h`` before the first sunrise in the window to ``margin_h``
    after the ``days``-th sunset that follows it, clipped to the window; if the
    window has no sunrise it starts at the window start, if fewer sunsets follow
    it ends at the window stop.

    Parameters
    ----------
    scenario : lusee.scenario.Scenario
    margin_h : float [h]
    days : int
        Number of lunar days (>= 1).

    Returns
    -------
    dict
        ``{"time.start": ISO, "time.stop": ISO}`` (UTC, whole seconds).
    """
    from lusee_geom.sun import sun_events

    if isinstance(days, bool) or not isinstance(days, int | np.integer) or days < 1:
        raise InputError(
            f"expected a whole number of lunar days >= 1, got {days!r}", field="--days"
        )
    t0 = np.datetime64(scenario["time.start"], "ns")
    t1 = np.datetime64(scenario["time.stop"], "ns")
    margin = np.timedelta64(round(margin_h * 3600e9), "ns")
    events = sun_events(scenario["time.start"], scenario["time.stop"], scenario.site())
    rises = events.loc[events["event"] == "sunrise", "time_utc"].to_numpy(dtype="M8[ns]")
    sets = events.loc[events["event"] == "sunset", "time_utc"].to_numpy(dtype="M8[ns]")
    start = max(t0, rises[0] - margin) if rises.size else t0
    after = sets[sets > (rises[0] if rises.size else t0)]
    stop = min(t1, after[days - 1] + margin) if after.size >= days else t1
    if stop <= start:
        start, stop = t0, t1
    return {
        "time.start": np.datetime_as_string(start.astype("datetime64[s]"), unit="s"),
        "time.stop": np.datetime_as_string(stop.astype("datetime64[s]"), unit="s"),
    }
