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

import functools
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, OutputPort, System
from pydrake.systems.primitives import Demultiplexer

from pydrake.systems.framework import Context

from drake_avic import learned as learned_state
from drake_avic.core.learning.contact_learning import impactless_transitions
from drake_avic.core.estimators.modes import ModeLibrary
from drake_avic.core.laws.registry import law_spec
from drake_avic.core.laws.transition import TransitionBlendLaw
from drake_avic.core.motion.plan import PLAN_SAMPLE, TaskPlan
from drake_avic.learned import Learned, LearningSystem
from drake_avic.resolved import ResolvedScenario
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
    systems: dict[str, LeafSystem] = field(default_factory=dict)
    learning: dict[str, LearningSystem] = field(default_factory=dict)   # by learned_state.json part

    def begin_trial(self, root_context: Context, learned: Learned) -> None:
        """Start a trial's `root_context` from `learned` (its parts absent: the defaults, nothing
        learned yet) and, with contact handling, set the trial's transition schedule from it."""
        learned_state.write(self.learning, root_context, learned)
        a = self.anticipator
        if a is None:
            return
        learner = a.learner
        if a.learned_part in learned.parts:
            groups = learned.parts[a.learned_part]
            learner.load_arrays(groups["beliefs"], groups["approach"])
        schedule = learner.start_trial(self.plan)     # process noise; the approach models of new collisions
        retimer = self.plan_source
        retimer.set_schedule(retimer.GetMyMutableContextFromRoot(root_context), schedule)
        a.set_learned_state(a.GetMyMutableContextFromRoot(root_context), learner.belief_array(),
                            learner.approach_array())

    def end_trial(self, root_context: Context) -> tuple[dict, Learned]:
        """A finished trial's summary fields (`duration_s`; with modes `modes`, `mode_count`; with
        contact handling `contacts`, `time_in_transition_s`) and what has been learned after it:
        the beliefs and approach speeds learn here from the contacts felt and the mode decisions."""
        learned = learned_state.read(self.learning, root_context)
        entry: dict = {"duration_s": self.plan_end_s(root_context)}
        md = self.mode_detector
        decisions: list[dict] = []
        if md is not None:
            md_context = md.GetMyContextFromRoot(root_context)
            decisions = md.decisions(md_context)
            entry.update(modes=decisions, mode_count=md.mode_count(md_context))
        a = self.anticipator
        if a is not None:
            schedule = self._schedule(root_context)
            transitions = impactless_transitions(decisions, md.params.settle_travel_m if md is not None else 0.0)
            detector, learner = self.collision_detector, a.learner
            groups = learned.parts[a.learned_part]
            entry["contacts"] = learner.learn(
                detector.events(detector.GetMyContextFromRoot(root_context)), transitions,
                schedule.time_map.tau, self.plan.segment_index,
                groups["beliefs"], groups["approach"])
            entry["time_in_transition_s"] = schedule.time_in_transition_s(entry["duration_s"])
            learned = learned.replace(a.learned_part, {"beliefs": learner.belief_array(),
                                                       "approach": learner.approach_array()})
        return entry, learned

    def plan_end_s(self, root_context: Context) -> float:
        """When the plan ends: its duration, or with contact handling the re-timed one (so far,
        in the trial of `root_context`: a collision felt ends its slow window)."""
        if self.anticipator is None:
            return self.plan.duration_s
        return float(self._schedule(root_context).time_map.t_of_tau(self.plan.duration_s))

    def desired_position(self, root_context: Context) -> np.ndarray:
        """The plan's desired tool position now."""
        return self._desired_pose.Eval(self.plan_source.GetMyContextFromRoot(root_context))[:3]

    @functools.cached_property
    def _desired_pose(self) -> OutputPort:
        return self.plan_source.GetOutputPort("desired_pose")

    def _schedule(self, root_context: Context):
        """The retimer's effective schedule (as the collisions felt changed it)."""
        return self.plan_source.schedule(self.plan_source.GetMyContextFromRoot(root_context))

    def dump_learned(self, learned: Learned) -> dict:
        """learned_state.json's parts of `learned` (`learned.dump`)."""
        return learned_state.dump(self.learning, learned)

    def load_learned(self, state: dict) -> Learned:
        """The learned state of a learned_state.json's content (`learned.load`)."""
        return learned_state.load(self.learning, state)


def build_controller(resolved: ResolvedScenario, *, compensate_gravity: bool = True) -> ControllerStack:
    """The scenario's controller stack: plan (re-timed with contact handling), the task-space
    controller hosting the resolved law, and, as the scenario enables them, the ModeDetector and
    the contact-handling systems. Without `compensate_gravity` the controller leaves g(q) to the
    robot (the iiwa's torque-only driver)."""
    builder = DiagramBuilder()
    scenario, plan = resolved.scenario, resolved.plan
    c, ch = scenario.controller, scenario.contact_handling
    period = 1.0 / c.control_rate_hz

    if ch.enabled:
        plan_source = builder.AddNamedSystem("plan", TrajectoryRetimer(
            plan, collision_stiffness=ch.collision_stiffness, impactless_stiffness=c.stiffness_max))
    else:
        plan_source = builder.AddNamedSystem("plan", TaskPlanSource(plan, control_period_s=period))
    law = base_law = resolved.law
    spec = law_spec(resolved.kind)
    host = AVICController if spec.avic_host else TaskSpaceController
    if ch.enabled:
        law = TransitionBlendLaw(base_law)
    controller = builder.AddNamedSystem("controller", host(
        resolved.controller_plant, law, period_s=period, nominal_posture=resolved.initial_positions,
        nullspace_stiffness=c.nullspace_stiffness, nullspace_damping=c.nullspace_damping,
        compensate_gravity=compensate_gravity))
    signal = _SignalPorts(builder)
    signal.add("plan", plan_source)
    signal.add("controller", controller)

    builder.ExportInput(controller.get_robot_state_input_port(), STATE_PORT)
    builder.ExportInput(controller.get_measured_wrench_input_port(), WRENCH_PORT)
    wrench = builder.AddNamedSystem("wrench_split", Demultiplexer([3, 3]))     # the force, for the detectors
    builder.ConnectInput(WRENCH_PORT, wrench.get_input_port())
    builder.Connect(_plan_sample(builder, plan_source), controller.get_plan_sample_input_port())
    builder.ExportOutput(signal("controller", "joint_torques"), TORQUE_PORT)

    roles: dict[str, LeafSystem] = {"plan": plan_source, "controller": controller}
    exported = [(name, "plan") for name in _PLAN_SIGNALS] + [(name, "controller") for name in _CONTROLLER_SIGNALS]
    exported += [(name, "controller") for name in law.OUTPUTS]          # λ, predictions, ...

    mode_detector = conditioner = None
    md = scenario.mode_detection
    with_modes = md.enabled and spec.mode_detection
    if with_modes or ch.enabled:            # the event detectors' noise floor (and the collision detector's force)
        conditioner = builder.AddNamedSystem("force_conditioner", ForceConditioner(period, scenario.sensor.cutoff_hz))
        builder.Connect(wrench.get_output_port(0), conditioner.get_measured_force_input_port())
        roles["force_conditioner"] = conditioner
        signal.add("force_conditioner", conditioner)
        exported += [(name, "force_conditioner") for name in ("force_noise_std", "raw_noise_std")]
    if with_modes:
        library = ModeLibrary(threshold=md.threshold, confidence_threshold=md.confidence_threshold)
        mode_detector = builder.AddNamedSystem("mode_detector", ModeDetector(library, md, period))  # md IS-A DetectorParams
        builder.Connect(wrench.get_output_port(0), mode_detector.get_measured_force_input_port())
        builder.Connect(signal("force_conditioner", "raw_noise_std"), mode_detector.get_force_noise_std_input_port())
        builder.Connect(signal("controller", "tool_velocity"), mode_detector.get_tool_velocity_input_port())
        builder.Connect(signal("controller", "tool_pose"), mode_detector.get_tool_pose_input_port())
        builder.Connect(signal("controller", "prediction_error"), mode_detector.get_prediction_error_input_port())
        builder.Connect(signal("plan", "force_axes"), mode_detector.get_force_axes_input_port())
        signal.add("mode_detector", mode_detector)
        builder.Connect(signal("mode_detector", "mode"), controller.get_law_input_port("mode"))
        builder.Connect(signal("mode_detector", "in_detection"), controller.get_law_input_port("force_max_stiffness"))
        roles["mode_detector"] = mode_detector
        exported += [(name, "mode_detector") for name in _MODE_SIGNALS]

    collision_detector = anticipator = None
    if ch.enabled:
        collision_detector, anticipator = _add_contact_handling(
            builder, resolved, signal, plan_source, controller, period)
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
                           systems=roles, learning=learned_state.learning_systems(roles))


def _add_contact_handling(builder: DiagramBuilder, resolved: ResolvedScenario, signal: _SignalPorts,
                          retimer: TrajectoryRetimer, controller: TaskSpaceController, period: float):
    """The CollisionDetector and ContactAnticipator, wired to the retimer and the blended law: the
    detector's count -> the anticipator, which records the collisions felt -> the retimer, which
    ends the window in force at each; the detector's holds -> the retimer, which stops the plan
    at each contact felt."""
    ch, learner = resolved.scenario.contact_handling, resolved.contact_learner
    detector = builder.AddNamedSystem("collision_detector", CollisionDetector(ch.collision_params(), period))
    anticipator = builder.AddNamedSystem("contact_anticipator", ContactAnticipator(
        learner.beliefs, period, ch.region_n_std, learner=learner))
    for system in (detector, anticipator):
        builder.Connect(signal("controller", "tool_pose"), system.get_tool_pose_input_port())
        builder.Connect(signal("controller", "tool_velocity"), system.get_tool_velocity_input_port())
    # The conditioned force and its noise floor.
    builder.Connect(signal("force_conditioner", "filtered_force"), detector.get_measured_force_input_port())
    builder.Connect(signal("force_conditioner", "force_noise_std"), detector.get_force_noise_std_input_port())
    signal.add("collision_detector", detector)
    signal.add("anticipator", anticipator)
    builder.Connect(signal("collision_detector", "collision_count"), anticipator.get_collision_count_input_port())
    builder.Connect(signal("anticipator", "collision_times"), retimer.get_collision_times_input_port())
    builder.Connect(detector.get_contact_holds_output_port(), retimer.get_contact_holds_input_port())
    for name in ("transition_alpha", "transition_stiffness", "transition_kind"):
        builder.Connect(signal("plan", name), controller.get_law_input_port(name))
    return detector, anticipator
