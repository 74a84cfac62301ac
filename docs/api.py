"""Build the API reference (HTML) from the docstrings with pdoc: ``python docs/api.py [DIR]``.

Every module of ``lusee_geom``, ``lusee_sim`` (folder sim/), ``lusee_viz`` (viz/) and
``lusee`` gets a page (numpydoc docstrings rendered), into ``DIR`` (default
``docs/api/``, which is not committed). pdoc is in the ``test`` extra. A docstring or
annotation pdoc cannot read is a warning here, and tests/test_packaging.py builds the
reference with warnings as errors.
"""

from __future__ import annotations

import pkgutil
import sys
from pathlib import Path

#: The import packages documented, in the order of the layers.
PACKAGES = ("lusee_geom", "lusee_sim", "lusee_viz", "lusee")


def modules() -> list[str]:
    """The packages of :data:`PACKAGES` and each of their modules pdoc would not list
    by itself (a package's ``__all__`` hides its submodules); ``__main__`` left out."""
    import importlib

    import pdoc.doc

    out: list[str] = []
    for name in PACKAGES:
        pkg = importlib.import_module(name)
        out.append(name)
        listed = {m.fullname for m in pdoc.doc.Module(pkg).submodules}
        for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{name}."):
            if not info.name.endswith("__main__") and info.name not in listed:
                out.append(info.name)
    return out


def build(output_directory: str | Path) -> list[Path]:
    """Write the reference into ``output_directory``; returns the HTML pages written."""
    import pdoc
    import pdoc.render

    out = Path(output_directory)
    pdoc.render.configure(docformat="numpy", show_source=False, search=True)
    pdoc.pdoc(*modules(), output_directory=out)
    return sorted(out.rglob("*.html"))


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "api"
    pages = build(target)
    print(f"wrote {len(pages)} pages to {target} (open {target / 'index.html'})")
