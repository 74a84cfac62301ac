"""The assumptions behind a run: every value and model choice, where it comes from, and
the inputs with their content hashes.

:func:`assumptions_table` lists

* every scenario key (:data:`lusee.scenario.SCHEMA`) with its value, unit and source:
  ``scenario`` (set in the scenario file or by an override) or ``default``, and for a
  default the model field it is read from (:func:`lusee.scenario.default_origins`) or
  ``lusee.scenario schema`` when the schema writes it;
* the constants and model choices the numbers depend on that no scenario key sets
  (:data:`MODEL_CONSTANTS`), with the reference their ``#:`` comment gives;
* the layout, the assembly and every input file, with SHA-256 content hashes.

:func:`write_assumptions` writes it as ``assumptions.csv`` and ``assumptions.json``.
"""

from __future__ import annotations

import importlib
import inspect
import json
import math
import re
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["MODEL_CONSTANTS", "assumptions_table", "constant_source", "write_assumptions"]

#: Module-level constants and model choices the results depend on that no scenario key
#: sets: ``module:NAME``.
MODEL_CONSTANTS: tuple[str, ...] = (
    "lusee_geom.constants:AU_M",
    "lusee_geom.constants:SUN_RADIUS_M",
    "lusee_geom.constants:SOLAR_CONSTANT_W_M2",
    "lusee_geom.constants:MOON_RADIUS_M",
    "lusee_sim.battery:SOC_FLOOR",
    "lusee_sim.loads:LOAD_MARGIN",
    "lusee_sim.margins:DAYLIGHT_MARK_H",
    "lusee_sim.efficiency:EOL_POWER_FRACTION",
    "lusee_sim.efficiency:COLD_GAIN",
    "lusee_sim.power:ELECTRICAL_MODEL_MIN_C",
    "lusee_sim.shadow_loss:OVERLAP_RULE",
    "lusee.compare:SIDE_NORMAL_Z_MAX",
)


COLUMNS = ("category", "name", "value", "unit", "source", "origin", "description")


def constant_source(spec: str) -> tuple[Any, str]:
    """The value of a module constant (``"module:NAME"``) and the ``#:`` comment above it
    in its module's source (its meaning and reference), or ``""``."""
    module_name, name = spec.split(":")
    module = importlib.import_module(module_name)
    value = getattr(module, name)
    lines = inspect.getsource(module).splitlines()
    pat = re.compile(rf"^{re.escape(name)}\s*[:=]")
    for i, line in enumerate(lines):
        if pat.match(line):
            doc = []
            j = i - 1
            while j >= 0 and lines[j].startswith("#:"):
                doc.insert(0, lines[j][2:].strip())
                j -= 1
            return value, " ".join(doc)
    return value, ""


def _constant_names(module_name: str) -> list[str]:
    module = importlib.import_module(module_name)
    return [n for n in dir(module) if n.isupper() and not n.startswith("_")]


def _is_constant(value: Any, module_name: str, name: str) -> bool:
    c = getattr(importlib.import_module(module_name), name)
    return isinstance(value, float) and isinstance(c, float) and value is c


def _text(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # "inf" (no limit), never JSON's non-standard Infinity
    return json.dumps(value, default=str)


def assumptions_table(scenario: Any, *, layout: Any = None, assembly: Any = None) -> pd.DataFrame:
    """Every value and model choice a run depends on, with its source (module docstring).

    Parameters
    ----------
    scenario : lusee.scenario.Scenario
    layout, assembly : optional
        The scenario's layout and assembly when already built (else built here).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`COLUMNS`; ``category`` is the scenario section, ``constant``,
        or ``input:layout``, ``input:assembly``, ``input:part``, ``input:file``; for
        inputs ``value`` is the SHA-256 of the content.
    """
    from lusee.scenario import (
        PATH_KEYS,
        PATH_LIST_KEYS,
        SCHEMA,
        default_origins,
        input_file_digest,
    )

    origins = default_origins()
    for key in SCHEMA:  # schema defaults that are documented constants
        for name in _constant_names("lusee_geom.constants"):
            if key.path not in origins and _is_constant(key.default, "lusee_geom.constants", name):
                _, doc = constant_source(f"lusee_geom.constants:{name}")
                origins[key.path] = f"lusee_geom.constants.{name} ({doc})"
    rows: list[dict[str, Any]] = []
    for key in SCHEMA:
        value = scenario[key.path]
        default = key.default
        set_here = key.path in scenario.overrides or _text(value) != _text(
            list(default) if isinstance(default, tuple) else default
        )
        if key.path in scenario.overrides:
            source = "override"
        elif set_here:
            source = f"scenario {scenario.source_label}"
        else:
            source = "default"
        rows.append(
            {
                "category": key.section,
                "name": key.path,
                "value": _text(value),
                "unit": key.unit,
                "source": source,
                "origin": origins.get(key.path, "lusee.scenario schema"),
                "description": key.doc,
            }
        )
    for spec in MODEL_CONSTANTS:
        value, doc = constant_source(spec)
        rows.append(
            {
                "category": "constant",
                "name": spec.replace(":", "."),
                "value": _text(list(value) if isinstance(value, tuple) else value),
                "unit": "",
                "source": "model",
                "origin": spec.split(":")[0],
                "description": doc,
            }
        )
    layout = layout if layout is not None else scenario.layout()
    rows.append(
        {
            "category": "input:layout",
            "name": str(getattr(layout, "source", "") or "layout"),
            "value": layout.content_hash(),
            "unit": "sha256",
            "source": "layout.file" if scenario["layout.file"] else "layout.generator",
            "origin": scenario["layout.file"] or scenario["layout.generator"],
            "description": f"{layout.n_cells} cells in {len(layout.strings)} strings on "
            f"panels {', '.join(map(str, layout.panels))} (content hash of the cells)",
        }
    )
    assembly = assembly if assembly is not None else scenario.assembly()
    rows.append(
        {
            "category": "input:assembly",
            "name": assembly.name,
            "value": assembly.content_hash(),
            "unit": "sha256",
            "source": "assembly.manifest",
            "origin": scenario["assembly.manifest"],
            "description": f"{len(assembly.parts)} parts (content hash of the posed meshes)",
        }
    )
    if assembly.source is not None and Path(assembly.source).is_file():
        rows.append(
            {
                "category": "input:file",
                "name": str(assembly.source),
                "value": input_file_digest(Path(assembly.source)),
                "unit": "sha256",
                "source": "assembly.manifest",
                "origin": scenario["assembly.manifest"],
                "description": "the assembly manifest",
            }
        )
    for part in assembly.parts:
        src = Path(part.source) if part.source else None
        rows.append(
            {
                "category": "input:part",
                "name": part.name,
                "value": input_file_digest(src) if src else "",
                "unit": "sha256" if src else "",
                "source": "assembly.manifest",
                "origin": str(src or "built in"),
                "description": f"group {part.group}, {len(part.mesh.faces)} triangles",
            }
        )
    for path_key in (*PATH_KEYS, "assembly.manifest", *PATH_LIST_KEYS):
        value = scenario[path_key]
        names = value if isinstance(value, list) else [value]
        for text in names:
            if not text or str(text).startswith("builtin:"):
                continue
            p = scenario.resolve_path(str(text))
            rows.append(
                {
                    "category": "input:file",
                    "name": str(p),
                    "value": input_file_digest(p),
                    "unit": "sha256",
                    "source": path_key,
                    "origin": str(text),
                    "description": "input file named by the scenario",
                }
            )
    if scenario.source is not None:
        rows.append(
            {
                "category": "input:file",
                "name": str(scenario.source),
                "value": input_file_digest(Path(scenario.source)),
                "unit": "sha256",
                "source": "scenario",
                "origin": str(scenario.source),
                "description": "the scenario file",
            }
        )
    return pd.DataFrame(rows, columns=list(COLUMNS))


def write_assumptions(table: pd.DataFrame, directory: str | Path) -> list[Path]:
    """Write ``assumptions.csv`` and ``assumptions.json`` (a list of rows) atomically."""
    from lusee_geom.fileio import write_table, write_text_atomic

    d = Path(directory)
    write_table(table, d / "assumptions.csv")
    write_text_atomic(
        d / "assumptions.json", json.dumps(table.to_dict("records"), indent=1) + "\n"
    )
    return [d / "assumptions.csv", d / "assumptions.json"]
