"""The real arm: a scenario's controller stack driving a KUKA iiwa over Drake's LCM interface.

The world of `station.build_station` is replaced by an interface diagram with the same port
names (`build_lcm_interface`), built from pydrake's pieces for drake-iiwa-driver's
torque-only mode (docs/hardware.md)::

    IIWA_STATUS ─> LcmSubscriberSystem ─> IiwaStatusReceiver ─┬─> iiwa.state_estimated (14)
                                                              └─> ToolWrenchEstimator ─> tool.wrench_measured (6)
    [FT channel ─> LcmSubscriberSystem ─> ForceTorqueReceiver ─┘  when sensor.lcm_channel names one]
    iiwa.torque (7) ─> TorqueSafety ─> IiwaCommandSender (kTorqueOnly) ─> LcmPublisherSystem ─> IIWA_COMMAND (1 ms)

The torque-only driver adds gravity compensation itself, so the controller stack on this
path is built with `compensate_gravity=False`. `build_sim_robot` puts the simulated arm
(our hydroelastic world with `SimIiwaDriver` in torque-only mode) behind the same messages,
status every 1 ms, for testing the whole path in one process on one `DrakeLcm("memq://")`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from drake import lcmt_force_torque, lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.lcm import DrakeLcm, DrakeLcmInterface
from pydrake.manipulation import (
    IiwaCommandReceiver, IiwaCommandSender, IiwaControlMode, IiwaDriver, IiwaStatusReceiver,
    IiwaStatusSender, SimIiwaDriver)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, EventStatus
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import Demultiplexer, Multiplexer

from drake_avic.closed_loop import SignalLog, add_loggers, halves, judge, log_port, read_logs
from drake_avic.config import Scenario, check_initial_positions
from drake_avic.controllers import STATE_PORT, TORQUE_PORT, WRENCH_PORT, ControllerStack, build_controller
from drake_avic.core.safety import STOP_REASONS, workspace_box
from drake_avic.io import metrics, plots, results
from drake_avic.learned import Learned
from drake_avic.resolved import SETTLE_S, ResolvedScenario, resolve
from drake_avic.station import Station, build_station
from drake_avic.systems.force_torque_receiver import ForceTorqueReceiver
from drake_avic.systems.force_torque_sender import ForceTorqueSender
from drake_avic.systems.status_freeze import StatusFreeze
from drake_avic.systems.tool_wrench_estimator import ToolWrenchEstimator
from drake_avic.systems.torque_safety import TorqueSafety

IIWA_STATUS, IIWA_COMMAND = "IIWA_STATUS", "IIWA_COMMAND"
LCM_PERIOD_S = 1e-3            # drake-iiwa-driver's torque-only FRI loop: status and command every 1 ms
TARE_S = 0.1                   # the wrench estimate's tare at the start of a run (the arm at rest)
STATUS_WAIT_S = 5.0            # on the real arm: how long (wall clock) the start waits for the first status
SIM_EXT_TORQUE_FILTER_S = 0.01  # SimIiwaDriver's low-pass time constant on the external torques (its default)

# The interface's ports beyond the world's (WORLD_PORTS).
INTERFACE_PORTS = {
    "iiwa.torque_external": "out: the driver's external joint torques (7)",
    "iiwa.status_time": "out: the newest status's timestamp (1), s",
    "iiwa.torque_commanded": "out: the torque published on IIWA_COMMAND (7), after TorqueSafety",
    "safety.stop_reason": "out: TorqueSafety's stop reason (1): an index of core.safety.STOP_REASONS",
}


def workspace(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The box the tool frame must stay in: the plan's waypoints grown by robot.safety.workspace_margin_m."""
    points = [scenario.plan.start] + [s.to for s in scenario.plan.segments]
    return workspace_box(np.array(points, dtype=float), scenario.robot.safety.workspace_margin_m)


@dataclass
class LcmInterface:
    """The real arm's side of the seam: its diagram (the world's ports) and the systems a run reads."""

    diagram: Diagram
    safety: TorqueSafety
    wrench: ToolWrenchEstimator


def build_lcm_interface(scenario: Scenario, lcm: DrakeLcmInterface, controller_plant: MultibodyPlant, *,
                        dry_run: bool = False, status_wait_s: float = STATUS_WAIT_S) -> LcmInterface:
    """The iiwa behind drake-iiwa-driver (torque only) as a diagram exporting the world's port
    names and INTERFACE_PORTS. Initialization waits up to `status_wait_s` (wall clock) for the
    first status; with `dry_run` it publishes zero torques."""
    builder = DiagramBuilder()
    lcm_system = builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    status = builder.AddNamedSystem("iiwa_status_subscriber", LcmSubscriberSystem.Make(
        IIWA_STATUS, lcmt_iiwa_status, lcm_system, use_cpp_serializer=True,
        wait_for_message_on_initialization_timeout=status_wait_s))
    receiver = builder.AddNamedSystem("iiwa_status_receiver", IiwaStatusReceiver())
    builder.Connect(status.get_output_port(), receiver.get_input_port())
    state = builder.AddNamedSystem("iiwa_state", Multiplexer([7, 7]))
    builder.Connect(receiver.get_position_measured_output_port(), state.get_input_port(0))
    builder.Connect(receiver.get_velocity_estimated_output_port(), state.get_input_port(1))

    period = 1.0 / scenario.controller.control_rate_hz
    channel = scenario.sensor.lcm_channel
    wrench = builder.AddNamedSystem("tool_wrench_estimator", ToolWrenchEstimator(
        controller_plant, "ft_sensor" if channel else "external_torque", period,
        cutoff_hz=scenario.sensor.cutoff_hz, tare_s=TARE_S))
    builder.Connect(state.get_output_port(), wrench.get_robot_state_input_port())
    if channel:
        ft = builder.AddNamedSystem("ft_subscriber", LcmSubscriberSystem.Make(channel, lcmt_force_torque, lcm_system))
        ft_receiver = builder.AddNamedSystem("ft_receiver", ForceTorqueReceiver())
        builder.Connect(ft.get_output_port(), ft_receiver.get_input_port())
        builder.Connect(ft_receiver.get_output_port(), wrench.get_measurement_input_port())
    else:
        builder.Connect(receiver.get_torque_external_output_port(), wrench.get_measurement_input_port())

    safety = builder.AddNamedSystem("torque_safety", TorqueSafety(
        controller_plant, scenario.robot.safety, workspace(scenario), period, dry_run))
    builder.Connect(state.get_output_port(), safety.get_robot_state_input_port())
    builder.Connect(receiver.get_torque_external_output_port(), safety.get_torque_external_input_port())
    builder.Connect(receiver.get_time_measured_output_port(), safety.get_status_time_input_port())
    sender = builder.AddNamedSystem("iiwa_command_sender", IiwaCommandSender(7, IiwaControlMode.kTorqueOnly))
    builder.Connect(safety.get_torque_output_port(), sender.get_torque_input_port())
    builder.Connect(receiver.get_time_measured_output_port(), sender.get_time_input_port())   # the status it answers
    command = builder.AddNamedSystem("iiwa_command_publisher", LcmPublisherSystem.Make(
        IIWA_COMMAND, lcmt_iiwa_command, lcm_system, publish_period=LCM_PERIOD_S, use_cpp_serializer=True))
    builder.Connect(sender.get_output_port(), command.get_input_port())

    builder.ExportOutput(state.get_output_port(), STATE_PORT)
    builder.ExportOutput(wrench.get_wrench_output_port(), WRENCH_PORT)
    builder.ExportInput(safety.get_torque_desired_input_port(), TORQUE_PORT)
    builder.ExportOutput(receiver.get_torque_external_output_port(), "iiwa.torque_external")
    builder.ExportOutput(receiver.get_time_measured_output_port(), "iiwa.status_time")
    builder.ExportOutput(safety.get_torque_output_port(), "iiwa.torque_commanded")
    builder.ExportOutput(safety.get_stop_reason_output_port(), "safety.stop_reason")
    diagram = builder.Build()
    diagram.set_name("lcm_interface")
    return LcmInterface(diagram=diagram, safety=safety, wrench=wrench)


@dataclass
class SimRobot:
    """The simulated arm behind the LCM messages: the scenario's world, SimIiwaDriver (torque
    only), IiwaStatusSender and the 1 ms status publisher, the command subscriber."""

    diagram: Diagram
    station: Station
    controller_plant: MultibodyPlant      # SimIiwaDriver holds a reference to it
    status_publisher: LcmPublisherSystem

    def set_initial_state(self, root_context: Context, q0: np.ndarray) -> None:
        """The arm at rest at q0, and its first status published (the controller's start waits for it);
        `root_context` is the Context of the diagram this one is part of (or its own)."""
        plant = self.station.plant
        plant_ctx = plant.GetMyMutableContextFromRoot(root_context)
        plant.SetPositions(plant_ctx, self.station.iiwa, q0)
        plant.SetVelocities(plant_ctx, self.station.iiwa, np.zeros(len(q0)))
        self.status_publisher.ForcedPublish(self.status_publisher.GetMyContextFromRoot(root_context))


def build_sim_robot(resolved: ResolvedScenario, lcm: DrakeLcmInterface, *,
                    status_cut_s: float | None = None) -> SimRobot:
    """The simulated arm behind IIWA_STATUS / IIWA_COMMAND (and the F/T channel when the scenario
    names one). With `status_cut_s` the status stream stops there: from then on its messages
    repeat the last status before the cut, which the controller sees as no message at all."""
    scenario = resolved.scenario
    builder = DiagramBuilder()
    lcm_system = builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    station = build_station(resolved)
    world = builder.AddNamedSystem("station", station.diagram)
    controller_plant = resolved.controller_plant
    driver = builder.AddNamedSystem("sim_iiwa_driver", SimIiwaDriver(
        IiwaDriver(control_mode="torque_only", ext_joint_filter_tau=SIM_EXT_TORQUE_FILTER_S), controller_plant))
    builder.Connect(world.GetOutputPort(STATE_PORT), driver.GetInputPort("state"))
    builder.Connect(world.GetOutputPort("iiwa.generalized_contact_forces"),
                    driver.GetInputPort("generalized_contact_forces"))
    builder.Connect(driver.GetOutputPort("actuation"), world.GetInputPort(TORQUE_PORT))

    command = builder.AddNamedSystem("iiwa_command_subscriber", LcmSubscriberSystem.Make(
        IIWA_COMMAND, lcmt_iiwa_command, lcm_system, use_cpp_serializer=True))
    command_receiver = builder.AddNamedSystem("iiwa_command_receiver", IiwaCommandReceiver(7, IiwaControlMode.kTorqueOnly))
    builder.Connect(command.get_output_port(), command_receiver.get_message_input_port())
    builder.Connect(command_receiver.get_commanded_torque_output_port(), driver.GetInputPort("torque"))

    sender = builder.AddNamedSystem("iiwa_status_sender", IiwaStatusSender())
    fields = ("position_commanded", "position_measured", "velocity_estimated", "torque_commanded",
              "torque_measured", "torque_external")
    if status_cut_s is None:
        for name in fields:
            builder.Connect(driver.GetOutputPort(name), sender.GetInputPort(name))
    else:
        join = builder.AddNamedSystem("status_join", Multiplexer([7] * len(fields)))
        freeze = builder.AddNamedSystem("status_freeze", StatusFreeze(7 * len(fields), status_cut_s, LCM_PERIOD_S))
        split = builder.AddNamedSystem("status_split", Demultiplexer([7] * len(fields) + [1]))
        for i, name in enumerate(fields):
            builder.Connect(driver.GetOutputPort(name), join.get_input_port(i))
            builder.Connect(split.get_output_port(i), sender.GetInputPort(name))
        builder.Connect(join.get_output_port(), freeze.get_input_port())
        builder.Connect(freeze.get_output_port(), split.get_input_port())
        builder.Connect(split.get_output_port(len(fields)), sender.get_time_measured_input_port())
    status = builder.AddNamedSystem("iiwa_status_publisher", LcmPublisherSystem.Make(
        IIWA_STATUS, lcmt_iiwa_status, lcm_system, publish_period=LCM_PERIOD_S, use_cpp_serializer=True))
    builder.Connect(sender.get_output_port(), status.get_input_port())

    if scenario.sensor.lcm_channel:
        ft = builder.AddNamedSystem("ft_sender", ForceTorqueSender(controller_plant))
        builder.Connect(world.GetOutputPort(STATE_PORT), ft.get_robot_state_input_port())
        builder.Connect(world.GetOutputPort(WRENCH_PORT), ft.get_wrench_input_port())
        ft_publisher = builder.AddNamedSystem("ft_publisher", LcmPublisherSystem.Make(
            scenario.sensor.lcm_channel, lcmt_force_torque, lcm_system, publish_period=LCM_PERIOD_S))
        builder.Connect(ft.get_output_port(), ft_publisher.get_input_port())
    builder.ExportOutput(world.GetOutputPort(WRENCH_PORT), "tool.wrench_true")
    builder.ExportOutput(world.GetOutputPort(STATE_PORT), "iiwa.state_true")
    diagram = builder.Build()
    diagram.set_name("sim_robot")
    return SimRobot(diagram=diagram, station=station, controller_plant=controller_plant, status_publisher=status)


@dataclass
class LcmLoop:
    """The controller stack over the LCM interface (and, with a simulated arm, that arm)."""

    diagram: Diagram
    scenario: Scenario
    interface: LcmInterface
    controls: ControllerStack
    controller_plant: MultibodyPlant
    initial_positions: np.ndarray
    sim_robot: SimRobot | None = None
    loggers: dict[str, SignalLog] = field(default_factory=dict)

    def set_initial_state(self, root_context: Context) -> None:
        """The controller stack's first trial (nothing learned yet; with contact handling the
        schedule of the prior beliefs); with a simulated arm, the arm at rest at its initial
        positions, its first status sent."""
        self.controls.begin_trial(root_context, Learned())
        if self.sim_robot is not None:
            self.sim_robot.set_initial_state(root_context, self.initial_positions)

    def logs(self, root_context: Context) -> dict[str, np.ndarray]:
        """The logs of `closed_loop.read_logs`, plus `torque_commanded` (published) and `stop_reason`;
        with a simulated arm also its true `true_force`, `true_torque` and `true_joint_positions`."""
        return read_logs(self.loggers, root_context)

    def stopped(self, root_context: Context) -> tuple[int, float]:
        """TorqueSafety's (stop reason code, time), (0, nan) while it runs."""
        safety = self.interface.safety
        return safety.stopped(safety.GetMyContextFromRoot(root_context))


def build_lcm_closed_loop(scenario: Scenario | ResolvedScenario, lcm: DrakeLcmInterface, *, sim_robot: bool = False,
                          status_cut_s: float | None = None, dry_run: bool = False,
                          compensate_gravity: bool = False, controller_kind: str | None = None,
                          log: bool = True, source: str = "<scenario>") -> LcmLoop:
    """The scenario's controller stack joined by port name to `build_lcm_interface`, and with
    `sim_robot` the simulated arm behind the same `lcm`. `compensate_gravity` stays False on
    this path (the driver adds g(q)); True doubles it, for the test that shows it is caught.
    A plain Scenario is resolved first (`resolve`, with `controller_kind`)."""
    resolved = scenario if isinstance(scenario, ResolvedScenario) else resolve(
        scenario, controller_kind=controller_kind, source=source)
    scenario, controller_plant, q0 = resolved.scenario, resolved.controller_plant, resolved.initial_positions
    builder = DiagramBuilder()
    interface = build_lcm_interface(scenario, lcm, controller_plant, dry_run=dry_run,
                                    status_wait_s=1.0 if sim_robot else STATUS_WAIT_S)
    controls = build_controller(resolved, compensate_gravity=compensate_gravity)
    world = builder.AddNamedSystem("lcm_interface", interface.diagram)
    stack = builder.AddNamedSystem("controls", controls.diagram)
    for port in (STATE_PORT, WRENCH_PORT):
        builder.Connect(world.GetOutputPort(port), stack.GetInputPort(port))
    builder.Connect(stack.GetOutputPort(TORQUE_PORT), world.GetInputPort(TORQUE_PORT))
    robot = None
    if sim_robot:
        robot = build_sim_robot(resolved, lcm, status_cut_s=status_cut_s)
        robot_system = builder.AddNamedSystem("sim_robot", robot.diagram)
    loggers: dict[str, SignalLog] = {}
    if log:
        period = 1.0 / scenario.controller.control_rate_hz
        loggers = add_loggers(builder, world, stack, controls, period)
        for name in ("iiwa.torque_commanded", "safety.stop_reason"):
            loggers[name] = log_port(builder, world.GetOutputPort(name), period, name=name.split(".")[1])
        if robot is not None:
            for name, parts in (("tool.wrench_true", ("true_force", "true_torque")),
                                ("iiwa.state_true", ("true_joint_positions", "true_joint_velocities"))):
                port = robot_system.GetOutputPort(name)
                loggers[name] = log_port(builder, port, period, halves(*parts, port.size()))
    diagram = builder.Build()
    diagram.set_name(f"{scenario.name}_lcm")
    return LcmLoop(diagram=diagram, scenario=scenario, interface=interface, controls=controls,
                   controller_plant=controller_plant, initial_positions=q0, sim_robot=robot, loggers=loggers)


class StartError(RuntimeError):
    """No first status from the arm, or it does not put the tool where the plan starts."""


def simulate_lcm(loop: LcmLoop, end_s: float | None = None, realtime: bool = False) -> tuple[Simulator, str | None]:
    """Run `loop` until `end_s` (default: the (re-timed) plan's end + runner.SETTLE_S) or until
    TorqueSafety has held the arm for robot.safety.hold_s after a stop. With `realtime` the
    simulator is paced to the wall clock (the real arm). Returns (simulator, stop reason or
    None); StartError when the first status is missing or does not put the tool at plan.start."""
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.set_initial_state(context)
    if realtime:
        simulator.set_target_realtime_rate(1.0)
    hold_s = loop.scenario.robot.safety.hold_s

    def monitor(root_context):
        reason, t_stop = loop.stopped(root_context)
        if reason and root_context.get_time() >= t_stop + hold_s - 1e-9:
            return EventStatus.ReachedTermination(loop.diagram, STOP_REASONS[reason])
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    try:
        simulator.Initialize()                 # waits for the first status
    except RuntimeError as exc:
        raise StartError(f"no status from the arm: {str(exc).strip().splitlines()[-1]}") from None
    interface = loop.interface.diagram
    x = interface.GetOutputPort(STATE_PORT).Eval(interface.GetMyContextFromRoot(context))
    try:
        check_initial_positions(x[:7], loop.controller_plant, loop.scenario.plan.start, "the arm's first status")
    except ValueError as exc:
        raise StartError(str(exc)) from None
    fixed_end = end_s is not None
    end_s = end_s if fixed_end else loop.controls.plan_end_s(context) + SETTLE_S
    while context.get_time() < end_s - 1e-9:
        status = simulator.AdvanceTo(min(end_s, context.get_time() + 0.5))
        if status.reason() == status.ReturnReason.kReachedTerminationCondition:
            break
        if not fixed_end:
            end_s = min(end_s, loop.controls.plan_end_s(context) + SETTLE_S)
    reason, t_stop = loop.stopped(context)
    return simulator, (f"{STOP_REASONS[reason]} (stopped at t = {t_stop:.3f} s)" if reason else None)


def run_lcm(scenario: Scenario | ResolvedScenario, out_dir: Path, *, lcm_url: str | None = None,
            sim_robot: bool = False,
            dry_run: bool = False, controller_kind: str | None = None, source: str = "<scenario>") -> dict:
    """One trial of the scenario over LCM (`drake-avic run --robot lcm`): against a real driver at
    real-time rate, or with `sim_robot` against the simulated arm in this process (the URL
    defaults to memq:// then). Writes summary.json, trial_1/log.npz and the overview figure
    into out_dir; returns the summary. A safety stop ends the trial, not completed, with its reason."""
    resolved = scenario if isinstance(scenario, ResolvedScenario) else resolve(
        scenario, controller_kind=controller_kind, source=source)
    scenario, kind = resolved.scenario, resolved.kind
    url = lcm_url or ("memq://" if sim_robot else None)
    lcm = DrakeLcm(url) if url else DrakeLcm()
    loop = build_lcm_closed_loop(resolved, lcm, sim_robot=sim_robot, dry_run=dry_run)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = {"scenario": scenario.name, "controller": kind, **results.versions(),
               "nominal_duration_s": scenario.nominal_duration_s, "robot": "lcm", "lcm_url": lcm.get_lcm_url(),
               "sim_robot": sim_robot, "dry_run": dry_run, "trials": []}
    entry = results.empty_trial(1)
    wall = time.perf_counter()
    simulator, failure = simulate_lcm(loop, realtime=not sim_robot)
    wall = time.perf_counter() - wall
    context = simulator.get_context()
    log = loop.logs(context)
    plan_end_s = loop.controls.plan_end_s(context)
    entry.update(metrics.trial_metrics(log, plan_end_s))
    entry.update({"completed": failure is None, "duration_s": plan_end_s, "wall_time_s": wall,
                  "real_time_factor": context.get_time() / wall if wall > 0 else 0.0})
    if failure is not None:
        entry["failure"] = failure
    judge(entry, scenario, contacts_learned=False)          # over LCM, contacts are not learned
    results.write_log(out_dir / "trial_1" / "log.npz", log)
    plots.plot_trial(log, out_dir / "trial_1" / "overview.png", f"{scenario.name}, {kind}, over LCM")
    summary["trials"].append(entry)
    results.write_json(out_dir / results.SUMMARY, summary)
    return summary
