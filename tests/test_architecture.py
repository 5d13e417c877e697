"""The shape of the package (docs/architecture.md), checked on every import of every module.

Layers, low to high: ``core`` → ``io`` → the cell (``cell``, ``cell_config``, ``inputs``,
``seal``, ``calibrated``, ``collected``, ``controller``) → views (``viz``, ``plots``, ``report``)
→ ``sim`` → ``steps`` → ``workflow``. A module imports its own layer or lower ones; no step
imports another step or the simulator; no import cycles; files stay short; notebooks stay thin.
Imports inside functions count too (they are dependencies all the same).
"""
from __future__ import annotations

import ast
import json
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "calibkit"

LAYERS = [
    ("core", ["calibkit.core"]),
    ("io", ["calibkit.io"]),
    ("cell", ["calibkit.cell", "calibkit.cell_config", "calibkit.inputs", "calibkit.seal",
              "calibkit.calibrated", "calibkit.collected", "calibkit.controller",
              "calibkit.headlines", "calibkit.procedure", "calibkit.records"]),
    ("views", ["calibkit.viz", "calibkit.plots", "calibkit.report"]),
    ("sim", ["calibkit.sim"]),
    ("steps", ["calibkit.steps"]),
    ("workflow", ["calibkit.workflow", "calibkit.__main__"]),
]
#: Deliberate exceptions, each with its reason. Keep this list short.
ALLOWED = {
    # a virtual cell's engineer reads the virtual tool drawing / tape-measures the virtual
    # tracker when cell.yaml leaves them blank (lazy, only for cells created with --virtual)
    ("calibkit.cell_config", "calibkit.sim.tool"),
    ("calibkit.cell_config", "calibkit.sim.setup"),
    # a training scenario's declared-payload mistake reaches notebook 06's parameters
    ("calibkit.steps.payload.step", "calibkit.workflow.scenarios"),
    # a training course's cell: its seed is unsealed with the course key, and a fault's wrong
    # tool declaration reads like the cell's own (lazy, only for sealed course cells)
    ("calibkit.cell", "calibkit.workflow.course.key"),
    ("calibkit.cell_config", "calibkit.workflow.scenarios"),
}
MAX_LINES = 650
MAX_CELLS, MAX_CELL_LINES = 12, 12


def _modules():
    out = {}
    for p in PKG.rglob("*.py"):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The calibkit module an imported name lives in (the longest known prefix)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in MODULES:
            return ".".join(parts[:k])
    return None


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and \
                node.module.split(".")[0] == "calibkit":
            for a in node.names:
                m = _resolve(f"{node.module}.{a.name}") or _resolve(node.module)
                if m:
                    found.add(m)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "calibkit" and _resolve(a.name):
                    found.add(_resolve(a.name))
    return found


GRAPH = {m: _imports(p) - {m} for m, p in MODULES.items()}


def _layer(mod: str) -> int | None:
    best = None
    for i, (_, prefixes) in enumerate(LAYERS):
        for pre in prefixes:
            if (mod == pre or mod.startswith(pre + ".")) and (best is None or len(pre) > best[1]):
                best = (i, len(pre))
    return None if best is None else best[0]


def _step(mod: str) -> str | None:
    parts = mod.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "steps" else None


def test_every_module_has_a_layer():
    assert [m for m in MODULES if m != "calibkit" and _layer(m) is None] == []


def test_imports_point_down():
    bad = [f"{a} -> {b}" for a, deps in GRAPH.items() for b in deps
           if b != "calibkit" and (a, b) not in ALLOWED
           and _layer(b) is not None and _layer(a) is not None and _layer(b) > _layer(a)]
    assert bad == [], "upward imports:\n" + "\n".join(sorted(bad))


def test_no_step_imports_another_step_or_the_simulator():
    bad = [f"{a} -> {b}" for a, deps in GRAPH.items() for b in deps if _step(a) and (
        (_step(b) and _step(b) != _step(a)) or b.startswith("calibkit.sim"))
        and (a, b) not in ALLOWED]
    assert bad == [], "\n".join(sorted(bad))


def test_the_package_root_re_exports_only_the_core():
    """``import calibkit`` (its version, its errors) is as low as the core it re-exports."""
    assert all(_layer(m) == 0 for m in GRAPH["calibkit"]), GRAPH["calibkit"]


def test_no_import_cycles():
    """Between packages (a package is its modules taken together), and between modules."""
    def cycles(graph):
        index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

        def visit(v):  # Tarjan's strongly connected components
            index[v] = low[v] = n[0]
            n[0] += 1
            stack.append(v)
            on.add(v)
            for w in graph.get(v, ()):
                if w not in index:
                    visit(w)
                    low[v] = min(low[v], low[w])
                elif w in on:
                    low[v] = min(low[v], index[w])
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))

        for v in list(graph):
            if v not in index:
                visit(v)
        return out

    def package(m):
        return m if (MODULES[m].name == "__init__.py") else m.rpartition(".")[0]

    pkg_graph = defaultdict(set)
    for a, deps in GRAPH.items():
        for b in deps - {b for (x, b) in ALLOWED if x == a}:  # the hooks above, lazy by design
            pa, pb = package(a), package(b)
            # a package's __init__ importing its own modules is not a cycle of packages
            if pa != pb and not pb.startswith(pa + ".") and not pa.startswith(pb + "."):
                pkg_graph[pa].add(pb)
    assert cycles(pkg_graph) == []


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_files_stay_short(path):
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(ROOT)} has {n} lines: split it by concept"


@pytest.mark.parametrize("path", sorted((ROOT / "notebooks").glob("*.ipynb")),
                         ids=lambda p: p.name)
def test_notebooks_are_thin_and_committed_without_outputs(path):
    nb = json.loads(path.read_text(encoding="utf-8"))
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert len(code) <= MAX_CELLS, f"{path.name}: {len(code)} code cells"
    for i, c in enumerate(code):
        src = "".join(c["source"]) if isinstance(c["source"], list) else c["source"]
        assert len(src.splitlines()) <= MAX_CELL_LINES, f"{path.name} code cell {i}"
        assert not c.get("outputs") and c.get("execution_count") is None, f"{path.name} {i}"
