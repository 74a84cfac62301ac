"""Packaging and the API reference (issue 15): the wheel holds every module and data
file, the metadata declares the license and Pythons; pdoc builds the API reference
from the docstrings with warnings as errors."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
import warnings
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lusee", "lusee_geom", "sim", "viz", "meshes")
#: The import name each folder installs as (pyproject's package-dir).
INSTALLED = {"sim": "lusee_sim", "viz": "lusee_viz", "meshes": "lusee_meshes"}


def _installed(rel: str) -> str:
    """The wheel path of a repository file: sim/power.py -> lusee_sim/power.py."""
    head, _, tail = rel.partition("/")
    return f"{INSTALLED.get(head, head)}/{tail}"


#: Files of the package folders that belong in the wheel.
SHIPPED = ("*.py", "py.typed", "*.toml", "*.stl")


def _package_files() -> list[str]:
    out = []
    for pkg in PACKAGES:
        for pattern in SHIPPED:
            for p in (ROOT / pkg).rglob(pattern):
                if "__pycache__" not in p.parts and not p.name.startswith("."):
                    out.append(p.relative_to(ROOT).as_posix())
    return sorted(set(out))


def test_wheel_holds_every_module_and_data_file(tmp_path) -> None:
    src = tmp_path / "src"
    for rel in [*_package_files(), "pyproject.toml", "README.md", "LICENSE"]:
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, src / rel)
    done = subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--skip-dependency-check",
         "--outdir", str(tmp_path / "dist"), str(src)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [f for f in _package_files() if _installed(f) not in names]
    assert missing == []
    assert (
        "lusee_meshes/lusee_night/assembly.toml" in names
        and "lusee_meshes/crossed_plates/enclosure.stl" in names
    )
    assert not [n for n in names if n.startswith(("tests/", "bench/", "notebooks/"))]
    (meta_name,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    meta = zipfile.ZipFile(wheel).read(meta_name).decode()
    assert "License-Expression: BSD-3-Clause" in meta
    assert "Requires-Python: >=3.11" in meta
    for minor in ("3.11", "3.12", "3.13"):
        assert f"Classifier: Programming Language :: Python :: {minor}" in meta
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    (entry,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    assert "lusee = lusee.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()


def test_every_package_folder_is_declared() -> None:
    """A folder with shipped files is a package of pyproject's list (setuptools would
    otherwise drop it, or warn that it is an undeclared namespace)."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    declared = set(conf["packages"])
    folders = {Path(_installed(f)).parent.as_posix().replace("/", ".") for f in _package_files()}
    assert folders <= declared, folders - declared


def test_api_reference_builds_with_warnings_as_errors(tmp_path) -> None:
    """``python docs/api.py DIR``: every module a page, no warning from pdoc."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("lusee_api_docs", ROOT / "docs" / "api.py")
    api = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(api)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pages = api.build(tmp_path / "api")
    names = {p.relative_to(tmp_path / "api").as_posix() for p in pages}
    expected = set()  # every module's page: lusee_geom/sun.py -> lusee_geom/sun.html
    for f in _package_files():
        if f.endswith(".py") and not f.startswith("meshes/") and not f.endswith("__main__.py"):
            expected.add(_installed(f).removesuffix("/__init__.py").removesuffix(".py") + ".html")
    assert len(expected) > 60 and expected - names == set()
    for page in ("lusee/chain.html", "lusee_geom/shading.html", "lusee_sim/power.html",
                 "lusee_viz/figures.html", "lusee/scenario.html"):  # fmt: skip
        assert page in names
    chain = (tmp_path / "api" / "lusee" / "chain.html").read_text()
    assert "ModelChain" in chain and "from_shading" in chain
    power = (tmp_path / "api" / "lusee_sim" / "power.html").read_text()
    assert "<h6" in power or "Parameters" in power  # numpydoc sections rendered
