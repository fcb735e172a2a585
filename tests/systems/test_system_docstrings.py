"""Every system of drake_avic.systems documents its ports as pydrake's own systems do: a
`.. pydrake_system::` block in its class docstring, listing exactly the ports of the system as
built, in their order.

A block's entry is a port name, or one of two forms for ports that not every build has:
`name (when ...)`, a port some builds have (each such entry must be seen in at least one build
here), and `<law.INPUTS>` / `<law.OUTPUTS>`, the ports of the law a `TaskSpaceController` hosts.
"""
from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import textwrap

import pytest
import yaml

pytest.importorskip("pydrake")

from pydrake.systems.framework import Diagram, LeafSystem  # noqa: E402

import drake_avic.systems as systems_package  # noqa: E402

_ENTRY = re.compile(r"(\w+)(?: \((.+)\))?")
_LAW_PORTS = {"<law.INPUTS>": lambda system: list(system.law.INPUTS),
              "<law.OUTPUTS>": lambda system: list(system.law.OUTPUTS)}


def system_classes() -> dict[str, type]:
    """Every LeafSystem and Diagram class defined in a module of drake_avic.systems, by name."""
    out = {}
    for info in pkgutil.iter_modules(systems_package.__path__):
        module = importlib.import_module(f"{systems_package.__name__}.{info.name}")
        for name, cls in vars(module).items():
            if inspect.isclass(cls) and cls.__module__ == module.__name__ and issubclass(cls, (LeafSystem, Diagram)):
                out[name] = cls
    return out


def pydrake_system_block(cls: type) -> dict:
    """The YAML of the `.. pydrake_system::` block of the class's own docstring."""
    doc = inspect.cleandoc(cls.__dict__.get("__doc__") or "")
    lines = doc.splitlines()
    starts = [i for i, line in enumerate(lines) if line.strip() == ".. pydrake_system::"]
    assert len(starts) == 1, f"{cls.__name__}: {len(starts)} pydrake_system blocks in its docstring"
    start = starts[0]
    indent = len(lines[start]) - len(lines[start].lstrip())
    body = []
    for line in lines[start + 1:]:
        if line.strip() and len(line) - len(line.lstrip()) <= indent:
            break
        body.append(line)
    spec = yaml.safe_load(textwrap.dedent("\n".join(body)))
    assert set(spec) <= {"name", "input_ports", "output_ports"} and spec.get("name") == cls.__name__, spec
    return spec


def _expected(system, entries: list[str]) -> list[tuple[str, str | None]]:
    """(port name, the condition when it is there or None) per entry, the law's ports expanded."""
    out = []
    for entry in entries:
        if entry in _LAW_PORTS:
            out += [(name, None) for name in _LAW_PORTS[entry](system)]
        else:
            match = _ENTRY.fullmatch(entry)
            assert match, f"{type(system).__name__}: {entry!r} is neither a port name nor 'name (when ...)'"
            out.append((match[1], match[2]))
    return out


def matched(system, entries: list[str], ports: list[str]) -> set[str] | None:
    """The conditional entries present when `entries` list exactly `ports`, in order; None when not."""
    present, i = set(), 0
    for name, condition in _expected(system, entries):
        if i < len(ports) and ports[i] == name:
            i += 1
            if condition is not None:
                present.add(name)
        elif condition is None:
            return None
    return present if i == len(ports) else None


def _ports(system) -> tuple[list[str], list[str]]:
    return ([system.get_input_port(i).get_name() for i in range(system.num_input_ports())],
            [system.get_output_port(i).get_name() for i in range(system.num_output_ports())])


def _ours(diagram: Diagram) -> list:
    """Our systems in `diagram`, at any depth (a Diagram of ours, TaskPlanSource, included)."""
    out = []
    for system in diagram.GetSystems():
        if type(system).__module__.startswith(systems_package.__name__):
            out.append(system)
        if isinstance(system, Diagram):
            out += _ours(system)
    return out


@pytest.fixture(scope="module")
def built() -> dict[str, list]:
    """Class name -> every instance in the builds that between them have each system and each
    optional port: multi_collision (the full framework, contact handling), porridge with sensor
    noise (a force field, AVIC without contact handling, the sensor's noise input), and the LCM
    path against the simulated arm with the wrench from the external torques and from a
    force-torque sensor (the status stream's StatusFreeze)."""
    from pydrake.lcm import DrakeLcm

    from drake_avic.closed_loop import build_closed_loop
    from drake_avic.config import load_scenario, parse_scenario
    from drake_avic.hardware import build_lcm_closed_loop
    from drake_avic.io.resources import builtin_diagrams, resolve_scenario_path

    diagrams = [build_closed_loop(load_scenario(builtin_diagrams()[name], overrides)).diagram
                for name, overrides in (("multi_collision", ()), ("porridge", ("sensor.force_noise_std=0.5",)))]
    path = resolve_scenario_path("sliding_surfaces")
    for overrides in ([], ["sensor.lcm_channel=FT_SENSOR"]):
        scenario = parse_scenario(path.read_text(), str(path), overrides)
        diagrams.append(build_lcm_closed_loop(scenario, DrakeLcm("memq://"), sim_robot=True, status_cut_s=1.0).diagram)
    out: dict[str, list] = {}
    for diagram in diagrams:
        for system in _ours(diagram):
            out.setdefault(type(system).__name__, []).append(system)
    return out


def test_every_system_class_is_built_here(built):
    assert set(built) == set(system_classes())


@pytest.mark.parametrize("name", sorted(system_classes()))
def test_the_docstring_lists_the_ports_in_pydrake_form(built, name):
    spec = pydrake_system_block(system_classes()[name])
    present: dict[str, set[str]] = {"input_ports": set(), "output_ports": set()}
    for system in built[name]:
        for key, ports in zip(("input_ports", "output_ports"), _ports(system)):
            entries = spec.get(key) or []
            found = matched(system, entries, ports)
            assert found is not None, f"{name} {system.get_name()!r}: the docstring's {key} {entries} " \
                                      f"are not its ports {ports}"
            present[key] |= found
    for key, found in present.items():
        conditional = {n for n, condition in _expected(built[name][0], spec.get(key) or []) if condition}
        assert conditional == found, f"{name}: {sorted(conditional - found)} never built here"


def test_a_wrong_block_is_caught():
    """A port missing, one too many, two swapped: each fails the match; a conditional one may be absent."""
    class Law:
        INPUTS, OUTPUTS = {"mode": (1, 0.0)}, {}

    class Host:
        law = Law()

    entries = ["robot_state", "<law.INPUTS>", "noise (when noisy)", "signals"]
    assert matched(Host, entries, ["robot_state", "mode", "signals"]) == set()
    assert matched(Host, entries, ["robot_state", "mode", "noise", "signals"]) == {"noise"}
    for ports in (["robot_state", "signals"], ["robot_state", "mode", "signals", "extra"],
                  ["mode", "robot_state", "signals"]):
        assert matched(Host, entries, ports) is None, ports
