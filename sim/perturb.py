"""Robustness of a ConOps plan: rerun its table against named perturbations and say
which constraint breaks first, and by how much.

Perturbations (:func:`parse_perturbation`), each ``NAME=VALUE``:

* ``pv=F``: the PV power scaled by ``F`` (``pv=0.9``: 10 % less);
* ``missed-week=N`` or ``missed-week=YYYY-MM-DD``: no relay contact for 7 days from
  cycle ``N``'s sunset (or from that date);
* ``colder-night=K``: the enclosure's night equilibria ``K`` kelvin colder.

The constraints (:func:`constraint_breaks`) are the mission planner's: every dawn at
or above the SOC target, no safe mode, the SSD below its safe-mode fill, the battery
above its minimum at night (the heater's job; the day's heat carried past sunset is
reported with the out-of-range stretches, :func:`lusee_sim.conops.operate_conops`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lusee_geom.errors import InputError
from lusee_geom.times import iso_utc_seconds

__all__ = [
    "Perturbation",
    "apply_perturbation",
    "constraint_breaks",
    "format_robustness",
    "parse_perturbation",
]

_KINDS = ("pv", "missed-week", "colder-night")
#: Length of a missed-pass outage [h].
MISSED_WEEK_H: float = 7 * 24.0


@dataclass(frozen=True)
class Perturbation:
    """One named perturbation.

    Attributes
    ----------
    kind : {"pv", "missed-week", "colder-night"}
    value : float or str
        PV factor [-], cycle number or ISO date, kelvin colder [K].
    label : str
        As the user wrote it.
    """

    kind: str
    value: Any
    label: str


def parse_perturbation(text: str, source: str = "--perturb") -> Perturbation:
    """``NAME=VALUE`` (see the module notes) as a :class:`Perturbation`.

    Raises
    ------
    InputError
        An unknown name or a bad value, naming ``source``.
    """
    name, sep, value = str(text).partition("=")
    name = name.strip().lower()
    if not sep or name not in _KINDS:
        raise InputError(
            f"expected NAME=VALUE with NAME one of {', '.join(_KINDS)}, got {text!r}",
            source=source,
        )
    value = value.strip()
    if name == "missed-week":
        if value.isdigit() and int(value) >= 1:
            return Perturbation(name, int(value), text)
        try:
            np.datetime64(value, "ns")
        except ValueError:
            raise InputError(
                f"missed-week: expected a cycle number or a date, got {value!r}", source=source
            ) from None
        return Perturbation(name, value, text)
    try:
        x = float(value)
    except ValueError:
        x = float("nan")
    ok = (0.0 <= x <= 10.0) if name == "pv" else (0.0 <= x <= 200.0)
    if not ok:
        want = "a factor in [0, 10]" if name == "pv" else "kelvin in [0, 200]"
        raise InputError(f"{name}: expected {want}, got {value!r}", source=source)
    return Perturbation(name, x, text)


def apply_perturbation(
    p: Perturbation,
    cycles,
    pv_power_W: NDArray[np.float64],
    pass_fraction: NDArray[np.float64],
    thermal,
) -> tuple[NDArray[np.float64], NDArray[np.float64], Any]:
    """The ConOps inputs under ``p``: (PV power [W], pass fraction [-], enclosure model)."""
    pv = np.asarray(pv_power_W, float)
    frac = np.asarray(pass_fraction, float)
    if p.kind == "pv":
        return pv * p.value, frac, thermal
    if p.kind == "colder-night":
        colder = tuple(t - p.value for t in thermal.night_temperature_C)
        return pv, frac, dataclasses.replace(thermal, night_temperature_C=colder)
    if isinstance(p.value, int):
        if p.value > cycles.n_cycles:
            raise InputError(
                f"missed-week: cycle {p.value} is past the run's {cycles.n_cycles}",
                source="--perturb",
            )
        t0 = cycles.sunset[p.value - 1]
    else:
        t0 = np.datetime64(p.value, "ns")
    t1 = t0 + np.timedelta64(int(MISSED_WEEK_H * 3.6e12), "ns")
    step = np.timedelta64(round(cycles.step_h * 3.6e12), "ns")
    out = frac.copy()
    out[(cycles.times + step > t0) & (cycles.times < t1)] = 0.0
    return pv, out, thermal


def constraint_breaks(
    result, target_dawn_soc: float, full_GB: float, battery_range_C: tuple[float, float]
) -> list[dict[str, Any]]:
    """Every broken constraint of a ConOps run, the earliest first.

    Each: ``constraint``, ``at_utc`` (first time), ``cycle``, ``by`` (how far past the
    limit, in ``unit``), ``unit``, ``detail``.
    """
    s = result.series
    times = s["time_utc"].to_numpy("datetime64[ns]")
    out: list[dict[str, Any]] = []
    nights = result.phases[result.phases["phase"] == "night"]
    low = nights[nights["soc_end"] < target_dawn_soc - 1e-9]
    if len(low):
        worst = low.loc[low["soc_end"].idxmin()]
        first = low.iloc[0]
        end = s.index[(s["cycle"] == first["cycle"]) & (s["phase"] == "night")][-1]
        out.append(
            {
                "constraint": "dawn SOC",
                "at_utc": iso_utc_seconds(times[end]),
                "cycle": int(first["cycle"]),
                "by": float((target_dawn_soc - worst["soc_end"]) * 100.0),
                "unit": "% SOC",
                "detail": f"{len(low)} dawn(s) below {target_dawn_soc:.0%}, lowest "
                f"{worst['soc_end']:.1%} (cycle {int(worst['cycle'])})",
            }
        )
    safe = s["safe_reason"].to_numpy() != ""
    if safe.any():
        k = int(np.flatnonzero(safe)[0])
        hours = float(safe.sum() * result.summary["step_h"])
        out.append(
            {
                "constraint": "safe mode",
                "at_utc": iso_utc_seconds(times[k]),
                "cycle": int(s["cycle"].iloc[k]),
                "by": hours,
                "unit": "h",
                "detail": f"first: {s['safe_reason'].iloc[k]}; {hours:.1f} h in all",
            }
        )
    stored = s["stored_GB"].to_numpy()
    if stored.max() >= full_GB:
        k = int(np.flatnonzero(stored >= full_GB)[0])
        out.append(
            {
                "constraint": "SSD full",
                "at_utc": iso_utc_seconds(times[k]),
                "cycle": int(s["cycle"].iloc[k]),
                "by": float(stored.max() - full_GB),
                "unit": "GB",
                "detail": f"peak {stored.max():.2f} GB against {full_GB:.2f} GB; lost "
                f"{s['data_lost_GB'].sum():.2f} GB",
            }
        )
    lo = battery_range_C[0]
    tb = s["battery_temperature_C"].to_numpy()
    night = s["phase"].to_numpy() == "night"
    bad = night & (tb < lo)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        t_min = float(tb[night].min())
        hours = float(bad.sum() * result.summary["step_h"])
        out.append(
            {
                "constraint": "battery below its minimum at night",
                "at_utc": iso_utc_seconds(times[k]),
                "cycle": int(s["cycle"].iloc[k]),
                "by": float(lo - t_min),
                "unit": "K",
                "detail": f"lowest {t_min:.1f} C against {lo:g} C, {hours:.1f} h below",
            }
        )
    out.sort(key=lambda r: r["at_utc"])
    return out


def format_robustness(rows: list[dict[str, Any]]) -> str:
    """A text table of :meth:`lusee.chain.ModelChain.conops_robustness`."""
    lines = ["robustness (the plan's table rerun): perturbation -> first broken constraint"]
    for r in rows:
        f = r["first"]
        head = (
            f"  {r['perturbation']:<22} returned {r['data_returned_GB']:7.2f} GB, lowest dawn "
            f"{r['lowest_dawn_soc']:.1%}, safe mode {r['safe_mode_h']:.1f} h: "
        )
        if f is None:
            lines.append(head + "every constraint holds")
            continue
        more = len(r["breaks"]) - 1
        lines.append(
            head
            + f"{f['constraint']} first, at {f['at_utc']} (cycle {f['cycle']}), by "
            + f"{f['by']:.2f} {f['unit']} ({f['detail']})"
            + (f"; then {', '.join(b['constraint'] for b in r['breaks'][1:])}" if more else "")
        )
    return "\n".join(lines)
