"""The package's layers, drawn from its imports: each module imports only its own layer and
the layers below, no import closes a circle, and imports are visible at module top.

Every import statement counts: at module top, inside functions, and in ``if TYPE_CHECKING:``
blocks (a type-only import is still an arrow a reader follows). The order of the layers,
bottom first, is :data:`LAYERS`; a subpackage's modules are its layer.
"""

from __future__ import annotations

import ast
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import pytest

import dbnoil

ROOT = Path(dbnoil.__file__).parent

#: Bottom first. A module may import its own layer and the layers before it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("dbnoil.errors", "dbnoil._version"),
    ("dbnoil._core",),
    ("dbnoil._kernels",),
    ("dbnoil.config",),
    ("dbnoil.evaluation",),
    ("dbnoil.data",),
    ("dbnoil.world",),
    ("dbnoil.expert",),
    ("dbnoil.learner",),
    ("dbnoil.baselines",),
    ("dbnoil.experiments",),
    ("dbnoil.cli",),
    ("dbnoil.__main__", "dbnoil"),
)

#: The modules allowed at the package's top.
TOP_MODULES = {"__init__", "__main__", "_version", "cli", "config", "errors"}

#: Internal imports allowed inside functions: the compiled kernels (numba compiles
#: at import, so they load only when a function runs one), and the module that
#: imports torch (optional).
LATE_INTERNAL = ("dbnoil._kernels.", "dbnoil.expert._torch_backend")

#: The most function-level internal imports the package may hold.
MAX_LATE_INTERNAL = 30


@dataclass(frozen=True)
class Import:
    importer: str
    target: str  # a module of dbnoil
    names: tuple[str, ...]
    where: str  # "top", "function" or "type"
    line: int


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def resolve(name: str) -> str | None:
    """The dbnoil module a dotted name refers to (a name inside a module gives the module)."""
    while name.startswith("dbnoil"):
        rel = Path(*name.split(".")[1:]) if name != "dbnoil" else Path()
        if (ROOT / rel).with_suffix(".py").is_file() or (ROOT / rel / "__init__.py").is_file():
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(path: Path) -> list[Import]:
    me = module_name(path)
    tree = ast.parse(path.read_text())
    found: list[Import] = []

    def visit(node: ast.AST, where: str) -> None:
        for child in ast.iter_child_nodes(node):
            here = where
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                here = "type" if where == "type" else "function"
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                for b in child.body:
                    visit_stmt(b, "type")
                for b in child.orelse:
                    visit_stmt(b, where)
                continue
            visit_stmt(child, here)

    def visit_stmt(child: ast.AST, where: str) -> None:
        if isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
            for a in child.names:
                full = f"{child.module}.{a.name}"
                target = resolve(full) if resolve(full) == full else resolve(child.module)
                if target is not None:
                    found.append(Import(me, target, (a.name,), where, child.lineno))
        elif isinstance(child, ast.Import):
            for a in child.names:
                target = resolve(a.name)
                if target is not None:
                    found.append(Import(me, target, (), where, child.lineno))
        if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            visit(child, "type" if where == "type" else "function")
        else:
            visit(child, where)

    visit(tree, "top")
    return found


def layer_of(module: str) -> int:
    best = None
    for i, layer in enumerate(LAYERS):
        for prefix in layer:
            if module == prefix or (prefix != "dbnoil" and module.startswith(prefix + ".")):
                best = i
    assert best is not None, f"{module} is in no layer of LAYERS"
    return best


MODULES = sorted(ROOT.rglob("*.py"))
IMPORTS = [imp for path in MODULES for imp in imports_of(path)]


def subpackage(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2])


def violations() -> dict[str, list]:
    """Everything the layer contract forbids, as sorted lists (empty when it holds)."""
    late = Counter(
        i.importer
        for i in IMPORTS
        if i.where == "function" and not i.target.startswith(LATE_INTERNAL)
    )
    graph = nx.DiGraph()
    graph.add_nodes_from(module_name(p) for p in MODULES)
    for i in IMPORTS:
        # a package's __init__ names its own modules (lazy exports): not an arrow back
        if i.target == i.importer or i.target.startswith(i.importer + "."):
            continue
        graph.add_edge(i.importer, i.target)
    cyclic = sorted(
        [a, b]
        for comp in nx.strongly_connected_components(graph)
        if len(comp) > 1
        for a, b in graph.subgraph(comp).edges
    )
    up = sorted(
        {(i.importer, i.target) for i in IMPORTS if layer_of(i.target) > layer_of(i.importer)}
    )
    private: set[tuple[str, str]] = set()
    for i in IMPORTS:
        if subpackage(i.target) == subpackage(i.importer) or i.target.startswith(LATE_INTERNAL):
            continue
        private.update(
            (i.importer, f"{i.target}.{n}")
            for n in i.names
            if n.startswith("_") and not n.startswith("__")
        )
        if any(
            p.startswith("_") and p not in {"_core", "_kernels", "_version"}
            for p in i.target.split(".")[1:]
        ):
            private.add((i.importer, i.target))
    return {
        "late": sorted([m, n] for m, n in late.items()),
        "cycles": cyclic,
        "up": [list(u) for u in up],
        "private": sorted(list(x) for x in private),
    }


#: What the contract still forbids but the code still does (a ratchet while the layout
#: is finished): a violation not listed fails, and a listed one that is gone must be
#: removed from the list. The goal is an empty dict.
REMAINING: dict[str, list] = {"cycles": [], "late": [], "private": [], "up": []}


def test_every_module_is_in_a_layer_and_the_top_is_small() -> None:
    for path in MODULES:
        layer_of(module_name(path))
    top = {p.stem for p in ROOT.glob("*.py")}
    assert top <= TOP_MODULES, (
        f"modules at the top beside {sorted(TOP_MODULES)}: {top - TOP_MODULES}"
    )


@pytest.mark.parametrize("kind", ["up", "cycles", "late", "private"])
def test_the_layer_contract(kind: str) -> None:
    """up: no import runs up a layer; cycles: no import closes a circle (the edges that
    lie on one); late: dbnoil modules imported inside functions (module -> count; only
    the kernels and the torch backend may be); private: a private name or module used
    across subpackages."""
    found = violations()[kind]
    known = REMAINING.get(kind, [])
    if kind == "late":
        known_counts = dict((m, n) for m, n in known)
        new = [[m, n] for m, n in found if n > known_counts.get(m, 0)]
    else:
        new = [v for v in found if v not in known]
    assert new == [], f"{kind}: new violations of the layer contract:\n" + "\n".join(map(str, new))
    assert found == known, (
        f"{kind}: fixed, remove them from REMAINING: {[v for v in known if v not in found]}"
    )


def test_few_imports_load_late() -> None:
    late = [i for i in IMPORTS if i.where == "function"]
    assert len(late) <= MAX_LATE_INTERNAL or REMAINING.get("late"), Counter(
        i.importer for i in late
    )


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_is_over_1000_lines(path: Path) -> None:
    n = len(path.read_text().splitlines())
    assert n <= 1000, f"{path.relative_to(ROOT)} has {n} lines"


if __name__ == "__main__":  # python tests/test_layers.py: what remains, as REMAINING's literal
    import pprint

    pprint.pprint(violations(), width=100, compact=True)
