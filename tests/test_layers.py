"""The layers of docs/architecture.md hold: imports only go down (or sideways within a layer), no cycles.

Every ``import nerftwin.…`` in ``src/nerftwin`` is read with ``ast`` — module level and inside
functions alike — and checked against ``LAYERS``. A package may import its own modules, any package
of a lower layer, and a package of its own layer as long as the packages of that layer import each
other without a cycle. No two modules may import each other, directly or through others.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

SRC = Path(__file__).resolve().parents[1] / "src" / "nerftwin"

LAYERS = [
    ["cli", "cli_options", "__main__"],  # argument parsing, human output, exit codes
    ["pipeline", "report", "viewer", "batch"],  # chains of stages, presentation, scale-out
    ["isolate", "semantic", "plan", "synthetic"],  # scene understanding on clouds and fields; test scenes
    ["evaluate", "export"],  # read a trained field or its outputs
    ["train"],  # the optimisation loop
    ["field"],  # models
    ["render"],  # samplers, compositing, the model interface, the renderer
    ["capture", "scene"],  # frames, SfM, masks; the data set and rays
    ["io", "cameras", "device"],  # formats; cameras; device choice
    ["errors", "resources"],  # exceptions; memory limits
]
LEVEL = {package: depth for depth, packages in enumerate(LAYERS) for package in packages}


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> list[tuple[str, str, int]]:
    """(importing module, imported nerftwin module, line) for every import in the package."""
    found = []
    for path in sorted(SRC.rglob("*.py")):
        module = _module_name(path)
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            found += [(module, name, node.lineno) for name in names if name.startswith("nerftwin.")]
    return found


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def test_every_package_has_a_layer():
    packages = {_package(_module_name(p)) for p in SRC.rglob("*.py")} - {"nerftwin"}
    assert packages <= set(LEVEL), sorted(packages - set(LEVEL))


def _upward(imports: list[tuple[str, str, int]]) -> list[str]:
    return [
        f"{module}:{line} imports {name}"
        for module, name, line in imports
        if _package(name) in LEVEL and _package(module) in LEVEL and LEVEL[_package(name)] < LEVEL[_package(module)]
    ]


def _cycles(edges: list[tuple[str, str]]) -> list[list[str]]:
    """The groups of nodes that reach each other along ``edges`` (strongly connected, more than one node)."""
    nodes = sorted({n for edge in edges for n in edge})
    index = {n: i for i, n in enumerate(nodes)}
    rows, cols = zip(*[(index[a], index[b]) for a, b in edges]) if edges else ((), ())
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(nodes), len(nodes)))
    _, label = connected_components(graph, directed=True, connection="strong")
    groups = [[n for n in nodes if label[index[n]] == k] for k in range(label.max(initial=-1) + 1)]
    return [g for g in groups if len(g) > 1]


def test_imports_only_go_down_the_layers():
    upward = _upward(_imports())
    assert not upward, "\n".join(upward)


def test_packages_of_one_layer_import_each_other_without_a_cycle():
    edges = sorted(
        {
            (_package(module), _package(name))
            for module, name, _ in _imports()
            if _package(module) != _package(name)
            and _package(module) in LEVEL
            and LEVEL.get(_package(name)) == LEVEL[_package(module)]
        }
    )
    assert not _cycles(edges), edges


def test_no_module_cycles():
    cycles = _cycles(sorted({(module, name) for module, name, _ in _imports() if module != name}))
    assert not cycles, cycles


def test_the_checks_catch_an_upward_import_and_a_cycle():
    assert _upward([("nerftwin.io.colmap", "nerftwin.train.trainer", 3)]) == [
        "nerftwin.io.colmap:3 imports nerftwin.train.trainer"
    ]
    assert _upward([("nerftwin.train.trainer", "nerftwin.io.colmap", 3), ("nerftwin.cli", "nerftwin.cli", 1)]) == []
    assert _cycles([("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")]) == [["a", "b", "c"]]
    assert _cycles([("a", "b"), ("b", "c")]) == []
