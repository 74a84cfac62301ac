"""A user's own ``sim.py``, ``viz.py`` or ``meshes/`` folder cannot shadow the toolkit.

The repository folders sim/, viz/ and meshes/ install as ``lusee_sim``,
``lusee_viz`` and ``lusee_meshes`` (pyproject's package-dir), so a script or a
notebook started in a folder that holds files of those common names still gets
the toolkit's modules and its built-in assemblies.
"""

import subprocess
import sys
from pathlib import Path


def _shadowing_folder(tmp_path: Path) -> Path:
    work = tmp_path / "my_study"
    work.mkdir()
    for name in ("sim.py", "viz.py", "lusee_night.py"):
        (work / name).write_text("raise RuntimeError('the user module was imported')\n")
    (work / "meshes").mkdir()
    (work / "meshes" / "__init__.py").write_text(
        "raise RuntimeError('the user folder was imported')\n"
    )
    (work / "meshes" / "lusee_night").mkdir()
    return work


def test_user_files_named_like_the_packages_do_not_shadow_them(tmp_path):
    work = _shadowing_folder(tmp_path)
    script = work / "study.py"  # a user's script: its folder is sys.path[0]
    script.write_text(
        "import sys\n"
        "from lusee_geom.assembly import load_assembly\n"
        "from lusee_sim.power import PVConfig\n"
        "import lusee_viz.figures\n"
        "a = load_assembly('builtin:lusee_night')\n"
        "print(len(a.names), PVConfig().iam_model, 'sim' in sys.modules)\n"
    )
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=work, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    n_parts, iam, user_sim_loaded = proc.stdout.split()
    assert int(n_parts) > 10
    assert iam == "measured"
    assert user_sim_loaded == "False"


def test_the_command_line_runs_from_such_a_folder(tmp_path):
    work = _shadowing_folder(tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", "lusee", "geometry", "--json", str(tmp_path / "geometry.json")],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "geometry.json").is_file()
