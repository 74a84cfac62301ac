"""Assembly manifest: which part meshes make up the instrument, where, and how they move.

Manifest format (TOML), for the built-in models and for users' own CAD exports::

    [assembly]                      # optional
    name = "lusee_night"            # optional str; default: the manifest's folder name
    description = "..."             # optional str

    [[part]]                        # one table per part, at least one
    name = "deployer_px"            # str, unique
    file = "deployer_px.stl"        # path relative to the manifest
    group = "turntable"             # "fixed" or "turntable"
    units = "m"                     # optional: "m" (default), "cm", "mm" or "in";
                                    # STEP: the file's own unit unless given
    translate_m = [0.0, 0.0, 0.0]   # optional [x, y, z] [m], always metres
    rotate_deg = [0.0, 0.0, 0.0]    # optional [rx, ry, rz] [deg]
    split = true                    # optional: one part per connected component
                                    # ("name/0", "name/1"...); default: a STEP file
                                    # with several solids gives one part per solid,
                                    # false keeps any file as one part
    simplify = 0.25                 # optional: keep about this fraction of the
                                    # triangles (quadric decimation, for previews;
                                    # needs the simplify extra)

Placement: the file's coordinates are scaled by ``units`` to metres (STEP
files are converted to metres by cascadio from the unit in their header), rotated
about x, then y, then z (fixed axes), then translated
(:func:`lusee_geom.frames.transform_from_rotate_translate`). The result is the
part in the lander body frame B at turntable angle 0.

Files: anything ``trimesh.load(..., force="mesh")`` reads (STL, OBJ, PLY, OFF,
GLB/glTF, 3MF; a scene is concatenated with its node transforms applied; glTF
coordinates are used as stored, so a y-up export needs ``rotate_deg = [90, 0,
0]``). STEP/STP are read through trimesh with the optional ``cascadio``
package (``pip install 'lusee-geom[step]'``).

Checks and repairs on every part: :mod:`lusee_geom.intake` (units checked
against :data:`~lusee_geom.intake.PLAUSIBLE_EXTENT_M`, vertices merged,
degenerate and duplicate faces dropped, winding fixed, inward parts inverted,
open parts reported with their holes and boundary length, optional splitting
and simplification); every repair is an :class:`AssemblyWarning` naming the
manifest and the part. ``docs/cad_intake.md`` describes it.

Every manifest error is an :class:`~lusee_geom.errors.InputError` whose source
is the manifest file and whose field is ``part[i].KEY`` (``i`` counted from 0
in file order), with the part's name in the message.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import trimesh
from numpy.typing import NDArray

from lusee_geom.errors import InputError
from lusee_geom.frames import enu_from_body, transform_from_rotate_translate, turntable_rotation
from lusee_geom.intake import (
    DEGENERATE_AREA_M2,
    UNITS,
    AssemblyWarning,
    IntakeReport,
    intake_mesh,
    is_step,
    read_step_bodies,
    step_length_unit,
)

__all__ = [
    "BUILTIN_PREFIX",
    "DEGENERATE_AREA_M2",
    "GROUPS",
    "UNITS",
    "Assembly",
    "AssemblyWarning",
    "Manifest",
    "Part",
    "PartSpec",
    "load_assembly",
    "load_part",
    "load_parts",
    "read_manifest",
]

#: Part groups: ``fixed`` moves with the lander body, ``turntable`` also turns
#: with the turntable about body +z.
GROUPS: tuple[str, ...] = ("fixed", "turntable")
#: Prefix of built-in assembly names in :func:`load_assembly`.
BUILTIN_PREFIX: str = "builtin:"

_PART_KEYS = (
    "name",
    "file",
    "group",
    "units",
    "translate_m",
    "rotate_deg",
    "split",
    "simplify",
)
_REQUIRED = ("name", "file", "group")
_ASSEMBLY_KEYS = ("name", "description")


# --------------------------------------------------------------------------- manifest


@dataclass(frozen=True)
class PartSpec:
    """One ``[[part]]`` entry of a manifest.

    Attributes
    ----------
    name : str
        Unique part name.
    file : str
        Mesh file, as written in the manifest (relative to the manifest).
    group : str
        ``"fixed"`` or ``"turntable"``.
    units : str
        Units of the file's coordinates, a key of :data:`UNITS`.
    translate_m : (3,) float [m]
    rotate_deg : (3,) float [deg]
        ``[rx, ry, rz]``, applied x, then y, then z, then the translation.
    index : int
        Position of the entry in the manifest, from 0.
    units_given : bool
        ``units`` was written in the manifest (else it is the default).
    split : bool or None
        True: one part per connected component; False: one part; None
        (default): one part per solid of a STEP file holding several.
    simplify : float or None
        Fraction of triangles kept by quadric decimation, in (0, 1).
    """

    name: str
    file: str
    group: str
    units: str = "m"
    translate_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotate_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    index: int = 0
    units_given: bool = False
    split: bool | None = None
    simplify: float | None = None

    @property
    def scale(self) -> float:
        """Scale from file units to metres."""
        return UNITS[self.units]

    def transform(self) -> NDArray[np.float64]:
        """Placement ``(4, 4)`` of the metre-scaled file coordinates in the body frame."""
        return transform_from_rotate_translate(self.rotate_deg, self.translate_m)

    def path(self, manifest_dir: str | Path) -> Path:
        """The mesh file resolved against the manifest's folder."""
        return Path(manifest_dir) / self.file


@dataclass(frozen=True)
class Manifest:
    """A parsed manifest (no mesh loaded yet).

    Attributes
    ----------
    path : Path
        The manifest file.
    name, description : str
        From ``[assembly]``; ``name`` defaults to the manifest's folder name.
    parts : tuple of PartSpec
    """

    path: Path
    name: str
    description: str
    parts: tuple[PartSpec, ...]


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _label(name: object) -> str:
    return f"part {name!r}" if isinstance(name, str) and name else "unnamed part"


def _parse_part(entry: object, i: int, src: Path) -> PartSpec:
    if not isinstance(entry, dict):
        raise InputError(
            f"expected a table ([[part]]), got {type(entry).__name__}",
            source=src,
            field=f"part[{i}]",
        )
    name = entry.get("name")
    label = _label(name)

    def err(key: str, msg: str) -> InputError:
        return InputError(f"{label}: {msg}", source=src, field=f"part[{i}].{key}")

    unknown = sorted(set(entry) - set(_PART_KEYS))
    if unknown:
        raise err(
            unknown[0],
            f"unknown key {unknown[0]!r}; allowed keys: {', '.join(_PART_KEYS)}",
        )
    for key in _REQUIRED:
        if key not in entry:
            raise err(key, f"missing required key {key!r} (a {_describe(key)})")
    for key in ("name", "file"):
        v = entry[key]
        if not isinstance(v, str) or not v.strip():
            raise err(key, f"expected a non-empty string, got {v!r}")
    group = entry["group"]
    if group not in GROUPS:
        raise err("group", f"expected 'fixed' or 'turntable', got {group!r}")
    units = entry.get("units", "m")
    if units not in UNITS:
        raise err("units", f"expected one of {', '.join(map(repr, UNITS))}, got {units!r}")
    split = entry.get("split")
    if split is not None and not isinstance(split, bool):
        raise err("split", f"expected true or false, got {split!r}")
    simplify = entry.get("simplify")
    if simplify is not None and not (
        _is_number(simplify) and math.isfinite(simplify) and 0 < simplify < 1
    ):
        raise err(
            "simplify",
            f"expected the fraction of triangles to keep, a number in (0, 1), got {simplify!r}",
        )
    vecs: dict[str, tuple[float, float, float]] = {}
    for key in ("translate_m", "rotate_deg"):
        v = entry.get(key, [0.0, 0.0, 0.0])
        if not (
            isinstance(v, list)
            and len(v) == 3
            and all(_is_number(c) and math.isfinite(c) for c in v)
        ):
            raise err(key, f"expected an array of 3 finite numbers, got {v!r}")
        vecs[key] = (float(v[0]), float(v[1]), float(v[2]))
    return PartSpec(
        name=name,
        file=entry["file"],
        group=group,
        units=units,
        translate_m=vecs["translate_m"],
        rotate_deg=vecs["rotate_deg"],
        index=i,
        units_given="units" in entry,
        split=split,
        simplify=None if simplify is None else float(simplify),
    )


def _describe(key: str) -> str:
    return {
        "name": "unique string",
        "file": "mesh path relative to the manifest",
        "group": "'fixed' or 'turntable'",
    }[key]


def read_manifest(path: str | Path) -> Manifest:
    """Parse and validate a manifest without loading any mesh.

    Parameters
    ----------
    path : str or path
        The TOML manifest.

    Returns
    -------
    Manifest

    Raises
    ------
    InputError
        Missing or unparsable file, unknown keys, wrong types, missing keys,
        bad group or units, duplicate names, no parts.
    """
    src = Path(path)
    try:
        text = src.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise InputError("assembly manifest not found", source=src) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the assembly manifest: {exc}", source=src) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", source=src) from None

    unknown = sorted(set(doc) - {"assembly", "part"})
    if unknown:
        raise InputError(
            f"unknown top-level key {unknown[0]!r}; allowed: [assembly] and [[part]]",
            source=src,
            field=unknown[0],
        )
    meta = doc.get("assembly", {})
    if not isinstance(meta, dict):
        raise InputError("expected a table [assembly]", source=src, field="assembly")
    bad = sorted(set(meta) - set(_ASSEMBLY_KEYS))
    if bad:
        raise InputError(
            f"unknown key {bad[0]!r}; allowed: {', '.join(_ASSEMBLY_KEYS)}",
            source=src,
            field=f"assembly.{bad[0]}",
        )
    for key in _ASSEMBLY_KEYS:
        if key in meta and not isinstance(meta[key], str):
            raise InputError(
                f"expected a string, got {meta[key]!r}", source=src, field=f"assembly.{key}"
            )

    entries = doc.get("part")
    if entries is None or entries == []:
        raise InputError(
            "no [[part]] tables: an assembly needs at least one part", source=src, field="part"
        )
    if not isinstance(entries, list):
        raise InputError(
            "expected an array of tables ([[part]], not [part])", source=src, field="part"
        )
    specs: list[PartSpec] = []
    first: dict[str, int] = {}
    for i, entry in enumerate(entries):
        spec = _parse_part(entry, i, src)
        if spec.name in first:
            raise InputError(
                f"part {spec.name!r}: duplicate name (already used by part[{first[spec.name]}])",
                source=src,
                field=f"part[{i}].name",
            )
        first[spec.name] = i
        specs.append(spec)
    name = meta.get("name") or src.resolve().parent.name
    return Manifest(
        path=src,
        name=name,
        description=meta.get("description", ""),
        parts=tuple(specs),
    )


# --------------------------------------------------------------------------- parts


@dataclass(frozen=True, eq=False)
class Part:
    """One loaded part.

    Attributes
    ----------
    name : str
    group : str
        ``"fixed"`` or ``"turntable"``.
    mesh : trimesh.Trimesh
        In the body frame at turntable angle 0, vertices merged; vertices
        ``(n, 3) float [m]``, faces ``(m, 3) int``. Treat as read-only.
    is_watertight : bool
        Every edge shared by exactly two faces.
    source : Path or None
        The mesh file it was read from (None for an in-memory part).
    spec : PartSpec or None
        The manifest entry.
    intake : IntakeReport or None
        What intake found and repaired (None for an in-memory part).
    """

    name: str
    group: str
    mesh: trimesh.Trimesh
    is_watertight: bool
    source: Path | None = None
    spec: PartSpec | None = field(default=None, repr=False)
    intake: IntakeReport | None = field(default=None, repr=False)

    @property
    def n_triangles(self) -> int:
        """Number of faces."""
        return len(self.mesh.faces)

    @property
    def on_turntable(self) -> bool:
        """True for the turntable group."""
        return self.group == "turntable"


def _read_bodies(
    path: Path, label: str, src: Path, fld: str
) -> list[tuple[NDArray[np.float64], NDArray[np.int64]]]:
    """The file's solids as (vertices, faces), in file units (STEP: metres)."""
    if not path.is_file():
        raise InputError(f"{label}: mesh file not found: {path}", source=src, field=fld)
    suffix = path.suffix.lower().lstrip(".")
    step = is_step(path)
    if step:
        try:
            import cascadio  # noqa: F401
        except ImportError:
            raise InputError(
                f"{label}: reading STEP ({path.name}) needs the optional 'cascadio' package: "
                "install the step extra, pip install 'lusee-geom[step]'",
                source=src,
                field=fld,
            ) from None
    elif suffix not in trimesh.available_formats():
        raise InputError(
            f"{label}: unsupported mesh format {path.suffix!r}; expected one of "
            f"{', '.join(sorted(trimesh.available_formats()))}",
            source=src,
            field=fld,
        )
    try:
        if step:
            return read_step_bodies(path)
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:
        raise InputError(
            f"{label}: cannot read mesh {path}: {type(exc).__name__}: {exc}",
            source=src,
            field=fld,
        ) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(
            f"{label}: {path} holds no triangle mesh (got {type(loaded).__name__})",
            source=src,
            field=fld,
        )
    return [(loaded.vertices, loaded.faces)]


def _units(spec: PartSpec, path: Path, label: str, src: Path) -> tuple[str, str, float]:
    """(unit, where it came from, scale of the loaded coordinates to metres)."""
    if not is_step(path):
        return spec.units, ("manifest" if spec.units_given else "default"), spec.scale
    # cascadio converts STEP to metres using the unit in the file's header
    header = step_length_unit(path)
    if spec.units_given and header is not None and header != spec.units:
        raise InputError(
            f"{label}: units = {spec.units!r}, but the STEP file declares its length unit as "
            f"{header!r} (cascadio converts it to metres): remove units or set "
            f"units = {header!r}",
            source=src,
            field=f"part[{spec.index}].units",
        )
    if header is None:
        return (spec.units if spec.units_given else "m"), "STEP header", 1.0
    return header, "STEP header", 1.0


def load_parts(spec: PartSpec, manifest_path: str | Path) -> list[Part]:
    """Load, check, repair, split and place one manifest entry.

    Parameters
    ----------
    spec : PartSpec
    manifest_path : str or path
        The manifest the entry came from (its folder resolves ``spec.file``;
        it is the source named in errors).

    Returns
    -------
    list of Part
        One part named ``spec.name``, or, when split (``spec.split`` or a
        STEP file with several solids), parts named ``spec.name + "/0"``,
        ``"/1"``...

    Raises
    ------
    InputError
        Missing file, unsupported format, unreadable or empty mesh, non-finite
        vertices, implausible units (field ``part[i].units``), a STEP whose
        header disagrees with ``units``.

    Warns
    -----
    AssemblyWarning
        For every repair, open part, split and simplification.
    """
    src = Path(manifest_path)
    label = _label(spec.name)
    fld = f"part[{spec.index}].file"
    path = spec.path(src.parent)
    bodies = _read_bodies(path, label, src, fld)
    units, units_from, scale = _units(spec, path, label, src)
    built = intake_mesh(
        bodies,
        scale=scale,
        transform=spec.transform(),
        label=label,
        src=src,
        fld=fld,
        units=units,
        units_from=units_from,
        units_fld=f"part[{spec.index}].units",
        split=spec.split,
        simplify=spec.simplify,
    )
    return [
        Part(
            name=spec.name if b.suffix is None else f"{spec.name}/{b.suffix}",
            group=spec.group,
            mesh=b.mesh,
            is_watertight=b.watertight,
            source=path,
            spec=spec,
            intake=b.report,
        )
        for b in built
    ]


def load_part(spec: PartSpec, manifest_path: str | Path) -> Part:
    """Load, place and check one manifest entry that gives one part.

    Parameters
    ----------
    spec : PartSpec
    manifest_path : str or path

    Returns
    -------
    Part

    Raises
    ------
    InputError
        As :func:`load_parts`, and when the entry splits into several parts
        (use :func:`load_parts`).
    """
    parts = load_parts(spec, manifest_path)
    if len(parts) != 1:
        raise InputError(
            f"{_label(spec.name)}: the file splits into {len(parts)} parts "
            "(use load_parts, or split = false)",
            source=manifest_path,
            field=f"part[{spec.index}].split",
        )
    return parts[0]


# --------------------------------------------------------------------------- assembly


class Assembly:
    """The instrument's parts, with their groups, posable by turntable angle and attitude.

    Parameters
    ----------
    name : str
    parts : sequence of Part
        At least one, unique names.
    source : Path, optional
        The manifest the parts came from.
    description : str, optional

    Raises
    ------
    InputError
        No parts, duplicate names, or a bad group.
    """

    def __init__(
        self,
        name: str,
        parts: Sequence[Part],
        source: Path | None = None,
        description: str = "",
    ) -> None:
        where = source if source is not None else f"assembly {name!r}"
        if not parts:
            raise InputError("an assembly needs at least one part", source=where, field="part")
        seen: set[str] = set()
        for i, p in enumerate(parts):
            if p.name in seen:
                raise InputError(
                    f"part {p.name!r}: duplicate name", source=where, field=f"part[{i}].name"
                )
            if p.group not in GROUPS:
                raise InputError(
                    f"part {p.name!r}: expected 'fixed' or 'turntable', got {p.group!r}",
                    source=where,
                    field=f"part[{i}].group",
                )
            seen.add(p.name)
        self.name = name
        self.parts: tuple[Part, ...] = tuple(parts)
        self.source = source
        self.description = description
        self._face_part_index = np.concatenate(
            [np.full(p.n_triangles, i, dtype=np.int64) for i, p in enumerate(self.parts)]
        )

    @classmethod
    def from_meshes(
        cls, parts: Iterable[Any], name: str = "in-memory", description: str = ""
    ) -> Assembly:
        """Build an assembly from in-memory meshes, with the same checks as a file.

        Parameters
        ----------
        parts : iterable
            Objects with ``name``, ``group`` and ``mesh`` attributes (e.g.
            :class:`lusee_geom.parts.BuiltPart`) or ``(name, group, mesh)``
            tuples; meshes in the body frame [m].
        name, description : str

        Returns
        -------
        Assembly
        """
        built: list[Part] = []
        for i, p in enumerate(parts):
            pname, group, mesh = p if isinstance(p, tuple) else (p.name, p.group, p.mesh)
            (body,) = intake_mesh(
                [(mesh.vertices, mesh.faces)],
                scale=1.0,
                transform=np.eye(4),
                label=_label(pname),
                src=f"assembly {name!r}",
                fld=f"part[{i}]",
                check_units=False,
                split=False,
            )
            built.append(
                Part(name=pname, group=group, mesh=body.mesh, is_watertight=body.watertight)
            )
        return cls(name, built, description=description)

    # ---- inspection

    def __len__(self) -> int:
        return len(self.parts)

    def __repr__(self) -> str:
        return (
            f"Assembly({self.name!r}, {len(self.parts)} parts, "
            f"{len(self._face_part_index)} triangles)"
        )

    @property
    def names(self) -> tuple[str, ...]:
        """Part names in manifest order."""
        return tuple(p.name for p in self.parts)

    def part(self, name: str) -> Part:
        """The part called ``name`` (KeyError if none)."""
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(f"no part {name!r} in assembly {self.name!r}; parts: {self.names}")

    @property
    def face_part_index(self) -> NDArray[np.int64]:
        """``(n_faces,) int``: index into :attr:`parts` of every face of :meth:`combined`."""
        return self._face_part_index

    @property
    def bounds_m(self) -> NDArray[np.float64]:
        """``(2, 3) float [m]``: min and max corner, body frame, turntable angle 0."""
        lo = np.min([p.mesh.bounds[0] for p in self.parts], axis=0)
        hi = np.max([p.mesh.bounds[1] for p in self.parts], axis=0)
        return np.stack([lo, hi])

    def content_hash(self) -> str:
        """SHA-256 hex digest of the geometry, stable across runs and machines.

        Covers, per part in order: name, group, vertices (little-endian
        float64, body frame, turntable angle 0) and faces (little-endian
        int64). Use it as a cache key for shading results.
        """
        h = hashlib.sha256(b"lusee_geom.assembly/v1\0")

        def put(b: bytes) -> None:
            h.update(len(b).to_bytes(8, "little"))
            h.update(b)

        for p in self.parts:
            put(p.name.encode("utf-8"))
            put(p.group.encode("utf-8"))
            put(np.ascontiguousarray(np.asarray(p.mesh.vertices) + 0.0, dtype="<f8").tobytes())
            put(np.ascontiguousarray(p.mesh.faces, dtype="<i8").tobytes())
        return h.hexdigest()

    def summary(self) -> list[dict[str, Any]]:
        """One plain (JSON-ready) record per part (:func:`lusee_geom.intake.part_summary`):
        ``name``, ``group``, ``n_triangles``, ``watertight``, ``convex``, ``bbox_min_m``
        and ``bbox_max_m`` (3 floats [m], body frame, turntable 0), ``extent_m``,
        ``volume_m3`` (None when not watertight), ``holes``, ``boundary_length_m``,
        ``units``, the intake's ``repairs``, ``source`` and more."""
        from lusee_geom.intake import part_summary

        return part_summary(self)

    # ---- posing

    def _rotations(
        self,
        turntable_deg: float,
        yaw_deg: float,
        pitch_deg: float,
        roll_deg: float,
        frame: str,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(fixed-group rotation, turntable-group rotation), each (3, 3)."""
        angles = {
            "turntable_deg": turntable_deg,
            "yaw_deg": yaw_deg,
            "pitch_deg": pitch_deg,
            "roll_deg": roll_deg,
        }
        for k, v in angles.items():
            if np.ndim(v) != 0 or not np.isfinite(v):
                raise ValueError(f"{k} must be a finite scalar [deg], got {v!r}")
        if frame == "body":
            if yaw_deg or pitch_deg or roll_deg:
                raise ValueError(
                    "yaw_deg, pitch_deg, roll_deg apply only with frame='enu' "
                    "(in the body frame the attitude does not move the parts)"
                )
            body = np.eye(3)
        elif frame == "enu":
            body = enu_from_body(yaw_deg, pitch_deg, roll_deg)
        else:
            raise ValueError(f"frame must be 'body' or 'enu', got {frame!r}")
        return body, body @ turntable_rotation(turntable_deg)

    def posed(
        self,
        turntable_deg: float = 0.0,
        yaw_deg: float = 0.0,
        pitch_deg: float = 0.0,
        roll_deg: float = 0.0,
        frame: Literal["body", "enu"] = "body",
    ) -> list[trimesh.Trimesh]:
        """Part meshes posed by turntable angle (and attitude, in ENU).

        Parameters
        ----------
        turntable_deg : float [deg]
            Right-hand rotation about body +z of the turntable-group parts.
        yaw_deg, pitch_deg, roll_deg : float [deg]
            Lander attitude, only with ``frame="enu"``: the whole body is then
            rotated by :func:`lusee_geom.frames.enu_from_body` about the body
            origin (the centre of the top face).
        frame : {"body", "enu"}
            ``"body"``: lander body frame B (attitude must be 0);
            ``"enu"``: site East-North-Up axes centred on the body origin.

        Returns
        -------
        list of trimesh.Trimesh
            New meshes, one per part in order; vertices ``(n_i, 3) float [m]``.

        Raises
        ------
        ValueError
            Non-scalar or non-finite angles, an unknown frame, or a nonzero
            attitude with ``frame="body"``.
        """
        r_fixed, r_tt = self._rotations(turntable_deg, yaw_deg, pitch_deg, roll_deg, frame)
        out = []
        for p in self.parts:
            r = r_tt if p.on_turntable else r_fixed
            v = np.asarray(p.mesh.vertices) @ r.T
            out.append(trimesh.Trimesh(vertices=v, faces=p.mesh.faces.copy(), process=False))
        return out

    def combined(
        self,
        turntable_deg: float = 0.0,
        yaw_deg: float = 0.0,
        pitch_deg: float = 0.0,
        roll_deg: float = 0.0,
        frame: Literal["body", "enu"] = "body",
    ) -> trimesh.Trimesh:
        """All parts posed (see :meth:`posed`) and concatenated into one mesh.

        Faces are in part order, vertices not merged across parts.
        ``mesh.face_attributes["part_index"]`` (and :attr:`face_part_index`)
        give the ``(n_faces,) int`` part index of every face;
        ``mesh.metadata["part_names"]`` the names.

        Returns
        -------
        trimesh.Trimesh
            Vertices ``(n, 3) float [m]``, faces ``(n_faces, 3) int``.
        """
        posed = self.posed(turntable_deg, yaw_deg, pitch_deg, roll_deg, frame)
        offsets = np.cumsum([0] + [len(m.vertices) for m in posed])
        verts = np.concatenate([m.vertices for m in posed])
        faces = np.concatenate([m.faces + o for m, o in zip(posed, offsets[:-1], strict=True)])
        return trimesh.Trimesh(
            vertices=verts,
            faces=faces,
            process=False,
            face_attributes={"part_index": self._face_part_index.copy()},
            metadata={"part_names": list(self.names), "assembly": self.name},
        )


def _resolve(path_or_builtin: str | Path) -> Path:
    if isinstance(path_or_builtin, str) and path_or_builtin.startswith(BUILTIN_PREFIX):
        from lusee_meshes import BUILTIN_MANIFESTS

        key = path_or_builtin[len(BUILTIN_PREFIX) :]
        if key not in BUILTIN_MANIFESTS:
            raise InputError(
                f"unknown built-in assembly {key!r}; expected one of "
                + ", ".join(f"{BUILTIN_PREFIX}{k}" for k in sorted(BUILTIN_MANIFESTS)),
                source=path_or_builtin,
            )
        return BUILTIN_MANIFESTS[key]
    path = Path(path_or_builtin)
    if path.is_dir():
        path = path / "assembly.toml"
    return path


def load_assembly(path_or_builtin: str | Path) -> Assembly:
    """Read a manifest and load every part.

    Parameters
    ----------
    path_or_builtin : str or path
        A manifest file, a folder holding ``assembly.toml``, or
        ``"builtin:lusee_night"`` / ``"builtin:crossed_plates"``
        (:data:`meshes.BUILTIN_MANIFESTS`).

    Returns
    -------
    Assembly

    Raises
    ------
    InputError
        Any manifest or mesh problem (see :func:`read_manifest` and
        :func:`load_part`).

    Warns
    -----
    AssemblyWarning
        A part was repaired, split, simplified or inverted, or is not watertight
        (:mod:`lusee_geom.intake`).
    """
    manifest = read_manifest(_resolve(path_or_builtin))
    parts: list[Part] = []
    owner: dict[str, int] = {s.name: s.index for s in manifest.parts}
    for spec in manifest.parts:
        for p in load_parts(spec, manifest.path):
            if p.name != spec.name and p.name in owner:
                raise InputError(
                    f"part {spec.name!r}: split piece {p.name!r} has the name of "
                    f"part[{owner[p.name]}]; rename one of them",
                    source=manifest.path,
                    field=f"part[{spec.index}].name",
                )
            parts.append(p)
    return Assembly(manifest.name, parts, source=manifest.path, description=manifest.description)
