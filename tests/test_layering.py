"""The package's layering, read from the sources with ``ast``: no import cycles, no import of a
higher layer, no import of another module's private (``_x``) names; and the FMU bundles exactly
the physics layer.

``LAYERS`` is the one table of the layering; the README's "Layout" section is checked against it.
"""

from __future__ import annotations

import ast
import re
import sys
import zipfile
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]

#: import prefix -> layer (a module may import its own layer or lower ones)
LAYERS = {
    "tcp_muscle": 0,                  # the root package's __init__ (the version) only
    "tcp_muscle.model": 0,
    "tcp_muscle.fmu_build": 1,
    "tcp_muscle.runtime": 2,
    "tcp_muscle.controllers": 3,
    "tcp_muscle.identification": 4,
    "tcp_muscle.experiments": 4,
    "tcp_muscle.paper": 4,
    "tcp_muscle.benchmarks": 5,
    "tcp_muscle.cli": 6,
}


def layer_of(module: str) -> int:
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    if best == "tcp_muscle" and module != "tcp_muscle":
        raise AssertionError(f"module {module} is in no layer: add its package to LAYERS")
    return LAYERS[best]


def _package_dirs() -> dict[str, Path]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    return {name: ROOT / d for name, d in cfg["package-dir"].items()}


def modules() -> dict[str, Path]:
    """Every module of the installed package, by dotted name, from the source folders."""
    dirs = _package_dirs()
    out: dict[str, Path] = {}
    for pkg, d in dirs.items():
        for f in sorted(d.rglob("*.py")):
            rel = f.relative_to(d).with_suffix("").parts
            if "__pycache__" in rel:
                continue
            name = ".".join((pkg, *(rel[:-1] if rel[-1] == "__init__" else rel)))
            out[name] = f
    return out


MODULES = modules()


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def imports(name: str, path: Path) -> list[tuple[str, str | None, bool, int]]:
    """(target module, imported name or None, at run time, line) of every project import."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out = []

    def visit(node, runtime: bool):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.body:
                    visit_one(sub, False)
                for sub in child.orelse:
                    visit_one(sub, runtime)
                continue
            visit_one(child, runtime)

    def visit_one(node, runtime: bool):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "tcp_muscle":
                    out.append((a.name, None, runtime, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] == "tcp_muscle":
                for a in node.names:
                    sub = f"{mod}.{a.name}"
                    if sub in MODULES:
                        out.append((sub, None, runtime, node.lineno))
                    else:
                        out.append((mod, a.name, runtime, node.lineno))
        visit(node, runtime)

    visit(tree, True)
    return out


def _private(n: str) -> bool:
    return n.startswith("_") and not (n.startswith("__") and n.endswith("__"))


def test_every_module_is_found_and_in_a_layer():
    # the walk sees the package (a broken walk would pass every other test vacuously)
    for m in ("tcp_muscle.model.coil", "tcp_muscle.fmu_build.build", "tcp_muscle.runtime.plant",
              "tcp_muscle.controllers.mpc", "tcp_muscle.experiments.loop",
              "tcp_muscle.benchmarks.bench_model", "tcp_muscle.cli"):
        assert m in MODULES, m
    for m in MODULES:
        layer_of(m)


def test_no_upward_imports():
    bad = []
    for m, path in MODULES.items():
        for target, _, _, line in imports(m, path):
            if layer_of(target) > layer_of(m):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {m} (layer {layer_of(m)}) imports "
                           f"{target} (layer {layer_of(target)})")
    assert not bad, "\n".join(bad)


def test_no_private_names_across_modules():
    bad = []
    for m, path in MODULES.items():
        tree = ast.parse(path.read_text())
        found = imports(m, path)
        aliases = {}  # local name -> project module, for attribute access
        for target, what, _, line in found:
            if what is not None and _private(what) and target != m:
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports {target}.{what}")
            if any(_private(p) for p in target.split(".")):
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports the private module "
                           f"{target}")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in MODULES and a.asname:
                        aliases[a.asname] = a.name
            elif isinstance(node, ast.ImportFrom):
                for a in node.names:
                    for target, _, _, _ in found:
                        if target.endswith("." + a.name) and target in MODULES:
                            aliases[a.asname or a.name] = target
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and _private(node.attr)
                    and aliases[node.value.id] != m):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: uses "
                           f"{aliases[node.value.id]}.{node.attr}")
    assert not bad, "\n".join(sorted(set(bad)))


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(u):
        state[u] = 1
        stack.append(u)
        for v in sorted(graph.get(u, ())):
            if state.get(v) == 1:
                return stack[stack.index(v):] + [v]
            if v not in state and (c := dfs(v)):
                return c
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state and (c := dfs(u)):
            return c
    return None


def test_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycles():
    """Every run-time import counts, also one inside a function (imports under
    ``if TYPE_CHECKING:`` do not run)."""
    graph = {m: {t for t, _, rt, _ in imports(m, p) if rt and t != m and t in MODULES}
             for m, p in MODULES.items()}
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_readme_layout_table_matches_the_layers():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Layout", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `[^`]+` \| `(tcp_muscle[\w.]*)` \| (\d) \|", section, re.M)
    table = {name: int(layer) for name, layer in rows}
    assert table == {k: v for k, v in LAYERS.items() if k != "tcp_muscle"}


# ------------------------------------------------------------------------ what the FMU bundles
STDLIB = set(sys.stdlib_module_names)
PHYSICS_DEPENDENCIES = {"numpy", "scipy"}


def foreign_imports(src: str) -> list[str]:
    """``line N: imports X`` for every import of ``src`` outside the standard library, numpy,
    scipy and its own package (relative imports)."""
    out = []
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            tops = [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            tops = [(node.module or "").split(".")[0]]
        else:
            continue
        out += [f"line {node.lineno}: imports {t}" for t in tops
                if t not in STDLIB and t not in PHYSICS_DEPENDENCIES]
    return out


def test_the_fmu_bundles_exactly_the_physics_layer(tcp_fmu):
    """The FMU's package copy is ``tcp_muscle/__init__.py`` and the ``model`` folder, nothing
    else, and each bundled module imports only the standard library, numpy, scipy and its own
    package (no plotting, fitting, progress bars or higher layers)."""
    import tcp_muscle.model

    with zipfile.ZipFile(tcp_fmu) as z:
        names = [n for n in z.namelist() if re.match(r"resources/tcp_muscle_[0-9a-f]{12}/", n)]
        assert names, "no bundled package in the FMU"
        pkg = names[0].split("/")[1]
        bundled = {n.split("/", 2)[2]: z.read(n).decode() for n in names if n.endswith(".py")}
    model_dir = Path(tcp_muscle.model.__file__).parent
    expected = {"__init__.py"} | {f"model/{f.name}" for f in model_dir.glob("*.py")}
    assert set(bundled) == expected
    assert all(layer_of(MOD) == 0 for MOD in MODULES if MOD.startswith("tcp_muscle.model"))
    bad = [f"{pkg}/{rel}: {e}" for rel, src in bundled.items() for e in foreign_imports(src)]
    assert not bad, "\n".join(bad)


def test_the_bundle_check_finds_non_physics_imports():
    src = "import math\nimport numpy as np\nfrom scipy import optimize\nfrom . import coil\n" \
          "import matplotlib.pyplot as plt\nfrom tqdm import tqdm\nfrom tcp_muscle import cli\n"
    assert [e.split(": ")[1] for e in foreign_imports(src)] == [
        "imports matplotlib", "imports tqdm", "imports tcp_muscle"]
