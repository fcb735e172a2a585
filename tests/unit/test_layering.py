"""The floors of the package (design.md "Layout"): each module imports only from the floors it
may stand on, never up, never in a circle; `core` loads neither Drake nor the package's I/O."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "drake_avic"

# Floor of each module prefix (the longest matching prefix wins), lowest first. A module may
# import from its own floor and the floors below it; the import graph must still be acyclic.
FLOORS = {
    "drake_avic.core": 0,
    "drake_avic.io": 1,
    "drake_avic.arm": 2,
    "drake_avic.kinematics": 2,
    "drake_avic.config": 3,
    "drake_avic.law_factory": 4,
    "drake_avic.systems": 5,
    "drake_avic.station": 6,
    "drake_avic.controllers": 6,
    "drake_avic.learned": 7,
    "drake_avic.closed_loop": 8,
    "drake_avic.runner": 9,
    "drake_avic.hardware": 9,   # the real arm over LCM: uses the runner's pieces
    "drake_avic.experiments": 10,
    "drake_avic.cli": 11,
    "drake_avic": 11,           # the package's __init__
}


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _floor(module: str) -> int:
    prefix = max((p for p in FLOORS if module == p or module.startswith(p + ".")), key=len)
    return FLOORS[prefix]


def _imports(path: Path, known: set[str]) -> set[str]:
    """The package's modules that `path` imports anywhere (module level or inside a function)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        found |= {n for n in names if n in known}
    return found


def test_every_module_has_a_floor():
    assert all(_floor(m) is not None for m in _modules())


def test_no_import_runs_up_a_floor():
    modules = _modules()
    known = set(modules)
    upward = [f"{m} (floor {_floor(m)}) imports {i} (floor {_floor(i)})"
              for m, path in modules.items() for i in sorted(_imports(path, known))
              if _floor(i) > _floor(m) and not m.startswith(i + ".") and m != "drake_avic"]
    assert not upward, "\n".join(upward)


def test_no_import_circle():
    modules = _modules()
    known = set(modules)
    graph = {m: {i for i in _imports(p, known) if i != m and not m.startswith(i + ".")}
             for m, p in modules.items()}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node: str, stack: list[str]) -> bool:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycle.extend(stack[stack.index(nxt):] + [node, nxt] if nxt in stack else [node, nxt])
                return True
            if state.get(nxt) is None and visit(nxt, stack + [node]):
                return True
        state[node] = 2
        return False

    for m in sorted(graph):
        if state.get(m) is None and visit(m, []):
            break
    assert not cycle, " -> ".join(cycle)


def test_core_loads_no_drake_and_no_package_io():
    core = sorted(m for m in _modules() if m.startswith("drake_avic.core"))
    code = ("import importlib, sys\n"
            f"for name in {core!r}:\n"
            "    importlib.import_module(name)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'pydrake'"
            " or m.startswith('drake_avic.') and not m.startswith('drake_avic.core')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert len(core) > 20
    assert out.strip() == "[]", out
