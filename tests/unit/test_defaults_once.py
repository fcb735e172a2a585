"""Every default of the scenario's `controller:` section is written once (issue 35, item 3).

The definitions are read from the source with `ast`: a *definition* is a literal default (a
number, a string, or a tuple or list of them) of a dataclass field or of a function's keyword
argument named like a controller parameter, or a literal passed by keyword in the law factory or
the registry (a default decided there). Two definitions of one parameter fail the test, whatever
their values.

The parameters are the fields of `config.schema.Controller` and of every registered law's params
dataclass, and the keywords a factory passes a literal to. A name is compared without its law's
prefix (`mrac_omega` is MRAC's `omega`) and in the scenario's spelling (`error_midpoint` is
`error_midpoint_N`, `SPELLINGS`). Inside a law module (`core/laws/X.py`) a name is that module's
(two laws may both have a `rate`); in the schema, the factory, the host's `core/task_space.py`
and the systems it is everyone's. Port names are left out.
"""
from __future__ import annotations

import ast
import dataclasses
import importlib.util
from pathlib import Path
from typing import Iterator, NamedTuple

PACKAGE = Path(__file__).resolve().parents[2] / "drake_avic"
LAWS = PACKAGE / "core" / "laws"
#: Where a literal passed by keyword is a default decided there (every call, not only definitions).
FACTORIES = (PACKAGE / "law_factory.py", LAWS / "registry.py")
#: The laws' spellings of the scenario's names (a constructor's keyword -> the section's field).
SPELLINGS = {"error_midpoint": "error_midpoint_N", "damping": "damping_rule", "n_components": "components"}


def scanned_files() -> list[Path]:
    files = [PACKAGE / "config" / "schema.py", PACKAGE / "core" / "task_space.py", *sorted(LAWS.glob("*.py")),
             *sorted((PACKAGE / "systems").glob("*.py")), *FACTORIES]
    return [f for f in files if f.is_file()]


_CALL = "a call"


class Definition(NamedTuple):
    name: str          # as written
    value: object
    path: Path
    line: int
    where: str         # the class or function it is a default of


def _literal(node: ast.AST) -> object | None:
    """The value of a literal default (numbers, strings, -x, tuples and lists of them, `_vec(...)`,
    `field(default=...)`, `field(default_factory=lambda: [...])`), else None."""
    if isinstance(node, ast.Constant) and type(node.value) in (int, float, str):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        inner = _literal(node.operand)
        return -inner if isinstance(inner, (int, float)) else None
    if isinstance(node, (ast.Tuple, ast.List)):
        values = [_literal(e) for e in node.elts]
        return tuple(values) if values and any(v is not None for v in values) else None
    if isinstance(node, ast.Lambda):
        return _literal(node.body)
    if isinstance(node, ast.Call):
        name = getattr(node.func, "id", getattr(node.func, "attr", None))
        if name == "_vec":
            return _literal(ast.Tuple(elts=list(node.args)))
        if name == "field":
            for kw in node.keywords:
                if kw.arg in ("default", "default_factory"):
                    return _literal(kw.value)
    return None


def definitions(source: str, path: Path) -> Iterator[Definition]:
    """The literal defaults in `source`: dataclass fields (any annotated class attribute), keyword
    arguments of functions and, in a factory, literals passed by keyword."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            for stmt in node.body:
                if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name) and stmt.value is not None:
                    if (value := _literal(stmt.value)) is not None:
                        yield Definition(stmt.target.id, value, path, stmt.lineno, node.name)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            args = node.args
            positional = args.posonlyargs + args.args
            pairs = list(zip(positional[len(positional) - len(args.defaults):], args.defaults))
            pairs += [(a, d) for a, d in zip(args.kwonlyargs, args.kw_defaults) if d is not None]
            for arg, default in pairs:
                if (value := _literal(default)) is not None:
                    yield Definition(arg.arg, value, path, default.lineno, f"{node.name}()")
        elif isinstance(node, ast.Call) and path in FACTORIES:
            for kw in node.keywords:
                if kw.arg and (value := _literal(kw.value)) is not None:
                    yield Definition(kw.arg, value, path, kw.value.lineno, _CALL)


def _module_defines(path: Path, name: str) -> bool:
    return any(isinstance(n, ast.ClassDef) and n.name == name for n in ast.walk(ast.parse(path.read_text())))


def parameter_names() -> tuple[set[str], tuple[str, ...]]:
    """The controller parameters' names (the schema's Controller and every registered law's params)
    and the law kinds (their prefixes in the flat form)."""
    from drake_avic.config.schema import Controller

    names = {f.name for f in dataclasses.fields(Controller)}
    if importlib.util.find_spec("drake_avic.core.laws.registry") is None:      # before the registry
        from drake_avic.config.schema import CONTROLLER_KINDS
        return names, tuple(CONTROLLER_KINDS)
    from drake_avic.core.laws.registry import LAWS as REGISTERED

    for spec in REGISTERED.values():
        names |= {f.name for f in dataclasses.fields(spec.params)}
    return names, tuple(REGISTERED)


def parameter_key(name: str, kinds: tuple[str, ...]) -> str:
    """A parameter's name without its law's prefix, in the scenario's spelling."""
    for kind in sorted(kinds, key=len, reverse=True):
        if name.startswith(kind + "_"):
            name = name[len(kind) + 1:]
            break
    return SPELLINGS.get(name, name)


def duplicates(found: list[Definition], names: set[str], kinds: tuple[str, ...]) -> list[str]:
    """One line per parameter defined more than once (in the same law module, or anywhere when a
    definition is outside the law modules)."""
    keys = {parameter_key(n, kinds) for n in names}
    keys |= {parameter_key(d.name, kinds) for d in found if d.where == _CALL}   # a factory's literal names one
    by_key: dict[str, list[Definition]] = {}
    for d in found:
        if (key := parameter_key(d.name, kinds)) in keys:
            by_key.setdefault(key, []).append(d)
    problems = []
    for key, defs in sorted(by_key.items()):
        shared = [d for d in defs if d.path.parent != LAWS]
        for module in {d.path for d in defs if d.path.parent == LAWS}:
            group = shared + [d for d in defs if d.path == module]
            if len(group) > 1:
                problems.append(_line(key, group))
        if not any(d.path.parent == LAWS for d in defs) and len(shared) > 1:
            problems.append(_line(key, shared))
    return sorted(set(problems))


def _line(key: str, group: list[Definition]) -> str:
    places = ", ".join(f"{_short(d.path)}:{d.line} {d.where} {d.name}={d.value!r}"
                       for d in sorted(group, key=lambda d: (str(d.path), d.line)))
    return f"{key}: {places}"


def _short(path: Path) -> str:
    return str(path.relative_to(PACKAGE.parent)) if path.is_relative_to(PACKAGE.parent) else path.name


def all_definitions() -> list[Definition]:
    return [d for path in scanned_files() for d in definitions(path.read_text(), path)]


def test_every_controller_default_is_defined_once():
    names, kinds = parameter_names()
    problems = duplicates(all_definitions(), names, kinds)
    assert not problems, "defined more than once:\n" + "\n".join(problems)


def test_the_scan_sees_each_laws_defaults():
    """The scan is not vacuous: every registered law's literal default is found, in its module."""
    from drake_avic.core.laws.registry import LAWS as REGISTERED

    found = all_definitions()
    for kind, spec in REGISTERED.items():
        module = Path(importlib.util.find_spec(spec.params.__module__).origin)
        assert _module_defines(module, spec.params.__name__)
        for f in dataclasses.fields(spec.params):
            if isinstance(f.default, (int, float, str)):
                assert any(d.path == module and d.name == f.name and d.value == f.default for d in found), \
                    f"{kind}.{f.name} = {f.default!r} not found in {module.name}"


def test_the_scan_finds_a_default_written_twice(tmp_path):
    """A schema field and a constructor's keyword of one parameter (in the flat form's name and the
    law's), and one parameter twice in a law module, are reported; two laws' `rate` are not."""
    schema, law, other = tmp_path / "schema.py", LAWS / "x.py", LAWS / "y.py"
    found = [*definitions("@dataclass\nclass C:\n    mrac_omega: float = 1.5\n", schema),
             *definitions("class L:\n    def __init__(self, omega: float = 1.5, rate=(50.0, KMAX)): ...\n"
                          "def f(rate=2.0): ...\n", law),
             *definitions("class M:\n    def __init__(self, rate=3.0): ...\n", other)]
    problems = duplicates(found, {"mrac_omega", "rate"}, ("mrac",))
    assert len(problems) == 2, problems
    assert problems[0].startswith("omega: ") and "mrac_omega=1.5" in problems[0] and "omega=1.5" in problems[0]
    assert problems[1].startswith("rate: ") and "(50.0, None)" in problems[1] and "y.py" not in problems[1]
