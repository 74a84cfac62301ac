"""Times: the one coercion to UTC and the one text format, for every module.

Inside the toolkit a time is a naive ``numpy.datetime64[ns]`` in UTC. Every
input (ISO 8601 text, ``datetime64``, ``datetime``, pandas timestamps, with or
without a UTC offset or time zone) goes through :func:`as_utc` (any shape),
:func:`utc_scalar` (one time) or :func:`utc_vector` (a 1-D series); every text
output writes :func:`iso_utc` (ISO 8601 with ``Z``).
"""

from __future__ import annotations

import datetime as _dt
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lusee_geom.errors import InputError

__all__ = ["as_utc", "iso_utc", "iso_utc_seconds", "utc_scalar", "utc_vector"]


def as_utc(value: Any, field: str, source: str | None = None) -> NDArray[np.datetime64]:
    """Parse times to UTC ``datetime64[ns]``, keeping the input's shape (0-d for a scalar).

    Parameters
    ----------
    value : str, datetime64, datetime, pandas Timestamp/Series/Index, or array of them
        Naive inputs are taken as UTC; inputs with an offset or time zone are
        converted to UTC.
    field, source : str
        Named in the error message (the key or column, and the file).

    Raises
    ------
    InputError
        Text that is not a time (naming the first bad row of a series), an
        empty string, or a non-time dtype.
    """
    import pandas as pd

    try:
        if isinstance(value, pd.Series | pd.Index) and not pd.api.types.is_datetime64_any_dtype(
            value.dtype
        ):
            value = value.to_numpy()  # text: parsed below as ISO 8601, naming a bad row
        if isinstance(value, pd.Series | pd.Index):
            value = pd.to_datetime(value, utc=True)
            if isinstance(value, pd.Series):
                value = value.dt.tz_localize(None)
            else:
                value = value.tz_localize(None)
            return value.to_numpy(dtype="datetime64[ns]")
        if isinstance(value, pd.Timestamp):
            ts = value.tz_convert("UTC").tz_localize(None) if value.tzinfo else value
            return np.asarray(ts.to_datetime64(), dtype="datetime64[ns]")
        if isinstance(value, _dt.datetime) and value.tzinfo is not None:
            value = value.astimezone(_dt.UTC).replace(tzinfo=None)
        if isinstance(value, str) and not value.strip():
            raise ValueError("empty time")
        arr = np.asarray(value)
        if arr.size == 0:
            return np.zeros(arr.shape, dtype="datetime64[ns]")
        if arr.dtype.kind == "M":
            return arr.astype("datetime64[ns]")
        if arr.dtype.kind not in "USO":
            raise TypeError(f"expected times (ISO strings or datetime64), got dtype {arr.dtype}")
        flat = arr.ravel()
        parsed = pd.to_datetime(
            pd.Series(flat).astype(str).str.strip(), utc=True, errors="coerce", format="ISO8601"
        )
        bad = parsed.isna().to_numpy()
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            where = f"row {i + 1}: " if flat.size > 1 else ""
            raise ValueError(f"{where}{flat[i]!r} is not an ISO 8601 time")
        return parsed.dt.tz_localize(None).to_numpy(dtype="datetime64[ns]").reshape(arr.shape)
    except (ValueError, TypeError, OverflowError) as exc:
        raise InputError(
            f"cannot read as UTC times (ISO 8601 strings or datetime64): {exc}",
            source=source,
            field=field,
        ) from exc


def utc_scalar(value: Any, field: str, source: str | None = None) -> np.datetime64:
    """One UTC time as ``datetime64[ns]``.

    Raises
    ------
    InputError
        Not exactly one time, or NaT.
    """
    arr = as_utc(value, field, source)
    if arr.size != 1:
        raise InputError(f"expected one time, got {arr.size}", source=source, field=field)
    t = arr.ravel()[0]
    if np.isnat(t):
        raise InputError("time must not be NaT (missing)", source=source, field=field)
    return t


def utc_vector(values: Any, field: str = "time_utc", source: str | None = None):
    """A 1-D series of UTC times as ``(n,) datetime64[ns]``.

    Raises
    ------
    InputError
        Not 1-D, or a missing time (NaT, naming its row).
    """
    t = np.atleast_1d(as_utc(values, field, source))
    if t.ndim != 1:
        raise InputError(
            f"expected a 1-D sequence of times, got shape {t.shape}", source=source, field=field
        )
    nat = np.isnat(t)
    if t.size and nat.any():
        row = int(np.flatnonzero(nat)[0])
        raise InputError(f"row {row + 1}: missing time (NaT)", source=source, field=field)
    return t


def iso_utc(times: Any, unit: str | None = None) -> NDArray[np.str_]:
    """ISO 8601 UTC text ending in ``Z``, e.g. ``2026-01-10T20:51:51Z``.

    Parameters
    ----------
    times : datetime64 array (UTC)
    unit : str, optional
        ``"s"``, ``"ms"``, ``"us"`` or ``"ns"``; default whole seconds when
        every time is on a whole second, else nanoseconds. NaT is written as
        an empty string.
    """
    ns = np.asarray(times).astype("datetime64[ns]")
    if unit is None:
        ok = ~np.isnat(ns)
        whole = np.all(ns[ok].astype(np.int64) % 1_000_000_000 == 0)
        unit = "s" if whole else "ns"
    text = np.char.add(np.datetime_as_string(ns, unit=unit), "Z")
    return np.where(np.isnat(ns), "", text)


def iso_utc_seconds(t: Any) -> str:
    """One time as ISO 8601 UTC text rounded to the nearest second, with ``Z``."""
    ns = utc_scalar(t, "time") + np.timedelta64(500, "ms")
    return str(iso_utc(ns.astype("datetime64[s]"), unit="s"))
