"""The floors of the package (docs/architecture.md "Layout"): each module imports only from the floors
it may stand on, never up, never in a circle; `core` loads neither Drake nor the package's I/O.

`core` has floors of its own, lowest first: the basics (layout, vec3), the single-purpose kernels,
then motion → estimators → events → learning → laws, the order its imports run in: the contact beliefs
read motion's region width, the mode detector is built on the estimators' ModeLibrary, the contact
learner learns from both detectors' events, the laws use the estimators' forward models and modes.

Imports are read from the source: `import` and `from` (relative ones too), at module level or
inside a function, and the dynamic ones (`importlib.import_module`, `__import__`) whose target is
a string known statically (a literal, or an f-string or sum of literals and module constants). A
dynamic import whose target is known only at run time fails the test unless `DYNAMIC_IMPORTS`
lists it, with its reason and the registry of every name it can take; those modules' floors are
then checked like a static import's.
"""
from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "drake_avic"

# Floor of each module prefix (the longest matching prefix wins), lowest first. A module may
# import from its own floor and the floors below it; the import graph must still be acyclic.
# Every module of core is on one of core's sub-floors (0.x), named here, not on core's own.
FLOORS = {
    "drake_avic.core.layout": 0.0,         # the basics: every state's named vector
    "drake_avic.core.vec3": 0.0,           #   and the 3-vector sums of a tick
    "drake_avic.core.low_pass": 0.1,       # single-purpose kernels, each of one system or section
    "drake_avic.core.tool_load": 0.1,
    "drake_avic.core.task_space": 0.1,
    "drake_avic.core.sensor_faults": 0.1,
    "drake_avic.core.safety": 0.1,
    "drake_avic.core.force_fields": 0.1,
    "drake_avic.core.motion": 0.2,         # plans, profiles, retiming, transition schedules
    "drake_avic.core.estimators": 0.3,     # IGMM, forward models, modes, contact beliefs, approach speeds
    "drake_avic.core.events": 0.4,         # the collision and mode-transition detectors
    "drake_avic.core.learning": 0.5,       # the trial-to-trial loop over the detectors' events
    "drake_avic.core.laws": 0.6,           # the control laws
    "drake_avic.core": 0.6,                # core's __init__ only
    "drake_avic.io": 1,
    "drake_avic.arm": 2,
    "drake_avic.kinematics": 2,
    "drake_avic.config": 3,
    "drake_avic.law_factory": 4,
    "drake_avic.resolved": 5,   # the scenario resolved once: plan, controller plant, law, run size
    "drake_avic.systems": 5,
    "drake_avic.learned": 6,    # generic over the learning systems
    "drake_avic.station": 6,
    "drake_avic.controllers": 7,
    "drake_avic.closed_loop": 8,
    "drake_avic.runner": 9,
    "drake_avic.hardware": 9,   # the real arm over LCM: the controller stack beside the runner
    "drake_avic.experiments": 10,
    "drake_avic.cli": 11,
    "drake_avic": 11,           # the package's __init__
}

# Dynamic imports whose target is known only at run time: (importer, the target as written, as
# ast.unparse prints it) -> (why, "module.CONSTANT": the literal tuple of every name the one
# `{...}` of the target can take). Each name's module must exist; its floor is checked.
DYNAMIC_IMPORTS = {
    ("drake_avic.cli", "f'drake_avic.experiments.{args.experiment}'"):
        ("`reproduce NAME`: argparse's choices are registry.EXPERIMENTS (and 'all', handled before)",
         "drake_avic.experiments.registry.EXPERIMENTS"),
    ("drake_avic.experiments.report", "f'drake_avic.experiments.{name}'"):
        ("`reproduce all` (run_all): its names default to registry.EXPERIMENTS",
         "drake_avic.experiments.registry.EXPERIMENTS"),
}


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _floor_prefix(module: str) -> str:
    return max((p for p in FLOORS if module == p or module.startswith(p + ".")), key=len)


def _floor(module: str) -> float:
    return FLOORS[_floor_prefix(module)]


def _package_of(module: str, path: Path) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _constants(tree: ast.Module) -> dict[str, str]:
    """The module's top-level `NAME = <string known statically>` assignments."""
    out: dict[str, str] = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            target, value = node.targets[0], node.value
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None:
            target, value = node.target, node.value
        else:
            continue
        text = _static_string(value, out)
        if text is not None:
            out[target.id] = text
    return out


def _static_string(node: ast.expr, constants: dict[str, str]) -> str | None:
    """The string `node` always evaluates to, or None if only the run knows it."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.Name):
        return constants.get(node.id)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        left, right = _static_string(node.left, constants), _static_string(node.right, constants)
        return None if left is None or right is None else left + right
    if isinstance(node, ast.JoinedStr):
        parts = []
        for value in node.values:
            if isinstance(value, ast.FormattedValue):
                if value.conversion != -1 or value.format_spec is not None:
                    return None
                value = value.value
            part = _static_string(value, constants)
            if part is None:
                return None
            parts.append(part)
        return "".join(parts)
    return None


def _dynamic_calls(tree: ast.Module) -> list[ast.Call]:
    """The calls of importlib.import_module / __import__ (under any name they were imported as)."""
    modules = {"importlib"}            # names bound to the importlib module
    functions = {"__import__"}         # names bound to an import function
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules |= {a.asname for a in node.names if a.name == "importlib" and a.asname}
        elif isinstance(node, ast.ImportFrom) and node.module in ("importlib", "builtins") and node.level == 0:
            functions |= {a.asname or a.name for a in node.names if a.name in ("import_module", "__import__")}
    calls = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or not node.args:
            continue
        f = node.func
        if (isinstance(f, ast.Name) and f.id in functions
                or isinstance(f, ast.Attribute) and f.attr in ("import_module", "__import__")
                and isinstance(f.value, ast.Name) and f.value.id in modules | {"builtins"}):
            calls.append(node)
    return calls


def _dynamic_targets(call: ast.Call, constants: dict[str, str]) -> list[str] | None:
    """The modules a dynamic import loads, if known statically (a relative one resolved)."""
    target = _static_string(call.args[0], constants)
    if target is None:
        return None
    keywords = {k.arg: k.value for k in call.keywords}
    if target.startswith("."):
        package = keywords.get("package", call.args[1] if len(call.args) > 1 else None)
        package = None if package is None else _static_string(package, constants)
        if package is None:
            return None
        target = importlib.util.resolve_name(target, package)
    out = [target]
    fromlist = keywords.get("fromlist", call.args[3] if len(call.args) > 3 else None)
    if isinstance(fromlist, (ast.List, ast.Tuple)):
        names = [_static_string(e, constants) for e in fromlist.elts]
        out += [f"{target}.{n}" for n in names if n is not None]
    return out


def _registry(entry: str) -> tuple[str, ...]:
    """The literal tuple `module.CONSTANT` names (read from the source, not imported)."""
    module, _, constant = entry.rpartition(".")
    tree = ast.parse(_modules()[module].read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == constant for t in node.targets):
            return tuple(ast.literal_eval(node.value))
    raise AssertionError(f"{entry}: no such constant")


def _listed_targets(call: ast.Call, registry: str) -> list[str]:
    """The modules of a listed dynamic import: its one `{...}` replaced by each registry name."""
    values = call.args[0].values if isinstance(call.args[0], ast.JoinedStr) else []
    holes = [v for v in values if isinstance(v, ast.FormattedValue)]
    assert len(holes) == 1, f"{ast.unparse(call.args[0])}: a listed dynamic import has one {{...}}"
    out = []
    for name in _registry(registry):
        parts = [name if v is holes[0] else v.value for v in values]
        out.append("".join(parts))
    return out


def _dynamic_imports(module: str, path: Path) -> list[tuple[int, str, list[str] | None]]:
    """Each dynamic import of `module`: (line, its target as written, the modules it loads or None)."""
    tree = ast.parse(path.read_text())
    constants = _constants(tree)
    out = []
    for call in _dynamic_calls(tree):
        written = ast.unparse(call.args[0])
        targets = _dynamic_targets(call, constants)
        if targets is None and (module, written) in DYNAMIC_IMPORTS:
            targets = _listed_targets(call, DYNAMIC_IMPORTS[module, written][1])
        out.append((call.lineno, written, targets))
    return out


def _imports(module: str, path: Path, known: set[str]) -> set[str]:
    """The package's modules that `path` imports anywhere (module level or inside a function),
    the dynamic imports included."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = importlib.util.resolve_name("." * node.level + base, _package_of(module, path))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        found |= {n for n in names if n in known}
    for _, _, targets in _dynamic_imports(module, path):
        found |= {n for n in targets or () if n in known}
    return found


def test_every_module_has_a_floor():
    modules = _modules()
    assert all(_floor(m) is not None for m in modules)
    loose = [m for m in modules if m.startswith("drake_avic.core.") and _floor_prefix(m) == "drake_avic.core"]
    assert not loose, f"put these on one of core's floors in FLOORS: {loose}"


def test_every_dynamic_import_is_known_statically_or_listed():
    modules = _modules()
    unknown, listed_modules_missing, seen = [], [], set()
    for m, path in sorted(modules.items()):
        for line, written, targets in _dynamic_imports(m, path):
            rel = path.relative_to(PACKAGE.parent)
            if targets is None:
                unknown.append(f"{rel}:{line} imports {written}: not known statically; "
                               "make it a literal or list it in DYNAMIC_IMPORTS")
            elif (m, written) in DYNAMIC_IMPORTS:
                seen.add((m, written))
                listed_modules_missing += [f"{rel}:{line}: {t} (from {DYNAMIC_IMPORTS[m, written][1]})"
                                           for t in targets if t not in modules]
    assert not unknown, "\n".join(unknown)
    assert not listed_modules_missing, "no such module:\n" + "\n".join(listed_modules_missing)
    stale = set(DYNAMIC_IMPORTS) - seen
    assert not stale, f"DYNAMIC_IMPORTS lists imports no module makes: {sorted(stale)}"


def test_the_layering_sees_relative_and_dynamic_imports(tmp_path):
    source = tmp_path / "m.py"
    source.write_text("import importlib\nfrom importlib import import_module as im\nfrom .. import layout\n"
                      "PREFIX = 'drake_avic.'\n"
                      "def f(name):\n"
                      "    importlib.import_module('drake_avic.runner')\n"
                      "    im(PREFIX + 'cli')\n"
                      "    __import__(f'{PREFIX}io', fromlist=['results'])\n"
                      "    importlib.import_module(f'drake_avic.{name}')\n")
    known = {"drake_avic.core.layout", "drake_avic.runner", "drake_avic.cli", "drake_avic.io",
             "drake_avic.io.results"}
    assert _imports("drake_avic.core.motion.m", source, known) == known
    assert [t for _, _, t in _dynamic_imports("drake_avic.core.motion.m", source)][-1] is None


def test_no_import_runs_up_a_floor():
    modules = _modules()
    known = set(modules)
    upward = [f"{m} (floor {_floor(m)}) imports {i} (floor {_floor(i)})"
              for m, path in modules.items() for i in sorted(_imports(m, path, known))
              if _floor(i) > _floor(m) and not m.startswith(i + ".") and m != "drake_avic"]
    assert not upward, "\n".join(upward)


def test_no_import_circle():
    modules = _modules()
    known = set(modules)
    graph = {m: {i for i in _imports(m, p, known) if i != m and not m.startswith(i + ".")}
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
