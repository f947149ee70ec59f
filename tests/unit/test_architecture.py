"""The package layers of docs/architecture.md, checked on the source: every import
statement counts, at the top of a module or inside a function (a lazy import is still
a dependency).

    cosim        cli -> workflows -> files -> fmi -> master (subpackages, one way)
      |  imports
      v
    controllers  mathematics on arrays and on model / controller files (no FMI, no master)
      |
      v
    traces       MCAP I/O and the file-safety helpers every command uses (nothing of ours)

Within cosim: cli (argparse and printing; nothing imports it) -> workflows (what the
commands do) -> files (system, study, SSP files) -> fmi (the FMI boundary) -> master
(blocks, diagram, simulator); each may import those to its right.  No module imports
itself back through others (no cycle among modules either).
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("cosim", "controllers", "traces")
#: What each package may import of ours.
ALLOWED = {"cosim": {"cosim", "controllers", "traces"}, "controllers": {"controllers", "traces"},
           "traces": {"traces"}}
#: cosim's subpackages, from the top, and what each may import of cosim's (the top-level
#: cosim/__init__ re-exports the FMI layer and the linearization).
LAYERS = ["cosim.cli", "cosim.workflows", "cosim.files", "cosim.fmi", "cosim.master"]
COSIM_ALLOWED = {layer: set(LAYERS[i:]) for i, layer in enumerate(LAYERS)}
COSIM_ALLOWED["cosim"] = {"cosim.fmi", "cosim.workflows"}


def _module_name(path):
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path):
    """Per import statement anywhere in ``path``: the candidate modules it imports, most
    specific first (``from pkg import name`` imports the module pkg.name if there is one,
    else pkg)."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    statements = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            statements += [[alias.name] for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package, up level - 1
                parts = package.split(".")
                target = ".".join(parts[:len(parts) - node.level + 1]
                                  + ([node.module] if node.module else []))
            else:
                target = node.module
            statements += [[f"{target}.{alias.name}", target] for alias in node.names]
    return [s for s in statements if s[0].split(".")[0] in PACKAGES]


def _graph():
    """{module: set of our modules it imports}."""
    files = {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    graph = {}
    for m, p in files.items():
        targets = {next((c for c in candidates if c in files), None) for candidates in _imports(p)}
        graph[m] = targets - {None, m}
    return graph


def test_packages_import_in_one_direction_only():
    wrong = sorted(f"{m} imports {t}" for m, targets in _graph().items() for t in targets
                   if t.split(".")[0] not in ALLOWED[m.split(".")[0]])
    assert not wrong, "layering broken:\n" + "\n".join(wrong)


def _layer(module):
    """The cosim subpackage of ``module`` ("cosim" for the package's own __init__)."""
    return next((layer for layer in LAYERS if module == layer or module.startswith(layer + ".")),
                "cosim")


def test_cosim_subpackages_import_in_one_direction_only():
    wrong = sorted(f"{m} imports {t}" for m, targets in _graph().items() if m.startswith("cosim")
                   for t in targets if t.startswith("cosim")
                   and _layer(t) not in COSIM_ALLOWED[_layer(m)] | {_layer(m)})
    assert not wrong, "cosim's layering broken:\n" + "\n".join(wrong)


def test_no_module_imports_itself_back():
    graph, cycles = _graph(), []
    for start in graph:
        stack, seen = [(start, [start])], set()
        while stack:
            node, path = stack.pop()
            for t in graph[node]:
                if t == start:
                    cycles.append(" -> ".join(path + [t]))
                elif t not in seen and not t.endswith("__init__"):
                    seen.add(t)
                    stack.append((t, path + [t]))
    shortest = sorted(set(cycles), key=len)[:10]
    assert not shortest, "import cycles:\n" + "\n".join(shortest)


@pytest.mark.parametrize("source, expected", [
    ("from . import a", [["cosim.a", "cosim"]]), ("from .b import c", [["cosim.b.c", "cosim.b"]]),
    ("def f():\n    from controllers import lqg", [["controllers.lqg", "controllers"]]),
    ("from ..traces import files", [["traces.files", "traces"]]),
    ("import traces.reader", [["traces.reader"]]), ("import numpy", []),
])
def test_the_checker_sees_every_kind_of_import(monkeypatch, source, expected):
    """The checker itself: relative, absolute and lazy imports all count."""
    fake = ROOT / "cosim" / "_checked_example.py"
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: source)
    assert _imports(fake) == expected


def test_test_modules_do_not_import_each_other():
    """Shared test code lives in tests/support (on the path as ``support``) or in
    conftest.py fixtures: a test module importing another runs that module's fixtures and
    depends on ``tests`` being importable, which a clean clone's pytest is not."""
    offenders = []
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{path.relative_to(ROOT)}: {n}" for n in names
                          if n == "tests" or n.startswith("tests.")
                          or n.rpartition(".")[2].startswith("test_")]
    assert offenders == []
