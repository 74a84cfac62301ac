"""Atomic output: write to a temporary file beside the target, then rename.

A failed or interrupted run never leaves a half-written file in place of an
earlier result. Only regular files are replaced: a directory, device, FIFO or
socket at the target is refused (:class:`~lusee_geom.errors.InputError`), and
a symbolic link is followed (its target is written, the link stays).

Inputs are checked before they are opened (:func:`check_input_file`): only
regular files, up to a size, so a FIFO never hangs a reader and a huge file is
refused before it is read.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "MAX_CSV_BYTES",
    "MAX_TOML_BYTES",
    "NETCDF_CONVENTIONS",
    "arrow_floats_as_text",
    "atomic_path",
    "check_input_file",
    "checked_suffix",
    "csv_text_times",
    "file_sha256",
    "netcdf_attribute",
    "netcdf_metadata",
    "prepare_netcdf",
    "read_csv_columns",
    "write_netcdf",
    "write_table",
    "write_text_atomic",
]

#: Largest TOML input (scenario, assembly manifest) read [bytes].
MAX_TOML_BYTES: int = 256 * 2**20
#: Largest CSV input read [bytes] (also refused above a quarter of the memory).
MAX_CSV_BYTES: int = 1024 * 2**20


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's bytes, read in blocks."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def check_output_path(target: str | os.PathLike[str]) -> Path:
    """The file to write for ``target``: its symlink target resolved, checked to be a
    regular file or absent, in a directory (not under a file).

    Raises
    ------
    InputError
        ``target`` (after links) is a directory, device, FIFO or socket, or a
        parent of it is a file.
    """
    from lusee_geom.errors import InputError

    target = Path(target)
    if target.is_symlink():
        target = target.resolve()
    try:
        st = target.stat()
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise InputError(
            f"refusing to replace it: it is {_kind(st.st_mode)}; expected a regular file "
            "or a new file name",
            source=target,
        )
    for parent in target.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise InputError(
                    f"cannot write there: {parent} is a file, not a directory",
                    source=target,
                )
            break
    return target


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it over ``target`` on success.

    The temporary file keeps the target's suffix so that writers which choose
    a format by extension (pandas, pyarrow, trimesh) behave the same.
    On an exception the temporary file is removed and ``target`` is untouched.
    A symbolic link at ``target`` is followed: its target file is replaced.

    Raises
    ------
    InputError
        ``target`` is a directory, device, FIFO or socket (never replaced), or
        lies under a file.
    """
    target = check_output_path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=f".part{target.suffix}", dir=target.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates 0600; give the result the usual permissions (0666 less umask)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def write_text_atomic(target: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``target`` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


TABLE_SUFFIXES = (".csv", ".parquet")


def checked_suffix(
    path: str | os.PathLike[str],
    allowed: tuple[str, ...],
    source: str | os.PathLike[str] = "--out",
) -> str:
    """The lower-case extension of ``path``, which must be one of ``allowed``.

    Raises
    ------
    InputError
        Naming ``source`` (the flag or file) and the extensions expected.
    """
    from lusee_geom.errors import InputError

    name = Path(path).name
    suffix = Path(path).suffix.lower()
    if suffix not in allowed:
        choices = allowed[0] if len(allowed) == 1 else (
            f"{', '.join(allowed[:-1])} or {allowed[-1]}")  # fmt: skip
        raise InputError(
            f"unknown extension of {name!r}; expected a file name ending in {choices}",
            source=source,
        )
    return suffix


def write_table(
    frame,  # pandas.DataFrame
    target: str | os.PathLike[str],
    *,
    field: str = "--out",
    metadata: dict[str, str] | None = None,
) -> Path:
    """Write a DataFrame as CSV or Parquet, chosen by the file extension, atomically.

    Parameters
    ----------
    frame : pandas.DataFrame
    target : path
        ``.csv`` or ``.parquet``.
    field : str
        Name of the flag or key the path came from, for the error message.
    metadata : dict, optional
        Key-value metadata stored in the Parquet schema (ignored for CSV).

    Raises
    ------
    InputError
        For an extension other than ``.csv`` or ``.parquet``.
    """
    target = Path(target)
    suffix = checked_suffix(target, TABLE_SUFFIXES, field)
    with atomic_path(target) as tmp:
        if suffix == ".csv":
            csv_text_times(frame).to_csv(tmp, index=False)
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pandas(frame, preserve_index=False)
            if metadata:
                merged = dict(table.schema.metadata or {})
                merged.update({k.encode(): v.encode() for k, v in metadata.items()})
                table = table.replace_schema_metadata(merged)
            pq.write_table(table, tmp)
    return target


def arrow_floats_as_text(tbl):
    """``tbl`` (a pyarrow Table) with every floating-point column as text that reads
    back as floats: the shortest decimal that round-trips (``0.30000000000000004``
    stays, ``0.1`` stays ``0.1``), and a whole number with ``.0`` (pyarrow's CSV
    writer alone writes ``0.0`` as ``0``, which polars then infers as an integer).
    Missing values stay missing (an empty field)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    cols = []
    for col in tbl.columns:
        if pa.types.is_floating(col.type):
            text = pc.cast(col, pa.string())
            whole = pc.match_substring_regex(text, r"^-?[0-9]+$")
            col = pc.if_else(whole, pc.binary_join_element_wise(text, ".0", ""), text)
        cols.append(col)
    return pa.table(cols, names=tbl.column_names)


def csv_text_times(frame):
    """``frame`` with its datetime columns as ISO 8601 UTC text ending in ``Z``
    (:func:`lusee_geom.times.iso_utc`), the one timestamp format of text outputs."""
    import pandas as pd

    from lusee_geom.times import iso_utc

    cols = [c for c in frame.columns if pd.api.types.is_datetime64_any_dtype(frame[c].dtype)]
    if not cols:
        return frame
    out = frame.copy()
    for c in cols:
        values = out[c]
        if isinstance(values.dtype, pd.DatetimeTZDtype):
            values = values.dt.tz_convert("UTC").dt.tz_localize(None)
        out[c] = iso_utc(values.to_numpy(dtype="datetime64[ns]"))
    return out


def read_text_csv(path: str | os.PathLike[str], what: str = "table"):
    """A user's CSV file as text columns (names stripped), with errors naming the file.

    Blank lines and lines starting with ``#`` are skipped; every cell is read
    as a string (no NaN conversion), for the caller to validate. The file line
    of each data row is kept in ``frame.attrs["line_numbers"]``.

    Raises
    ------
    InputError
        Missing or unreadable file, or not CSV.
    """
    import pandas as pd

    from lusee_geom.errors import InputError

    src = str(path)
    check_input_file(path, what)
    try:
        frame = pd.read_csv(
            path, comment="#", skip_blank_lines=True, dtype=str, keep_default_na=False
        )
    except FileNotFoundError:
        raise InputError(f"cannot read the {what} file: not found", source=src) from None
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read {what} CSV: {exc}", source=src) from None
    frame.columns = [str(c).strip() for c in frame.columns]
    try:  # the file line of each data row, for messages (comments and blanks skipped)
        text = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()
        lines = [
            i for i, ln in enumerate(text, 1) if ln.strip() and not ln.lstrip().startswith("#")
        ]
        if len(lines) == len(frame) + 1:
            frame.attrs["line_numbers"] = lines[1:]
    except OSError:
        pass
    return frame


def check_input_file(
    path: str | os.PathLike[str], what: str = "input", max_bytes: int = MAX_CSV_BYTES
) -> Path:
    """``path`` if it is a regular file of at most ``max_bytes``; never opens it.

    Raises
    ------
    InputError
        Not found, not a regular file (directory, FIFO, device: never read, so
        never a hang), or larger than ``max_bytes`` (or a quarter of the
        machine's memory).
    """
    from lusee_geom.errors import InputError
    from lusee_geom.guards import memory_bytes

    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError(f"cannot read the {what} file: not found", source=p) from None
    except OSError as exc:
        raise InputError(f"cannot read the {what} file: {exc.strerror}", source=p) from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(
            f"cannot read the {what} file: it is {_kind(st.st_mode)}; expected a regular file",
            source=p,
        )
    limit = min(max_bytes, memory_bytes() // 4)
    if st.st_size > limit:
        raise InputError(
            f"the {what} file is {st.st_size / 2**20:.0f} MiB, larger than the "
            f"{limit / 2**20:.0f} MiB read at most; expected a smaller file",
            source=p,
        )
    return p


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars, times and paths made plain JSON (non-finite -> None)."""
    import math
    from collections.abc import Mapping

    import numpy as np

    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.datetime64) or type(obj).__name__ == "Timestamp":
        from lusee_geom.times import iso_utc, utc_scalar

        t = utc_scalar(obj, "time")
        return str(iso_utc(t, unit="s" if t.astype(np.int64) % 1_000_000_000 == 0 else "ns"))
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def read_csv_columns(
    path: str | os.PathLike[str],
    columns: dict[str, tuple[float, float] | None],
    *,
    what: str = "table",
):
    """Read numeric columns from a CSV file, with errors that name file, column and row.

    Blank lines and lines starting with ``#`` are skipped; column names are
    matched after stripping blanks; other columns are ignored.

    Parameters
    ----------
    path : path
    columns : dict
        Column name to an inclusive ``(low, high)`` range, or None for any
        finite value.
    what : str
        What the file is, for messages (e.g. ``"sun directions"``).

    Returns
    -------
    dict of str to (n,) float ndarray

    Raises
    ------
    InputError
        Missing or unreadable file, no rows, missing column, a value that is
        not a number, not finite or out of range (the first bad row, 1-based).
    """
    import numpy as np
    import pandas as pd

    from lusee_geom.errors import InputError

    path = Path(path)
    src = str(path)
    frame = read_text_csv(path, what)
    out = {}
    for name, limits in columns.items():
        if name not in frame.columns:
            raise InputError(
                f"missing column; the header has {', '.join(frame.columns) or 'nothing'}, "
                f"expected columns {','.join(columns)}",
                source=src,
                field=name,
            )
        text = frame[name].fillna("").str.strip()
        values = pd.to_numeric(text, errors="coerce").to_numpy(dtype=float)
        not_number = np.isnan(values) & ~text.str.lower().isin(["nan", "+nan", "-nan"]).to_numpy()
        problems = [
            (not_number, "is not a number"),
            (~np.isfinite(values), "is a non-finite value; expected a finite number"),
        ]
        if limits is not None:
            problems.append(
                ((values < limits[0]) | (values > limits[1]),
                 f"is outside [{limits[0]:g}, {limits[1]:g}]"),
            )  # fmt: skip
        for bad, why in problems:
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise InputError(f"row {i + 1}: {text.iloc[i]!r} {why}", source=src, field=name)
        out[name] = values
    if not len(frame):
        raise InputError(f"the {what} file has no rows", source=src, field=next(iter(columns)))
    return out


#: The CF version every NetCDF file of the toolkit declares (global ``Conventions``).
NETCDF_CONVENTIONS = "CF-1.10"

_TIME_UNITS = (("seconds", 10**9), ("milliseconds", 10**6), ("microseconds", 10**3))


def netcdf_attribute(value: Any) -> Any:
    """A metadata value as a typed NetCDF attribute: text that is exactly an integer or
    a finite float's shortest form (``"45"``, ``"0.25"``) as that number, else the text.
    ``str()`` of the attribute read back gives the text again."""
    import math
    import re

    if not isinstance(value, str):
        return value
    if re.fullmatch(r"-?(0|[1-9][0-9]*)", value) and abs(int(value)) < 2**63:
        return int(value)
    try:
        number = float(value)
    except ValueError:
        return value
    return number if math.isfinite(number) and repr(number) == value else value


#: Global attributes :func:`prepare_netcdf` adds (not part of a table's metadata).
_NETCDF_OWN_ATTRS = ("Conventions", "title", "source")


def netcdf_metadata(attrs: Any) -> dict[str, str]:
    """A NetCDF file's global attributes back as the text metadata they were written
    from: the attributes :func:`prepare_netcdf` adds left out, numbers as their text."""
    import json

    import numpy as np

    out: dict[str, str] = {}
    for k, v in dict(attrs).items():
        if str(k) in _NETCDF_OWN_ATTRS:
            continue
        if isinstance(v, np.ndarray):
            v = json.dumps(v.tolist())
        elif isinstance(v, np.generic):
            v = v.item()
        out[str(k)] = v if isinstance(v, str) else str(v)
    return out


def prepare_netcdf(ds, *, title: str, compress: bool = True):
    """``ds`` (an xarray Dataset) ready for a CF-1.10 NetCDF-4 file, and its encoding.

    Global attributes: ``Conventions`` (:data:`NETCDF_CONVENTIONS`), ``title``,
    ``source`` (the toolkit and its version), then the dataset's own attributes,
    typed (:func:`netcdf_attribute`). Datetime coordinates get CF time encoding
    (``seconds since 1970-01-01T00:00:00Z`` or finer when needed, the
    ``standard`` calendar, int64) and ``standard_name = "time"``; numeric
    variables of one dimension or more are deflated (zlib level 4, shuffle),
    which is lossless.

    Returns
    -------
    (xarray.Dataset, dict)
        The dataset (a shallow copy) and the ``encoding`` for ``to_netcdf``.
    """
    import numpy as np

    from lusee_geom import __version__

    ds = ds.copy()
    attrs = {
        "Conventions": NETCDF_CONVENTIONS,
        "title": title,
        "source": f"lusee-geom {__version__}",
    }
    attrs.update({str(k): netcdf_attribute(v) for k, v in ds.attrs.items()})
    ds.attrs = attrs
    encoding: dict[str, dict[str, Any]] = {}
    for name, var in ds.variables.items():
        if var.dtype.kind == "M":
            ns = np.asarray(var.values).astype("datetime64[ns]").view("int64")
            units, div = "nanoseconds", 1
            for u, d in _TIME_UNITS:
                if np.all(ns % d == 0):
                    units, div = u, d
                    break
            del div
            encoding[name] = {
                "units": f"{units} since 1970-01-01T00:00:00Z",
                "calendar": "standard",
                "dtype": "int64",
            }
            var.attrs.setdefault("standard_name", "time")
            var.attrs.setdefault("axis", "T")
        elif compress and var.dtype.kind in "fiu" and var.ndim >= 1 and var.size > 1:
            encoding[name] = {"zlib": True, "complevel": 4, "shuffle": True}
    return ds, encoding


def write_netcdf(ds, target: str | os.PathLike[str], *, title: str) -> Path:
    """Write ``ds`` (an xarray Dataset) as CF-1.10 NetCDF-4 (HDF5), compressed, atomically
    (:func:`prepare_netcdf` says what is added).

    Parameters
    ----------
    ds : xarray.Dataset
    target : path
        The file (conventionally ``.nc``).
    title : str
        The global ``title`` attribute.

    Returns
    -------
    pathlib.Path
        ``target``.
    """
    out, encoding = prepare_netcdf(ds, title=title)
    with atomic_path(target) as tmp:
        out.to_netcdf(tmp, engine="h5netcdf", encoding=encoding)
    return Path(target)
