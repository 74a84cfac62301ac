"""The ConOps table (modes keyed on hours from sunrise or sunset) and the lunar cycles
it is laid on.

A :class:`ConOpsTable` is read from a CSV with columns :data:`TABLE_COLUMNS`
(``cycles`` all|first, ``from`` sunrise|sunset, ``start_h``, ``end_h`` (a
number or ``end``), ``mode``) and validated: sorted, contiguous from hour 0,
no overlaps or gaps, known modes, a schedule for both phases. Errors name the
file, the column and the data row with its file line. :func:`lunar_cycles`
gives N cycles from sunrise to sunrise on a time grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from lusee_sim.instrument import MODE_NAMES
from numpy.typing import NDArray

from lusee_geom.errors import InputError

__all__ = ["TABLE_COLUMNS", "ConOpsTable", "LunarCycles", "lunar_cycles", "read_conops_table"]

#: Columns of a ConOps table file.
TABLE_COLUMNS: tuple[str, ...] = ("cycles", "from", "start_h", "end_h", "mode")

_CYCLE_SELECTORS = ("all", "first")
_REFERENCES = ("sunrise", "sunset")
_DAY_REF = "sunrise"


# ---------------------------------------------------------------------------
# The ConOps table
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ConOpsTable:
    """Mode by time in the lunar cycle.

    Attributes
    ----------
    rows : pandas.DataFrame
        Columns :data:`TABLE_COLUMNS`; ``end_h`` is ``inf`` for ``end``
        (until the next sunset or sunrise). Rows of a group (``cycles``,
        ``from``) are sorted, contiguous from hour 0. ``cycles`` is ``all``,
        ``first`` (the first lunar cycle only, replacing ``all`` for that
        phase) or a cycle number (that cycle only, replacing both).
    source : str
        Where the table came from (a file, or ``planner``).
    row_numbers : (n_rows,) object
        Row labels for messages: the 1-based data row, and the file line when
        read from a file (``"3 (line 7)"``).
    """

    rows: pd.DataFrame
    source: str = "planner"
    row_numbers: NDArray[Any] | None = None

    @classmethod
    def from_frame(cls, frame: pd.DataFrame, source: str = "planner") -> ConOpsTable:
        """Validate a table (see :func:`read_conops_table` for the rules)."""
        missing = [c for c in TABLE_COLUMNS if c not in frame.columns]
        if missing:
            header = ", ".join(map(str, frame.columns)) or "nothing"
            raise InputError(
                f"missing column; the header has {header}, expected {','.join(TABLE_COLUMNS)}",
                source=source,
                field=missing[0],
            )
        n = len(frame)
        lines = frame.attrs.get("line_numbers")
        labels = np.array(
            [f"{i + 1}" + (f" (line {lines[i]})" if lines else "") for i in range(n)],
            dtype=object,
        )
        out = {c: [] for c in TABLE_COLUMNS}
        for i in range(n):
            row = labels[i]
            cyc = str(frame["cycles"].iloc[i]).strip()
            ref = str(frame["from"].iloc[i]).strip()
            mode = str(frame["mode"].iloc[i]).strip()
            if cyc.isdigit() and int(cyc) >= 1:
                cyc = str(int(cyc))
            elif cyc not in _CYCLE_SELECTORS:
                raise InputError(
                    f"row {row}: expected one of {', '.join(_CYCLE_SELECTORS)} or a cycle "
                    f"number (1, 2, ...), got {cyc!r}",
                    source=source,
                    field="cycles",
                )
            if ref not in _REFERENCES:
                raise InputError(
                    f"row {row}: expected one of {', '.join(_REFERENCES)}, got {ref!r}",
                    source=source,
                    field="from",
                )
            if mode not in MODE_NAMES:
                raise InputError(
                    f"row {row}: unknown mode {mode!r}; expected one of {', '.join(MODE_NAMES)}",
                    source=source,
                    field="mode",
                )
            start = _hours(frame["start_h"].iloc[i], row, "start_h", source, allow_end=False)
            end = _hours(frame["end_h"].iloc[i], row, "end_h", source, allow_end=True)
            if not end > start:
                raise InputError(
                    f"row {row}: ends (hour {end:g}) before it starts (hour {start:g})",
                    source=source,
                    field="end_h",
                )
            for c, v in zip(TABLE_COLUMNS, (cyc, ref, start, end, mode), strict=True):
                out[c].append(v)
        rows = pd.DataFrame(out)
        numbers = labels
        numbered = sorted({c for c in rows["cycles"] if c not in _CYCLE_SELECTORS}, key=int)
        for cyc in (*_CYCLE_SELECTORS, *numbered):
            for ref in _REFERENCES:
                sel = np.flatnonzero((rows["cycles"] == cyc).to_numpy() & (rows["from"] == ref))
                if sel.size == 0:
                    if cyc == "all":
                        raise InputError(
                            f"no rows for cycles=all from={ref}: every "
                            f"{'day' if ref == 'sunrise' else 'night'} needs a schedule",
                            source=source,
                            field="from",
                        )
                    continue
                _check_group(rows.iloc[sel], numbers[sel], source)
        return cls(rows=rows, source=source, row_numbers=numbers)

    def group(self, first_cycle: bool | int, ref: str) -> pd.DataFrame:
        """The rows that apply to a phase (``ref`` sunrise: day, sunset: night) of a cycle.

        ``first_cycle`` is a 1-based cycle number (rows of that number, else
        ``first`` for cycle 1, else ``all``), or a bool (the first cycle or any
        other without rows of its own).
        """
        r = self.rows
        if not isinstance(first_cycle, bool | np.bool_):
            sel = (r["cycles"] == str(int(first_cycle))) & (r["from"] == ref)
            if sel.any():
                return r[sel]
            first_cycle = int(first_cycle) == 1
        if first_cycle:
            sel = (r["cycles"] == "first") & (r["from"] == ref)
            if sel.any():
                return r[sel]
        return r[(r["cycles"] == "all") & (r["from"] == ref)]

    def schedule(self, cycles: LunarCycles) -> NDArray[np.int_]:
        """(n_t,) int: the scheduled mode code of every step of ``cycles``.

        Raises
        ------
        InputError
            A phase longer than the table covers (a gap at its end), naming
            the table's last row of that group.
        """
        code = np.full(cycles.times.size, -1, dtype=np.int64)
        for number in range(1, cycles.n_cycles + 1):
            for ref in _REFERENCES:
                rows = self.group(number, ref)
                sel = cycles.cycle == number
                sel &= cycles.is_day == (ref == _DAY_REF)
                if not sel.any():
                    continue
                h = cycles.hours[sel]
                starts = rows["start_h"].to_numpy(float)
                ends = rows["end_h"].to_numpy(float)
                k = np.searchsorted(starts, h, side="right") - 1
                gap = (k < 0) | (h >= ends[np.maximum(k, 0)])
                if gap.any():
                    last = self._numbers()[rows.index[-1]]
                    span = cycles.day_hours() if ref == _DAY_REF else cycles.night_hours()
                    raise InputError(
                        f"row {last}: the table stops at hour {ends[-1]:g} from {ref} but a "
                        f"{'day' if ref == _DAY_REF else 'night'} lasts up to "
                        f"{float(span.max()):.2f} h; end the last row with 'end'",
                        source=self.source,
                        field="end_h",
                    )
                modes = rows["mode"].to_numpy()
                code[sel] = [MODE_NAMES.index(m) for m in modes[k]]
        return code

    def _numbers(self) -> NDArray[Any]:
        n = self.row_numbers
        return np.arange(1, len(self.rows) + 1) if n is None else n

    def to_frame(self) -> pd.DataFrame:
        """The table as written to a file (``end_h`` ``end`` for open rows)."""
        f = self.rows.copy()
        f["end_h"] = [("end" if math.isinf(v) else f"{v:.10g}") for v in f["end_h"]]
        f["start_h"] = [f"{v:.10g}" for v in f["start_h"]]
        return f

    def write(self, path: str | Path) -> Path:
        """Write the table as CSV, atomically: a header and rows only (no comment lines),
        so that any CSV reader takes it with its defaults (docs/conops.md has the format)."""
        from lusee_geom.fileio import checked_suffix, write_text_atomic

        checked_suffix(path, (".csv",), source=str(path))
        write_text_atomic(path, self.to_frame().to_csv(index=False))
        return Path(path)


def _hours(value: Any, row: str, col: str, source: str, *, allow_end: bool) -> float:
    text = str(value).strip()
    if allow_end and text.lower() in ("end", "inf"):
        return math.inf
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and x >= 0.0):
        expected = "a number of hours >= 0" + (" or 'end'" if allow_end else "")
        raise InputError(f"row {row}: expected {expected}, got {text!r}", source=source, field=col)
    return x


def _check_group(rows: pd.DataFrame, numbers: NDArray[Any], source: str) -> None:
    starts = rows["start_h"].to_numpy(float)
    ends = rows["end_h"].to_numpy(float)
    ref = rows["from"].iloc[0]
    cyc = rows["cycles"].iloc[0]
    where = f"(cycles={cyc}, from={ref})"
    if starts[0] != 0.0:
        raise InputError(
            f"row {numbers[0]}: gap: hours 0 to {starts[0]:g} from {ref} are not covered {where}",
            source=source,
            field="start_h",
        )
    for j in range(1, starts.size):
        row = numbers[j]
        if starts[j] < starts[j - 1]:
            raise InputError(
                f"row {row}: rows are not sorted: starts at hour {starts[j]:g}, before the "
                f"previous row's {starts[j - 1]:g} {where}",
                source=source,
                field="start_h",
            )
        if starts[j] < ends[j - 1]:
            raise InputError(
                f"row {row}: overlaps the previous row (starts at hour {starts[j]:g}, the "
                f"previous ends at {ends[j - 1]:g}) {where}",
                source=source,
                field="start_h",
            )
        if starts[j] > ends[j - 1]:
            raise InputError(
                f"row {row}: gap: hours {ends[j - 1]:g} to {starts[j]:g} are not covered {where}",
                source=source,
                field="start_h",
            )


def read_conops_table(path: str | Path) -> ConOpsTable:
    """Read and validate a ConOps table CSV.

    Columns ``cycles`` (``all``, ``first`` or a 1-based cycle number), ``from`` (``sunrise`` or
    ``sunset``), ``start_h``, ``end_h`` (hours from that event; ``end_h`` may
    be ``end``: until the next sunset or sunrise) and ``mode`` (one of
    :data:`lusee_sim.instrument.MODE_NAMES`). Lines starting with ``#`` are
    comments. Within each (cycles, from) group the rows must be sorted,
    start at hour 0, and neither overlap nor leave gaps; ``all`` rows are
    needed for both sunrise and sunset.

    Raises
    ------
    InputError
        Naming the file, the column and the 1-based data row.
    """
    from lusee_geom.fileio import read_text_csv

    return ConOpsTable.from_frame(read_text_csv(path, "ConOps table"), source=str(path))


# ---------------------------------------------------------------------------
# Lunar cycles
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LunarCycles:
    """The run's time grid split into lunar cycles (sunrise to next sunrise).

    Attributes
    ----------
    times : (n_t,) datetime64[ns]
        Step starts (steps are ``[t, t + step)``).
    step_h : float [h]
    sunrise : (n_cycles + 1,) datetime64[ns]
    sunset : (n_cycles,) datetime64[ns]
    cycle : (n_t,) int
        1-based cycle of each step.
    is_day : (n_t,) bool
        The step starts between a sunrise and the next sunset.
    hours : (n_t,) float [h]
        Since the phase's start event (sunrise by day, sunset by night).
    """

    times: NDArray[np.datetime64]
    step_h: float
    sunrise: NDArray[np.datetime64]
    sunset: NDArray[np.datetime64]
    cycle: NDArray[np.int_]
    is_day: NDArray[np.bool_]
    hours: NDArray[np.float64]

    @property
    def n_cycles(self) -> int:
        return int(self.sunset.size)

    def night_hours(self) -> NDArray[np.float64]:
        """(n_cycles,) float [h]: length of each night."""
        return (self.sunrise[1:] - self.sunset).astype(np.int64) / 3.6e12

    def day_hours(self) -> NDArray[np.float64]:
        """(n_cycles,) float [h]: length of each day."""
        return (self.sunset - self.sunrise[:-1]).astype(np.int64) / 3.6e12


def lunar_cycles(start: Any, n_cycles: int, step: str, site) -> LunarCycles:
    """``n_cycles`` lunar cycles from the first sunrise at or after ``start``.

    The grid starts at the first multiple of ``step`` (counted from midnight
    UTC of the sunrise's day) at or after the sunrise and ends at the last
    one before the sunrise that closes the last cycle.
    """
    from lusee_geom.sun import parse_step, sun_events

    t0 = np.datetime64(start, "ns")
    span = np.timedelta64(int((n_cycles + 1.2) * 29.6 * 86400), "s")
    events = sun_events(t0, t0 + span, site)
    rises = events.loc[events["event"] == "sunrise", "time_utc"].to_numpy("datetime64[ns]")
    sets = events.loc[events["event"] == "sunset", "time_utc"].to_numpy("datetime64[ns]")
    if rises.size < n_cycles + 1:
        raise InputError(
            f"found {rises.size} sunrises after {start}; {n_cycles} cycles need {n_cycles + 1}",
            field="conops.cycles",
        )
    rises = rises[: n_cycles + 1]
    sets = sets[(sets > rises[0]) & (sets < rises[-1])]
    if sets.size != n_cycles:
        raise InputError(
            f"expected one sunset per cycle, found {sets.size} for {n_cycles} (a horizon "
            "profile that hides the sun more than once a day?)",
            field="site.horizon_csv" if site.horizon is not None else "conops.cycles",
        )
    dt = int(parse_step(step))
    day0 = rises[0].astype("datetime64[D]").astype("datetime64[ns]")
    first = day0 + np.timedelta64(-(-int((rises[0] - day0).astype(np.int64)) // dt) * dt, "ns")
    n = int((rises[-1] - first).astype(np.int64) - 1) // dt + 1
    times = first + np.arange(n, dtype=np.int64) * np.timedelta64(dt, "ns")
    k_rise = np.searchsorted(rises, times, side="right") - 1
    k_set = np.searchsorted(sets, times, side="right") - 1
    is_day = (k_set < k_rise) | (k_set < 0)
    ref = np.where(is_day, rises[k_rise], sets[np.maximum(k_set, 0)])
    hours = (times - ref).astype(np.int64) / 3.6e12
    return LunarCycles(
        times=times,
        step_h=dt / 3.6e12,
        sunrise=rises,
        sunset=sets,
        cycle=k_rise + 1,
        is_day=is_day,
        hours=hours,
    )
