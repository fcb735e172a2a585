"""Every port name of our systems is written once, where the system declares it (issue 35): the
diagrams that wire them use the systems' accessors (`get_<name>_input_port()`, pydrake's own
idiom), never the name again in a `GetInputPort("...")` / `GetOutputPort("...")`."""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "drake_avic"
_DECLARE = {"DeclareVectorInputPort", "DeclareVectorOutputPort", "DeclareAbstractInputPort",
            "DeclareAbstractOutputPort", "DeclareStateOutputPort"}
_LOOKUP = {"GetInputPort", "GetOutputPort"}
# Lookups on pydrake's own systems, whose port names may equal ours: (file, receiver variable).
_DRAKES_SYSTEMS = {("hardware.py", "driver")}     # SimIiwaDriver ("state", "torque", ...)


def _calls(tree: ast.AST, names: set[str]):
    """(function name, first argument's string literal, line, receiver variable or None) of the
    calls of `names`."""
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in names
                and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            receiver = node.func.value.id if isinstance(node.func.value, ast.Name) else None
            yield node.func.attr, node.args[0].value, node.lineno, receiver


def declared_port_names(folder: Path = PACKAGE / "systems") -> dict[str, str]:
    """Port name -> the systems file declaring it (a literal in a Declare*Port call)."""
    return {name: path.name for path in sorted(folder.glob("*.py"))
            for _, name, _, _ in _calls(ast.parse(path.read_text()), _DECLARE)}


def repeated_port_names(package: Path = PACKAGE) -> list[str]:
    """Every `GetInputPort("x")` / `GetOutputPort("x")` of a name our systems declare, as file:line."""
    declared = declared_port_names(package / "systems")
    return [f"{path.relative_to(package.parent)}:{line}: {call}({name!r}) (declared in {declared[name]})"
            for path in sorted(package.rglob("*.py"))
            for call, name, line, receiver in _calls(ast.parse(path.read_text()), _LOOKUP)
            if name in declared and (path.name, receiver) not in _DRAKES_SYSTEMS]


def test_the_systems_declare_their_ports_by_literal():
    names = declared_port_names()
    assert {"robot_state", "measured_wrench", "tool_pose", "collision_count", "reaction_forces"} <= set(names)


def test_no_port_name_of_ours_is_written_again():
    assert repeated_port_names() == []


def test_a_repeated_port_name_is_found(tmp_path):
    systems = tmp_path / "pkg" / "systems"
    systems.mkdir(parents=True)
    (systems / "thing.py").write_text("class Thing:\n    def __init__(self):\n"
                                      "        self._p = self.DeclareVectorInputPort('tool_pose', 6)\n")
    (tmp_path / "pkg" / "wiring.py").write_text("def wire(b, thing, src):\n"
                                                "    b.Connect(src, thing.GetInputPort('tool_pose'))\n"
                                                "    b.Connect(src, thing.GetInputPort('not_ours'))\n")
    assert repeated_port_names(tmp_path / "pkg") == ["pkg/wiring.py:2: GetInputPort('tool_pose') (declared in thing.py)"]
