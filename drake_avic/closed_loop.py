"""One call for the whole closed loop of a scenario: the world and the controller stack,
connected by port name, with every signal logged.

    from drake_avic.closed_loop import build_closed_loop
    loop = build_closed_loop(scenario)
    simulator = Simulator(loop.diagram)
    loop.set_initial_state(simulator.get_mutable_context())
    simulator.AdvanceTo(5.0)
    loop.logs(simulator.get_context())["measured_force"]
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from drake_avic import learned
from drake_avic.arm import make_controller_plant
from drake_avic.config import Scenario, initial_positions
from drake_avic.controllers import STATE_PORT, TORQUE_PORT, WRENCH_PORT, ControllerStack, build_controller
from drake_avic.station import Station, build_station


@dataclass
class SignalLog:
    """One VectorLogSink recording several signals end to end (name -> slice of its vector)."""

    sink: VectorLogSink
    slices: dict[str, slice]


def log_port(builder: DiagramBuilder, port, period_s: float, slices: dict[str, slice] | None = None,
             name: str = "") -> SignalLog:
    """A SignalLog of `port` every `period_s` (no `slices`: the whole vector as `name`)."""
    return SignalLog(LogVectorOutput(port, builder, period_s), slices or {name: slice(0, port.size())})


def halves(first: str, second: str, size: int) -> dict[str, slice]:
    """Slices naming the two halves of a vector of `size`."""
    return {first: slice(0, size // 2), second: slice(size // 2, size)}


@dataclass
class ClosedLoop:
    """The closed-loop diagram of a scenario and its two halves."""

    diagram: Diagram
    station: Station
    controls: ControllerStack
    loggers: dict[str, SignalLog] = field(default_factory=dict)
    learned: dict[str, np.ndarray] = field(default_factory=dict)   # carried from trial to trial

    def set_initial_state(self, root_context: Context, trial: int = 1) -> None:
        """A trial's initial state: the arm at rest at its initial positions, trial `trial`'s
        sensor noise stream, and what was learned so far (`learned`, see `learned.write`);
        every other state starts at its default (a new trial's memory)."""
        self.station.set_initial_state(root_context, trial)
        learned.write(self.controls, root_context, self.learned)

    def logs(self, root_context: Context) -> dict[str, np.ndarray]:
        """Every logged signal by name (`read_logs`)."""
        return read_logs(self.loggers, root_context)


def add_loggers(builder: DiagramBuilder, world: Diagram, stack: Diagram, controls: ControllerStack,
                period_s: float) -> dict[str, SignalLog]:
    """Loggers, every `period_s`, of the arm's state and the measured wrench (the world's
    ports), the commanded joint torques and every signal the controller stack exports: one
    per system, of its `SIGNALS_PORT` (`ControllerStack.signal_groups`)."""
    state, wrench = world.GetOutputPort(STATE_PORT), world.GetOutputPort(WRENCH_PORT)
    loggers = {STATE_PORT: log_port(builder, state, period_s,
                                    halves("joint_positions", "joint_velocities", state.size())),
               WRENCH_PORT: log_port(builder, wrench, period_s, halves("measured_force", "measured_torque", 6))}
    for group, slices in controls.signal_groups.items():
        loggers[group] = log_port(builder, stack.GetOutputPort(group), period_s, slices)
    return loggers


def read_logs(loggers: dict[str, SignalLog], root_context: Context) -> dict[str, np.ndarray]:
    """Every logged signal by name, one row per sample; `t` the sample times."""
    out: dict[str, np.ndarray] = {}
    for logger in loggers.values():
        log = logger.sink.FindLog(root_context)
        out.setdefault("t", log.sample_times().copy())
        data = log.data()
        for name, sl in logger.slices.items():
            out[name] = data[sl].T.copy()
    return out


def build_closed_loop(scenario: Scenario, meshcat: Meshcat | None = None, *, controller_kind: str | None = None,
                      log: bool = True, source: str = "<scenario>") -> ClosedLoop:
    """The station (`build_station`) and the controller stack (`build_controller`) of a
    scenario, joined by port name. `controller_kind` overrides `scenario.controller.kind`;
    with `log` the arm's state, the measured wrench and every signal the controller stack
    exports are logged at the control rate."""
    builder = DiagramBuilder()
    controller_plant = make_controller_plant(scenario.tool)
    q0 = initial_positions(scenario, controller_plant, source)
    station = build_station(scenario, meshcat, q0, source)
    controls = build_controller(scenario, controller_plant, q0, controller_kind=controller_kind, source=source)
    world = builder.AddNamedSystem("station", station.diagram)
    stack = builder.AddNamedSystem("controls", controls.diagram)
    for port in (STATE_PORT, WRENCH_PORT):
        builder.Connect(world.GetOutputPort(port), stack.GetInputPort(port))
    builder.Connect(stack.GetOutputPort(TORQUE_PORT), world.GetInputPort(TORQUE_PORT))

    loggers = add_loggers(builder, world, stack, controls, 1.0 / scenario.controller.control_rate_hz) if log else {}
    diagram = builder.Build()
    diagram.set_name(scenario.name)
    return ClosedLoop(diagram=diagram, station=station, controls=controls, loggers=loggers)
