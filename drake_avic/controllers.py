"""The controller stack of a scenario as one Diagram, the other half of the station's seam.

    iiwa.state_estimated (14) ─┐                                   ┌─> iiwa.torque (7)
    tool.wrench_measured (6) ──┴─> plan / retimer, detectors, anticipator, controller ─┘

Its inputs and `iiwa.torque` match the station's ports by name (`station.WORLD_PORTS`), so
`closed_loop.build_closed_loop` connects the two halves by name only, and a real arm's driver
can stand in for the simulated world. Every signal worth logging is exported as an output
port of the same name (`ControllerStack.signals`); each system's signals also leave end to
end through one `<role>.signals` port (`ControllerStack.signal_groups`), which is what the
loggers record.

Systems are connected through their `signals` ports split by a C++ `Demultiplexer` per system
(`_SignalPorts`), not through their per-signal ports: those are Python output calculations,
and a port read by another system costs one such call per tick (about 5 µs each, 18 a tick
in the full stack); the split costs C++ copies only. The per-signal ports stay for a user
who reads one system alone.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, OutputPort, System
from pydrake.systems.primitives import Demultiplexer

from drake_avic.core.estimators.contact_beliefs import ContactBeliefs
from drake_avic.core.learning.contact_learning import ContactLearner
from drake_avic.core.estimators.modes import ModeLibrary
from drake_avic.core.laws.registry import law_spec
from drake_avic.core.laws.transition import TransitionBlendLaw
from drake_avic.core.motion.plan import PLAN_SAMPLE, TaskPlan
from drake_avic.config import Scenario
from drake_avic.law_factory import make_control_law
from drake_avic.systems.avic_controller import AVICController
from drake_avic.systems.collision_detector import CollisionDetector
from drake_avic.systems.force_conditioner import ForceConditioner
from drake_avic.systems.contact_anticipator import ContactAnticipator
from drake_avic.systems.mode_detector import ModeDetector
from drake_avic.systems.state_outputs import SIGNALS_PORT
from drake_avic.systems.task_plan_source import TaskPlanSource
from drake_avic.systems.task_space_controller import TaskSpaceController
from drake_avic.systems.trajectory_retimer import TrajectoryRetimer

STATE_PORT = "iiwa.state_estimated"
WRENCH_PORT = "tool.wrench_measured"
TORQUE_PORT = "iiwa.torque"

# Exported signals: output name -> (system role, its port). The law's own outputs follow.
_PLAN_SIGNALS = tuple(PLAN_SAMPLE.slices)
_CONTROLLER_SIGNALS = ("tool_pose", "tool_velocity", "stiffness", "force_error", "commanded_wrench")
_MODE_SIGNALS = ("mode", "confidence", "runner_up_confidence", "in_detection")
_CONTACT_SIGNALS = {"plan": ("plan_time", "transition_alpha", "transition_stiffness"),
                    "collision_detector": ("collision_count", "collision_state"),
                    "anticipator": ("next_contact_kind", "distance_to_region", "in_region")}


class _SignalPorts:
    """The per-signal outputs of the systems added so far, each a C++ Demultiplexer's output of
    the system's `SIGNALS_PORT` (its slices end to end, `signal_slices`)."""

    def __init__(self, builder: DiagramBuilder) -> None:
        self._builder = builder
        self._ports: dict[str, dict[str, OutputPort]] = {}

    def add(self, role: str, system: LeafSystem) -> None:
        slices = system.signal_slices
        names = sorted(slices, key=lambda name: slices[name].start)
        split = self._builder.AddNamedSystem(f"{role}_signals", Demultiplexer(
            [slices[name].stop - slices[name].start for name in names]))
        self._builder.Connect(system.GetOutputPort(SIGNALS_PORT), split.get_input_port())
        self._ports[role] = {name: split.get_output_port(i) for i, name in enumerate(names)}

    def __call__(self, role: str, name: str) -> OutputPort:
        return self._ports[role][name]


def _plan_sample(builder: DiagramBuilder, plan_source: System) -> OutputPort:
    """The plan source's `PLAN_SAMPLE` (the head of its signals; the retimer's go on with the
    transition's), through a C++ Demultiplexer where there is more."""
    signals = plan_source.GetOutputPort(SIGNALS_PORT)
    extra = signals.size() - PLAN_SAMPLE.size
    if not extra:
        return signals
    head = builder.AddNamedSystem("plan_sample", Demultiplexer([PLAN_SAMPLE.size, extra]))
    builder.Connect(signals, head.get_input_port())
    return head.get_output_port(0)


@dataclass
class ControllerStack:
    """The built controller diagram and its systems (read by the runner between trials)."""

    diagram: Diagram
    plan: TaskPlan
    plan_source: TaskPlanSource
    controller: TaskSpaceController
    signals: tuple[str, ...]
    signal_groups: dict[str, dict[str, slice]]   # exported `<role>.signals` port -> its signals' slices
    mode_detector: ModeDetector | None = None
    collision_detector: CollisionDetector | None = None
    anticipator: ContactAnticipator | None = None
    contact_learner: ContactLearner | None = None
    systems: dict[str, LeafSystem] = field(default_factory=dict)


def build_controller(scenario: Scenario, controller_plant: MultibodyPlant, nominal_posture: np.ndarray, *,
                     controller_kind: str | None = None, source: str = "<scenario>",
                     compensate_gravity: bool = True) -> ControllerStack:
    """The scenario's controller stack: plan (re-timed with contact handling), the task-space
    controller hosting the law of `controller_kind` (default `controller.kind`), and, as the
    scenario enables them, the ModeDetector and the contact-handling systems. Without
    `compensate_gravity` the controller leaves g(q) to the robot (the iiwa's torque-only driver)."""
    builder = DiagramBuilder()
    plan = TaskPlan.from_scenario(scenario.plan)
    c, ch = scenario.controller, scenario.contact_handling
    period = 1.0 / c.control_rate_hz

    if ch.enabled:
        plan_source = builder.AddNamedSystem("plan", TrajectoryRetimer(
            plan, collision_stiffness=ch.collision_stiffness, impactless_stiffness=c.stiffness_max))
    else:
        plan_source = builder.AddNamedSystem("plan", TaskPlanSource(plan, control_period_s=period))
    law = base_law = make_control_law(c, controller_kind, source)
    spec = law_spec(controller_kind or c.kind)
    host = AVICController if spec.avic_host else TaskSpaceController
    if ch.enabled:
        law = TransitionBlendLaw(base_law)
    controller = builder.AddNamedSystem("controller", host(
        controller_plant, law, period_s=period, nominal_posture=nominal_posture,
        nullspace_stiffness=c.nullspace_stiffness, nullspace_damping=c.nullspace_damping,
        compensate_gravity=compensate_gravity))
    signal = _SignalPorts(builder)
    signal.add("plan", plan_source)
    signal.add("controller", controller)

    builder.ExportInput(controller.GetInputPort("robot_state"), STATE_PORT)
    builder.ExportInput(controller.GetInputPort("measured_wrench"), WRENCH_PORT)
    wrench = builder.AddNamedSystem("wrench_split", Demultiplexer([3, 3]))     # the force, for the detectors
    builder.ConnectInput(WRENCH_PORT, wrench.get_input_port())
    builder.Connect(_plan_sample(builder, plan_source), controller.GetInputPort("plan_sample"))
    builder.ExportOutput(signal("controller", "joint_torques"), TORQUE_PORT)

    roles: dict[str, LeafSystem] = {"plan": plan_source, "controller": controller}
    exported = [(name, "plan") for name in _PLAN_SIGNALS] + [(name, "controller") for name in _CONTROLLER_SIGNALS]
    exported += [(name, "controller") for name in law.OUTPUTS]          # λ, predictions, ...

    mode_detector = conditioner = None
    md = scenario.mode_detection
    with_modes = md.enabled and spec.mode_detection
    if with_modes or ch.enabled:            # the event detectors' noise floor (and the collision detector's force)
        conditioner = builder.AddNamedSystem("force_conditioner", ForceConditioner(period, scenario.sensor.cutoff_hz))
        builder.Connect(wrench.get_output_port(0), conditioner.GetInputPort("measured_force"))
        roles["force_conditioner"] = conditioner
        signal.add("force_conditioner", conditioner)
        exported += [(name, "force_conditioner") for name in ("force_noise_std", "raw_noise_std")]
    if with_modes:
        library = ModeLibrary(threshold=md.threshold, confidence_threshold=md.confidence_threshold)
        mode_detector = builder.AddNamedSystem("mode_detector", ModeDetector(library, md, period))  # md IS-A DetectorParams
        builder.Connect(wrench.get_output_port(0), mode_detector.GetInputPort("measured_force"))
        builder.Connect(signal("force_conditioner", "raw_noise_std"), mode_detector.GetInputPort("force_noise_std"))
        for name in ("tool_velocity", "tool_pose", "prediction_error"):
            builder.Connect(signal("controller", name), mode_detector.GetInputPort(name))
        builder.Connect(signal("plan", "force_axes"), mode_detector.GetInputPort("force_axes"))
        signal.add("mode_detector", mode_detector)
        builder.Connect(signal("mode_detector", "mode"), controller.GetInputPort("mode"))
        builder.Connect(signal("mode_detector", "in_detection"), controller.GetInputPort("force_max_stiffness"))
        roles["mode_detector"] = mode_detector
        exported += [(name, "mode_detector") for name in _MODE_SIGNALS]

    collision_detector = anticipator = learner = None
    if ch.enabled:
        collision_detector, anticipator, learner = _add_contact_handling(
            builder, scenario, signal, plan_source, controller, period)
        roles.update(collision_detector=collision_detector, anticipator=anticipator)
        exported += [(name, role) for role, names in _CONTACT_SIGNALS.items() for name in names]

    groups: dict[str, dict[str, slice]] = {"controller": {"joint_torques": controller.signal_slices["joint_torques"]}}
    for name, role in exported:
        builder.ExportOutput(signal(role, name), name)
        groups.setdefault(role, {})[name] = roles[role].signal_slices[name]
    for role in groups:
        builder.ExportOutput(roles[role].GetOutputPort(SIGNALS_PORT), f"{role}.{SIGNALS_PORT}")
    diagram = builder.Build()
    diagram.set_name("controller_stack")
    return ControllerStack(diagram=diagram, plan=plan, plan_source=plan_source, controller=controller,
                           signals=tuple(name for name, _ in exported), mode_detector=mode_detector,
                           signal_groups={f"{role}.{SIGNALS_PORT}": slices for role, slices in groups.items()},
                           collision_detector=collision_detector, anticipator=anticipator,
                           contact_learner=learner, systems=roles)


def make_contact_learner(scenario: Scenario) -> ContactLearner:
    """The scenario's contact beliefs (its expected contacts) and approach settings, nothing learned yet."""
    ch = scenario.contact_handling
    beliefs = ContactBeliefs.from_expected(
        scenario.expected_contacts, process_std=ch.process_std_m, R=np.full(3, ch.measurement_std_m**2),
        region_n_std=ch.region_n_std, discovery_std=ch.discovery_std_m,
        moved_gate_m=ch.moved_gate_m)
    return ContactLearner(beliefs, ch.approach_settings(scenario.desired_impact_force_N), ch.region_n_std,
                          ch.blend_time_s)


def _add_contact_handling(builder: DiagramBuilder, scenario: Scenario, signal: _SignalPorts,
                          retimer: TrajectoryRetimer, controller: TaskSpaceController, period: float):
    """The CollisionDetector and ContactAnticipator, wired to the retimer and the blended law: the
    detector's count -> the anticipator, which records the collisions felt -> the retimer, which
    ends the window in force at each; the detector's holds -> the retimer, which stops the plan
    at each contact felt."""
    ch = scenario.contact_handling
    learner = make_contact_learner(scenario)
    detector = builder.AddNamedSystem("collision_detector", CollisionDetector(ch.collision_params(), period))
    anticipator = builder.AddNamedSystem("contact_anticipator", ContactAnticipator(
        learner.beliefs, period, ch.region_n_std))
    for system in (detector, anticipator):
        for name in ("tool_pose", "tool_velocity"):
            builder.Connect(signal("controller", name), system.GetInputPort(name))
    # The conditioned force and its noise floor.
    builder.Connect(signal("force_conditioner", "filtered_force"), detector.GetInputPort("measured_force"))
    builder.Connect(signal("force_conditioner", "force_noise_std"), detector.GetInputPort("force_noise_std"))
    signal.add("collision_detector", detector)
    signal.add("anticipator", anticipator)
    builder.Connect(signal("collision_detector", "collision_count"), anticipator.GetInputPort("collision_count"))
    builder.Connect(signal("anticipator", "collision_times"), retimer.GetInputPort("collision_times"))
    builder.Connect(detector.GetOutputPort("contact_holds"), retimer.GetInputPort("contact_holds"))
    for name in ("transition_alpha", "transition_stiffness", "transition_kind"):
        builder.Connect(signal("plan", name), controller.GetInputPort(name))
    return detector, anticipator, learner
