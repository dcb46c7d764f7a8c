"""The house's arrows: no import circle, and no import from a lower layer to a higher one.

Every module of ``src/bilateral`` is parsed with :mod:`ast` (nothing is imported), and
every ``import`` / ``from ... import`` in it counts: the top-level ones and the lazy ones
inside functions alike, since a lazy import is as much a dependency as an eager one; it
only runs later. The layers are those of ``docs/design.md`` ("Layers and folders"), lowest
first. A module may import modules of its own group and of any lower layer; groups that
share a layer are siblings and import nothing of each other.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "bilateral"

# lowest first: (layer, {group: module prefixes}); a module belongs to the group of its
# longest matching prefix, so the command modules inside realtime/, sweeps/ and hardware/
# sit in "commands" while the rest of their folder sits lower
LAYERS: tuple[tuple[str, dict[str, tuple[str, ...]]], ...] = (
    ("base", {"base": ("bilateral._version", "bilateral.errors", "bilateral._compile_cache",
                       "bilateral._numba_inline", "bilateral._numba_passes", "bilateral._numba_usedefs",
                       "bilateral._kernels",
                       "bilateral._threads",
                       "bilateral.parameters", "bilateral.layout", "bilateral.profiles",
                       "bilateral.progress", "bilateral.tables")}),
    ("models", {"plants": ("bilateral.plants",), "filters": ("bilateral.filters",),
                "observers": ("bilateral.observers",), "network": ("bilateral.network",)}),
    ("devices", {"devices": ("bilateral.devices",)}),
    # a plug-in's registry and its packing sit with the controllers (their schemes' records)
    ("controllers", {"controllers": ("bilateral.controllers", "bilateral.plugins")}),
    ("sim", {"sim": ("bilateral.sim",)}),
    # the teleop world built again with the loaded plug-ins' bands
    ("worlds", {"worlds": ("bilateral.worlds", "bilateral.plugins.teleop_world",
                           "bilateral.plugins.network_world", "bilateral.plugins.bilateral_world",
                           "bilateral.plugins.arm_world", "bilateral.plugins.multilateral_world",
                           "bilateral.plugins.multilateral_building")}),
    ("analysis", {"analysis": ("bilateral.analysis",)}),
    ("plot", {"plot": ("bilateral.plot",)}),
    ("scenarios", {"scenarios": ("bilateral.scenarios",)}),
    # the live view is the real-time sides' page (it reads their ring, they start its process)
    ("services", {"realtime": ("bilateral.realtime", "bilateral.view"), "sweeps": ("bilateral.sweeps",)}),
    ("hardware", {"hardware": ("bilateral.hardware",)}),
    ("commands", {"commands": ("bilateral.cli", "bilateral.cli_analysis", "bilateral.cli_args",
                               "bilateral.cli_arm", "bilateral.cli_delay_map", "bilateral.cli_figures",
                               "bilateral.cli_outputs", "bilateral.compare", "bilateral.compare_modes",
                               "bilateral.estimator_compare",
                               "bilateral.report",
                               "bilateral.__main__", "bilateral.realtime.command",
                               "bilateral.sweeps.command", "bilateral.hardware.identify_command")}),
    ("api", {"api": ("bilateral",)}),
)


def _modules() -> dict[str, tuple[Path, bool]]:
    """Dotted name -> (file, is a package's ``__init__``)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return out


MODULES = _modules()


def _targets(module: str, is_pkg: bool, node: ast.AST) -> list[str]:
    """The package modules one import statement reaches (``from X import Y``: ``X.Y`` where
    that is a module, else ``X``)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        if node.level:
            base = module.split(".") if is_pkg else module.split(".")[:-1]
            base = base[:len(base) - node.level + 1]
            target = ".".join(base + ([node.module] if node.module else []))
        else:
            target = node.module or ""
        names = [f"{target}.{a.name}" if f"{target}.{a.name}" in MODULES else target
                 for a in node.names]
    out = []
    for name in names:
        if name != "bilateral" and not name.startswith("bilateral."):
            continue
        while name not in MODULES and "." in name:
            name = name.rsplit(".", 1)[0]
        if name != module:
            out.append(name)
    return out


def _imports() -> dict[str, dict[str, int]]:
    """Module -> {imported module: line of the first import}, lazy imports included."""
    graph = {}
    for module, (path, is_pkg) in MODULES.items():
        edges: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import | ast.ImportFrom):
                for target in _targets(module, is_pkg, node):
                    edges.setdefault(target, node.lineno)
        graph[module] = edges
    return graph


GRAPH = _imports()


def _place(module: str) -> tuple[int, str]:
    """(layer index, group) of a module: the group of its longest matching prefix."""
    best = None
    for rank, (_layer, groups) in enumerate(LAYERS):
        for group, prefixes in groups.items():
            for prefix in prefixes:
                if module == prefix or module.startswith(prefix + "."):
                    if best is None or len(prefix) > best[0]:
                        best = (len(prefix), rank, group)
    assert best is not None, f"{module} is in no layer: add it to LAYERS (and docs/design.md)"
    return best[1], best[2]


def test_every_module_is_in_a_layer():
    unplaced = [m for m in MODULES if m != "bilateral" and _place(m)[1] == "api"]
    assert not unplaced, f"modules only the package's top would hold: {unplaced}"


def test_the_parser_sees_lazy_imports():
    # realtime/command.py opens the hardware registry inside run_rt (a lazy import)
    assert "bilateral.hardware.registry" in GRAPH["bilateral.realtime.command"]
    # and relative imports of a package's __init__ resolve against the package itself
    assert "bilateral.sim.params" in GRAPH["bilateral.scenarios"]


def test_no_import_circle():
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not circles, f"import circles: {circles}"


@pytest.mark.parametrize("layer", [name for name, _ in LAYERS])
def test_no_import_runs_up_or_sideways(layer):
    wrong = []
    for module, edges in GRAPH.items():
        rank, group = _place(module)
        if LAYERS[rank][0] != layer:
            continue
        for target, line in edges.items():
            t_rank, t_group = _place(target)
            if t_rank > rank or (t_rank == rank and t_group != group):
                wrong.append(f"{module}:{line} imports {target} ({LAYERS[t_rank][0]}/{t_group}, "
                             f"not below {layer}/{group})")
    assert not wrong, "\n".join(wrong)
