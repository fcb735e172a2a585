"""The ``.. pydrake_system::`` directive of Drake's own docs, rendered as a small block.

A LeafSystem's class docstring lists its ports as pydrake's systems do::

    .. pydrake_system::

        name: ModeDetector
        input_ports:
        - measured_force
        output_ports:
        - mode

Drake draws an SVG block diagram; this renders the same YAML as a literal block with the
inputs on the left and the outputs on the right. A body that is not that YAML (no ``name``, a
key other than the three, a port that is not a string) is a warning, so ``make docs`` (``-W``)
fails on it.
"""
from __future__ import annotations

import yaml
from docutils import nodes
from sphinx.util.docutils import SphinxDirective

KEYS = {"name", "input_ports", "output_ports"}


def _ports(spec: dict, key: str) -> list[str]:
    ports = spec.get(key) or []
    if not isinstance(ports, list) or not all(isinstance(p, str) and p for p in ports):
        raise ValueError(f"{key} must be a list of port names")
    return ports


def block(name: str, inputs: list[str], outputs: list[str]) -> str:
    """The system as text: a box named `name`, its inputs entering on the left, its outputs
    leaving on the right."""
    rows = max(len(inputs), len(outputs), 1)
    inner = len(name) + 4
    left = max((len(p) for p in inputs), default=0)
    pad = " " * (left + 4 if inputs else 0)
    lines = [pad + "┌" + "─" * inner + "┐"]
    middle = rows // 2
    for i in range(rows):
        port_in = inputs[i] if i < len(inputs) else ""
        port_out = outputs[i] if i < len(outputs) else ""
        head = (port_in.ljust(left) + " ──▶" if port_in else " " * len(pad))
        label = name.center(inner) if i == middle else " " * inner
        tail = ("──▶ " + port_out) if port_out else ""
        lines.append(head + "│" + label + "│" + tail)
    lines.append(pad + "└" + "─" * inner + "┘")
    return "\n".join(line.rstrip() for line in lines)


class PydrakeSystem(SphinxDirective):
    has_content = True

    def run(self) -> list[nodes.Node]:
        text = "\n".join(self.content)
        try:
            spec = yaml.safe_load(text)
            if not isinstance(spec, dict) or not isinstance(spec.get("name"), str):
                raise ValueError("needs a `name:` and the port lists")
            unknown = set(spec) - KEYS
            if unknown:
                raise ValueError(f"unknown keys {sorted(unknown)} (allowed: {sorted(KEYS)})")
            inputs, outputs = _ports(spec, "input_ports"), _ports(spec, "output_ports")
        except (yaml.YAMLError, ValueError) as exc:
            message = str(exc).splitlines()[0]
            return [self.state.document.reporter.warning(
                f"pydrake_system: {message}", line=self.lineno)]
        diagram = nodes.literal_block(text, block(spec["name"], inputs, outputs))
        diagram["classes"].append("pydrake-system")
        return [diagram]


def setup(app):
    app.add_directive("pydrake_system", PydrakeSystem)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
