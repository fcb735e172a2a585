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


# Logged vectors stored as two halves: log name -> (first half, second half).
_SPLIT = {"robot_state": ("joint_positions", "joint_velocities"),
          "measured_wrench": ("measured_force", "measured_torque")}


@dataclass
class ClosedLoop:
    """The closed-loop diagram of a scenario and its two halves."""

    diagram: Diagram
    station: Station
    controls: ControllerStack
    loggers: dict[str, VectorLogSink] = field(default_factory=dict)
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
                period_s: float) -> dict[str, VectorLogSink]:
    """Loggers, every `period_s`, of the arm's state and the measured wrench (the world's
    ports), the commanded joint torques and every signal the controller stack exports."""
    sources = {name: stack.GetOutputPort(name) for name in controls.signals}
    sources["joint_torques"] = stack.GetOutputPort(TORQUE_PORT)
    sources["robot_state"] = world.GetOutputPort(STATE_PORT)
    sources["measured_wrench"] = world.GetOutputPort(WRENCH_PORT)
    return {name: LogVectorOutput(port, builder, period_s) for name, port in sources.items()}


def read_logs(loggers: dict[str, VectorLogSink], root_context: Context) -> dict[str, np.ndarray]:
    """Every logged signal by name, one row per sample; `t` the sample times. The arm's
    state is split into `joint_positions` and `joint_velocities`, the measured wrench into
    `measured_force` and `measured_torque`."""
    out: dict[str, np.ndarray] = {}
    for name, logger in loggers.items():
        log = logger.FindLog(root_context)
        out.setdefault("t", log.sample_times().copy())
        data = log.data().T.copy()
        if name in _SPLIT:
            n = data.shape[1] // 2
            out[_SPLIT[name][0]], out[_SPLIT[name][1]] = data[:, :n], data[:, n:]
        else:
            out[name] = data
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
