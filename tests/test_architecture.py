"""The package's shape, read from the source with ``ast``: layers, cycles, module size, lazy imports.

docs/ARCHITECTURE.md draws the layers; these tests keep the code to that drawing:

- no import cycle between modules of ``src/ctmap`` (imports inside functions count);
- no module imports a module of a higher layer;
- no module (Python or the web page's JavaScript) is over 500 lines;
- a project module is imported inside a function only when importing it pulls a heavy optional
  dependency (PyTorch, transformers, Sionna/Mitsuba/Dr.Jit, numba) at its own top level.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "ctmap"

# lowest first; a module may import its own layer or a lower one
LAYERS = [
    ("core", ("ctmap._version", "ctmap.errors", "ctmap.jsonutil", "ctmap.fileio", "ctmap.raster", "ctmap._llvm",
              "ctmap.cluster")),
    ("routing", ("ctmap.routing",)),
    ("twin", ("ctmap.twin",)),
    ("semantic", ("ctmap.semantic",)),
    ("routelm", ("ctmap.routelm",)),
    ("reproduce", ("ctmap.reproduce",)),
    ("interfaces", ("ctmap.interfaces",)),
    ("top", ("ctmap",)),
]
# heavy at import: PyTorch, transformers/peft, Sionna RT (Mitsuba, Dr.Jit), and numba (about 1 s to import here)
HEAVY = {"torch", "transformers", "peft", "sionna", "mitsuba", "drjit", "numba"}
MAX_LINES = 500


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def layer_of(mod: str) -> int:
    for i, (_, prefixes) in enumerate(LAYERS):
        if any(mod == p or mod.startswith(p + ".") for p in prefixes if p != "ctmap"):
            return i
    if mod == "ctmap":
        return len(LAYERS) - 1
    raise AssertionError(f"module {mod} is in no layer of tests/test_architecture.py: add it to LAYERS")


def _resolve(importer: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    is_pkg = MODULES[importer].name == "__init__.py"
    base = importer.split(".")
    base = base if is_pkg else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(mod: str):
    """(target module, line, inside a function?, third-party top package) for every import of ``mod``."""
    tree = ast.parse(MODULES[mod].read_text())
    out = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                for a in child.names:
                    out.append((a.name, child.lineno, in_function))
            elif isinstance(child, ast.ImportFrom):
                target = _resolve(mod, child)
                for a in child.names:
                    sub = f"{target}.{a.name}"
                    out.append((sub if sub in MODULES else target, child.lineno, in_function))
            visit(child, inner)

    visit(tree, False)
    return out


def project_edges():
    edges = {m: [] for m in MODULES}
    for m in MODULES:
        for target, line, inner in imports_of(m):
            if target == "ctmap" or target.startswith("ctmap."):
                while target not in MODULES:  # `from ctmap.x import name` of a name, not a module
                    target = target.rsplit(".", 1)[0]
                edges[m].append((target, line, inner))
    return edges


EDGES = project_edges()


def test_every_module_is_in_a_layer():
    for m in MODULES:
        layer_of(m)


def test_no_import_from_a_lower_layer_to_a_higher_one():
    bad = [f"{m}:{line} imports {t} ({LAYERS[layer_of(m)][0]} -> {LAYERS[layer_of(t)][0]})"
           for m, es in EDGES.items() for t, line, _ in es if layer_of(t) > layer_of(m)]
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_import_graph_has_no_cycle():
    graph = {m: sorted({t for t, _, _ in es if t != m}) for m, es in EDGES.items()}
    # Tarjan's strongly connected components, iteratively
    index, low, on, stack, comps, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = counter[0]
                counter[0] += 1
                stack.append(v)
                on.add(v)
            for j in range(i, len(graph[v])):
                w = graph[v][j]
                if w not in index:
                    work.append((v, j + 1))
                    work.append((w, 0))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        comps.append(sorted(comp))
                if work:
                    u = work[-1][0]
                    low[u] = min(low[u], low[v])
    assert not comps, "import cycles: " + "; ".join(" <-> ".join(c) for c in comps)


def test_no_module_over_500_lines():
    files = list(PKG.rglob("*.py")) + list(PKG.rglob("*.js"))
    big = {str(p.relative_to(SRC)): n for p in files if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not big, f"modules over {MAX_LINES} lines: {big}"


def _heavy_at_import() -> set[str]:
    """Modules whose import pulls a heavy package: through their top-level imports, followed through
    project modules, or through the packages above them (importing ``a.b.c`` runs ``a.b``'s ``__init__``)."""
    heavy = {m for m in MODULES
             if any(t.split(".")[0] in HEAVY for t, _, inner in imports_of(m) if not inner)}
    runs = {m: [t for t, _, inner in es if not inner] + [m.rsplit(".", 1)[0]] * ("." in m)
            for m, es in EDGES.items()}
    changed = True
    while changed:
        changed = False
        for m, targets in runs.items():
            if m not in heavy and any(t in heavy for t in targets):
                heavy.add(m)
                changed = True
    return heavy


def test_project_modules_are_imported_at_the_top_unless_heavy():
    heavy = _heavy_at_import()
    lazy = [f"{m}:{line} imports {t} inside a function" for m, es in EDGES.items()
            for t, line, inner in es if inner and t not in heavy]
    assert not lazy, ("import these at the top of the module (they pull no heavy dependency):\n"
                      + "\n".join(lazy))


@pytest.mark.parametrize("case,expect", [
    ("ctmap.routing.grid", "routing"), ("ctmap.twin", "twin"), ("ctmap", "top"), ("ctmap.errors", "core"),
])
def test_layer_lookup(case, expect):
    assert LAYERS[layer_of(case)][0] == expect
