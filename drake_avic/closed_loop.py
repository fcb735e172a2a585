"""One call for the whole closed loop of a scenario: the world and the controller stack,
connected by port name, with every signal logged; and a trial's life in it.

    from drake_avic.closed_loop import build_closed_loop
    loop = build_closed_loop(scenario)
    simulator = Simulator(loop.diagram)
    loop.begin_trial(simulator.get_mutable_context())      # trial 1, nothing learned yet
    simulator.AdvanceTo(5.0)
    loop.logs(simulator.get_context())["measured_force"]
    entry, learned = loop.end_trial(simulator.get_context())   # the next trial starts from `learned`
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from drake_avic.config import Scenario
from drake_avic.io import metrics
from drake_avic.controllers import STATE_PORT, TORQUE_PORT, WRENCH_PORT, ControllerStack, build_controller
from drake_avic.learned import Learned
from drake_avic.resolved import ResolvedScenario, resolve
from drake_avic.station import TRUE_WRENCH_PORT, Station, build_station

MAX_TRACKING_ERROR_M = 0.25    # beyond this a trial has diverged
JOINT_LIMIT_MARGIN_RAD = 1e-3  # SAP holds a joint at its limit: reaching it fails the trial


class JointLimitPeaks:
    """The worst ratio of each joint's |velocity| and |torque| to its limit over a trial, and
    when, as the monitor sees them every step (`ClosedLoop.monitor`). The plant's own limits:
    `GetVelocityUpperLimits()` (the iiwa14's rated joint speeds) and the actuators' `effort_limit()`.
    The torque is the one the plant is given, the controller's command after its saturation at
    the effort limits (`task_space_controller`): its ratio is at most 1, and 1 where the
    controller asked for more than the joint can give."""

    def __init__(self, velocity_limits: np.ndarray, effort_limits: np.ndarray) -> None:
        self.limits = {"velocity": np.asarray(velocity_limits, float), "torque": np.asarray(effort_limits, float)}
        self.ratio = {kind: np.zeros(len(lim)) for kind, lim in self.limits.items()}
        self.t = {kind: np.zeros(len(lim)) for kind, lim in self.limits.items()}

    def update(self, t: float, v: np.ndarray, tau: np.ndarray) -> None:
        for kind, value in (("velocity", v), ("torque", tau)):
            ratio, worst = np.abs(value) / self.limits[kind], self.ratio[kind]
            higher = ratio > worst
            if higher.any():
                worst[higher] = ratio[higher]
                self.t[kind][higher] = t

    def fields(self) -> dict:
        """summary.json's `peak_joint_velocity_ratio`, `peak_joint_torque_ratio` and
        `joint_limit_peaks` (docs/formats.md)."""
        peaks = {kind: [{"joint": j + 1, "ratio": float(self.ratio[kind][j]), "t": float(self.t[kind][j]),
                         "limit": float(self.limits[kind][j])} for j in range(len(self.limits[kind]))]
                 for kind in self.limits}
        return {"peak_joint_velocity_ratio": float(np.max(self.ratio["velocity"])),
                "peak_joint_torque_ratio": float(np.max(self.ratio["torque"])),
                "joint_limit_peaks": peaks}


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
    """The closed-loop diagram of a scenario, its two halves, and a trial's life in it: a trial
    begins in a new Context (`begin_trial`) and ends (`end_trial`) with its summary fields and
    what has been learned, which the next trial begins from."""

    diagram: Diagram
    resolved: ResolvedScenario
    station: Station
    controls: ControllerStack
    loggers: dict[str, SignalLog] = field(default_factory=dict)
    limit_peaks: JointLimitPeaks | None = None       # the trial's, while a `monitor` watches it

    def begin_trial(self, root_context: Context, trial: int = 1, learned: Learned = Learned()) -> None:
        """A trial's initial state: the arm at rest at its initial positions, trial `trial`'s
        sensor noise stream, and what was learned so far; every other state starts at its
        default (a new trial's memory). With Meshcat, the trial's recording starts."""
        self.station.set_initial_state(root_context, trial)
        self.limit_peaks = None                      # a new trial: its monitor (`monitor`) measures again
        self.controls.begin_trial(root_context, learned)
        if self.station.visualizer is not None:
            self.station.visualizer.DeleteRecording()
            self.station.visualizer.StartRecording()

    def end_trial(self, root_context: Context) -> tuple[dict, Learned]:
        """The finished trial's summary fields from the controller stack (`ControllerStack.end_trial`)
        and, when a `monitor` watched it, its joints' peak ratios to their limits
        (`JointLimitPeaks.fields`); and what has been learned after it. With Meshcat, the trial's
        recording is published."""
        if self.station.visualizer is not None:
            self.station.visualizer.StopRecording()
            self.station.visualizer.PublishRecording()
        ended, learned = self.controls.end_trial(root_context)
        if self.limit_peaks is not None:
            ended = {**ended, **self.limit_peaks.fields()}
        return ended, learned

    def plan_end_s(self, root_context: Context) -> float:
        """When the (re-timed) plan ends, as the trial of `root_context` has it so far."""
        return self.controls.plan_end_s(root_context)

    def monitor(self, on_time: Callable[[float], None] | None = None):
        """A Simulator monitor that fails the trial on a non-finite state, a joint at its limit or
        a tool MAX_TRACKING_ERROR_M from the plan, naming it and when; `on_time(t)` is told each step.
        Every step it also records each joint's |velocity| and |torque| against its limit
        (`limit_peaks`, a new JointLimitPeaks): a trial over them runs on and is judged not
        succeeded (`metrics.failed_criteria`), so its summary shows how far over, where and when."""
        plant, iiwa = self.station.plant, self.station.iiwa
        lower = plant.GetPositionLowerLimits() + JOINT_LIMIT_MARGIN_RAD
        upper = plant.GetPositionUpperLimits() - JOINT_LIMIT_MARGIN_RAD
        peaks = self.limit_peaks = JointLimitPeaks(
            plant.GetVelocitiesFromArray(iiwa, plant.GetVelocityUpperLimits()),
            [plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices(iiwa)])
        actuation = plant.get_actuation_input_port(iiwa)

        def monitor(root_context):
            plant_ctx = plant.GetMyContextFromRoot(root_context)
            q = plant.GetPositions(plant_ctx, iiwa)
            v = plant.GetVelocities(plant_ctx, iiwa)
            t = root_context.get_time()
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
                return EventStatus.Failed(plant, f"non-finite robot state at t = {t:.3f} s")
            bad = np.flatnonzero((q < lower) | (q > upper))
            if bad.size:
                j = bad[0]
                return EventStatus.Failed(plant, f"joint {j + 1} reached its limit ({q[j]:.3f} rad) "
                                                 f"at t = {t:.3f} s")
            peaks.update(t, v, actuation.Eval(plant_ctx))
            err = np.linalg.norm(self.controls.desired_position(root_context) - self.station.tool_position(plant_ctx))
            if err > MAX_TRACKING_ERROR_M:
                return EventStatus.Failed(plant, f"diverged: tool {err:.3f} m from the plan at t = {t:.3f} s")
            if on_time is not None:
                on_time(t)
            return EventStatus.Succeeded()
        return monitor

    def logs(self, root_context: Context) -> dict[str, np.ndarray]:
        """Every logged signal by name (`read_logs`)."""
        return read_logs(self.loggers, root_context)

    def dump_learned(self, learned: Learned) -> dict:
        """learned_state.json's parts of `learned`."""
        return self.controls.dump_learned(learned)

    def load_learned(self, state: dict) -> Learned:
        """The learned state of a learned_state.json's content; raises the parts' errors
        (KeyError, ValueError, ...) when it does not fit this controller stack."""
        return self.controls.load_learned(state)


def add_loggers(builder: DiagramBuilder, world: Diagram, stack: Diagram, controls: ControllerStack,
                period_s: float) -> dict[str, SignalLog]:
    """Loggers, every `period_s`, of the arm's state and the measured wrench (the world's
    ports), the commanded joint torques and every signal the controller stack exports: one
    per system, of its `SIGNALS_PORT` (`ControllerStack.signal_groups`); and where the world
    has it (the simulated station), the physics' wrench on the tool (`contact_force`, `contact_torque`)."""
    state, wrench = world.GetOutputPort(STATE_PORT), world.GetOutputPort(WRENCH_PORT)
    loggers = {STATE_PORT: log_port(builder, state, period_s,
                                    halves("joint_positions", "joint_velocities", state.size())),
               WRENCH_PORT: log_port(builder, wrench, period_s, halves("measured_force", "measured_torque", 6))}
    for group, slices in controls.signal_groups.items():
        loggers[group] = log_port(builder, stack.GetOutputPort(group), period_s, slices)
    if world.HasOutputPort(TRUE_WRENCH_PORT):      # (added) the simulated station's: the physics' wrench
        loggers[TRUE_WRENCH_PORT] = log_port(builder, world.GetOutputPort(TRUE_WRENCH_PORT), period_s,
                                             halves("contact_force", "contact_torque", 6))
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


def build_closed_loop(scenario: Scenario | ResolvedScenario, meshcat: Meshcat | None = None, *,
                      controller_kind: str | None = None, log: bool = True, source: str = "<scenario>") -> ClosedLoop:
    """The station (`build_station`) and the controller stack (`build_controller`) of a
    scenario, joined by port name. A plain Scenario is resolved first (`resolve`, with
    `controller_kind` overriding `controller.kind`; a ResolvedScenario already has its kind);
    with `log` the arm's state, the measured wrench and every signal the controller stack
    exports are logged at the control rate."""
    resolved = scenario if isinstance(scenario, ResolvedScenario) else resolve(
        scenario, controller_kind=controller_kind, source=source)
    scenario = resolved.scenario
    builder = DiagramBuilder()
    station = build_station(resolved, meshcat)
    controls = build_controller(resolved)
    world = builder.AddNamedSystem("station", station.diagram)
    stack = builder.AddNamedSystem("controls", controls.diagram)
    for port in (STATE_PORT, WRENCH_PORT):
        builder.Connect(world.GetOutputPort(port), stack.GetInputPort(port))
    builder.Connect(stack.GetOutputPort(TORQUE_PORT), world.GetInputPort(TORQUE_PORT))

    loggers = add_loggers(builder, world, stack, controls, 1.0 / scenario.controller.control_rate_hz) if log else {}
    diagram = builder.Build()
    diagram.set_name(scenario.name)
    return ClosedLoop(diagram=diagram, resolved=resolved, station=station, controls=controls, loggers=loggers)


def judge(entry: dict, scenario: Scenario, contacts_learned: bool = True) -> None:
    """Set a finished trial's `succeeded` and `failed_criteria` by the scenario's `success` criteria;
    the expected contacts count only where the trial learned its contacts (contact handling)."""
    expected = [ec.name for ec in scenario.expected_contacts] if contacts_learned else []
    failed = metrics.failed_criteria(entry, scenario.success, expected)
    entry.update(succeeded=not failed, failed_criteria=failed)
