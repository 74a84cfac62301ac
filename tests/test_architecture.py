"""The layers: imports run one way (meshes <- lusee_geom <- sim <- viz <- lusee), no cycles.

The folders meshes/, sim/ and viz/ install as lusee_meshes, lusee_sim and lusee_viz.

Every import counts, at module level or inside a function: a function-level
import against the direction is still a dependency of the lower layer on the
upper one.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The packages in data-flow order: a package may import only those before it (and itself).
LAYERS = ("lusee_meshes", "lusee_geom", "lusee_sim", "lusee_viz", "lusee")

#: The repository folder of each import package (pyproject's package-dir).
FOLDERS = {"lusee_meshes": "meshes", "lusee_sim": "sim", "lusee_viz": "viz"}
PACKAGES = {folder: name for name, folder in FOLDERS.items()}

#: Scripts inside the packages that are run, never imported, and may look upward:
#: ``python meshes/regenerate.py`` writes meshes/ from the parametric parts.
SCRIPTS = {"lusee_meshes.regenerate"}


def _module_name(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    parts[0] = PACKAGES.get(parts[0], parts[0])
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes inside ``if TYPE_CHECKING:`` blocks (annotations only)."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                out.update(id(n) for n in ast.walk(child))
    return out


def _imports(path: Path, root: Path = ROOT, *, runtime_only: bool = False) -> set[str]:
    """Fully qualified names of the project modules ``path`` imports (with
    ``runtime_only``, not those under ``if TYPE_CHECKING:``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    me = _module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    skip = _type_checking_nodes(tree) if runtime_only else set()
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from pkg import sub" imports pkg.sub when it is a module
            names = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] in LAYERS:
                out.add(name)
    return out


def _project_modules() -> dict[str, Path]:
    mods = {}
    for layer in LAYERS:
        for path in sorted((ROOT / FOLDERS.get(layer, layer)).rglob("*.py")):
            if _module_name(path) not in SCRIPTS:
                mods[_module_name(path)] = path
    return mods


def _graph(*, runtime_only: bool = False) -> dict[str, set[str]]:
    mods = _project_modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        deps = set()
        for imp in _imports(path, runtime_only=runtime_only):
            # resolve to the longest prefix that is a project module
            parts = imp.split(".")
            while parts and ".".join(parts) not in mods:
                parts.pop()
            if parts and ".".join(parts) != name:
                deps.add(".".join(parts))
        graph[name] = deps
    return graph


def test_imports_follow_the_data_flow():
    rank = {layer: i for i, layer in enumerate(LAYERS)}
    bad = [
        f"{mod} imports {dep}"
        for mod, deps in _graph().items()
        for dep in deps
        if rank[dep.split(".")[0]] > rank[mod.split(".")[0]]
    ]
    assert bad == [], (
        "imports against lusee_meshes <- lusee_geom <- lusee_sim <- lusee_viz <- lusee:\n"
        + "\n".join(bad)
    )


def test_no_import_cycles():
    # imports for type annotations only (under TYPE_CHECKING) never run: not a cycle;
    # they still count for the direction above
    graph = _graph(runtime_only=True)
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(dep_key := node, set())):
            if dep == dep_key or dep in _packages_of(node):
                continue
            if state.get(dep) == 1:
                cycles.append([*stack[stack.index(dep) :], dep])
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert cycles == [], "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def _packages_of(module: str) -> set[str]:
    """The packages containing ``module`` (importing a submodule runs them: not a cycle)."""
    parts = module.split(".")
    return {".".join(parts[:i]) for i in range(1, len(parts))}


def test_the_checker_sees_upward_and_relative_imports(tmp_path):
    # the checker itself: an absolute import inside a function and a relative one
    pkg = tmp_path / "sim"
    pkg.mkdir()
    (pkg / "a.py").write_text("def f():\n    from lusee_viz.figures import x\nfrom . import b\n")
    assert _imports(pkg / "a.py", tmp_path) == {
        "lusee_viz.figures",
        "lusee_viz.figures.x",
        "lusee_sim",
        "lusee_sim.b",
    }


def test_command_line_help_imports_no_models():
    # `lusee --help` must answer at once: building the parser imports no geometry,
    # ephemeris, plotting or model code
    code = (
        "import sys; from lusee.cli import build_parser; build_parser().format_help();"
        "heavy = ['astropy', 'trimesh', 'matplotlib', 'rerun', 'scipy', 'pandas', 'lusee_sim',"
        " 'lusee_viz', 'lusee_geom.shading', 'lusee.scenario'];"
        "bad = [m for m in heavy if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
