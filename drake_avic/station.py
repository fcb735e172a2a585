"""Scenario -> Drake Diagram: the iiwa14 with its tool, the table and its
friction patches, obstacles, the wrench sensor, the plan and a controller.

Contact (docs/architecture.md, "Contact"): the tool block is compliant
hydroelastic; the table, its patches and obstacles are rigid hydroelastic.
The arm's links keep primitive collision shapes without hydroelastic
properties (point contact is the fallback should they touch the scene) and
never collide with each other or with the tool.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import (
    AddContactMaterial, AddRigidHydroelasticProperties, Box, CollisionFilterDeclaration,
    Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, ProximityProperties, Role, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from drake_avic.arm import SENSOR_FRAME, TOOL_FRAME, Tool, add_arm_and_tool, make_controller_plant
from drake_avic.config import Scenario, initial_positions
from drake_avic.core.motion.plan import TaskPlan
from drake_avic.core.laws.avic import AVICLaw
from drake_avic.systems.avic_controller import AVICController
from drake_avic.core.estimators.modes import ModeLibrary
from drake_avic.systems.force_field import ForceField
from drake_avic.systems.mode_detector import ModeDetector
from drake_avic.core.estimators.contact_beliefs import ContactBeliefs
from drake_avic.core.estimators.contact_learning import ContactLearner
from drake_avic.core.laws.transition import TransitionBlendLaw
from drake_avic.systems.collision_detector import CollisionDetector
from drake_avic.systems.contact_anticipator import ContactAnticipator
from drake_avic.systems.trajectory_retimer import TrajectoryRetimer
from drake_avic.systems.task_plan_source import TaskPlanSource
from drake_avic.law_factory import make_control_law
from drake_avic.systems.task_space_controller import TaskSpaceController
from drake_avic.systems.wrench_sensor import WrenchSensor

TABLE_LAYER_M = 0.01              # thickness of the table-top tiles carrying friction


def _rigid_box(plant: MultibodyPlant, name: str, center, size, friction: float,
               tool: Tool, color) -> None:
    X = RigidTransform(np.asarray(center, dtype=float))
    props = ProximityProperties()
    AddRigidHydroelasticProperties(props)
    AddContactMaterial(dissipation=tool.hunt_crossley_dissipation,
                       friction=CoulombFriction(friction, friction), properties=props)
    props.AddProperty("material", "relaxation_time", tool.relaxation_time)
    shape = Box(*size)
    plant.RegisterCollisionGeometry(plant.world_body(), X, shape, name, props)
    plant.RegisterVisualGeometry(plant.world_body(), X, shape, name + "_visual", np.array(color))


def table_tiles(scenario: Scenario) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    """The table top as axis-aligned tiles, each entirely one patch or bare table.

    Patches are flush with the table top (no step to slide over), so the top
    layer is cut along every patch edge; each tile is (name, centre, size, friction).
    """
    t = scenario.table
    cx, cy, cz = t.center
    sx, sy, sz = t.size
    top = cz + 0.5 * sz
    xs = {cx - sx / 2, cx + sx / 2}
    ys = {cy - sy / 2, cy + sy / 2}
    for s in scenario.surfaces:
        xs |= {s.center[0] - s.size[0] / 2, s.center[0] + s.size[0] / 2}
        ys |= {s.center[1] - s.size[1] / 2, s.center[1] + s.size[1] / 2}
    xs, ys = sorted(xs), sorted(ys)
    tiles = []
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            mx, my = 0.5 * (xs[i] + xs[i + 1]), 0.5 * (ys[j] + ys[j + 1])
            owner = next((s for s in scenario.surfaces
                          if abs(mx - s.center[0]) < s.size[0] / 2 and abs(my - s.center[1]) < s.size[1] / 2),
                         None)
            name = f"{owner.name if owner else 'table'}_tile_{i}_{j}"
            friction = owner.friction if owner else t.friction
            tiles.append((name, np.array([mx, my, top - TABLE_LAYER_M / 2]),
                          np.array([xs[i + 1] - xs[i], ys[j + 1] - ys[j], TABLE_LAYER_M]), friction))
    return tiles


def add_environment(plant: MultibodyPlant, scenario: Scenario) -> None:
    """Table (base + friction tiles) and obstacles, all rigid hydroelastic, on the world body."""
    t = scenario.table
    d = scenario.tool
    base_size = np.array([t.size[0], t.size[1], t.size[2] - TABLE_LAYER_M])
    base_center = np.array(t.center) - [0, 0, TABLE_LAYER_M / 2]
    _rigid_box(plant, "table_base", base_center, base_size, t.friction, d, (0.45, 0.45, 0.45, 1))
    for name, center, size, mu in table_tiles(scenario):
        shade = 0.9 - 0.5 * min(mu, 1.0)
        _rigid_box(plant, name, center, size, mu, d, (shade, shade, 0.75, 1))
    for ob in scenario.obstacles:
        _rigid_box(plant, ob.name, ob.center, ob.size, ob.friction, d, (0.6, 0.3, 0.3, 1))


def _filter_robot_self_collisions(plant: MultibodyPlant, scene_graph: SceneGraph,
                                  instances: list[ModelInstanceIndex]) -> None:
    bodies = [plant.get_body(i) for inst in instances for i in plant.GetBodyIndices(inst)]
    robot = plant.CollectRegisteredGeometries(bodies)
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(robot))


@dataclass
class Station:
    """A built station: the diagram and the pieces a caller needs."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    controller_plant: MultibodyPlant
    controller: TaskSpaceController
    sensor: WrenchSensor
    plan_source: TaskPlanSource
    plan: TaskPlan
    iiwa: ModelInstanceIndex
    initial_positions: np.ndarray
    loggers: dict[str, VectorLogSink] = field(default_factory=dict)
    visualizer: MeshcatVisualizer | None = None
    mode_detector: ModeDetector | None = None
    collision_detector: CollisionDetector | None = None      # with contact handling
    anticipator: ContactAnticipator | None = None
    contact_learner: ContactLearner | None = None

    def set_initial_state(self, root_context) -> None:
        """The arm at rest at its initial positions."""
        plant_ctx = self.plant.GetMyMutableContextFromRoot(root_context)
        self.plant.SetPositions(plant_ctx, self.iiwa, self.initial_positions)
        self.plant.SetVelocities(plant_ctx, self.iiwa, np.zeros(7))

    def tool_position(self, plant_context) -> np.ndarray:
        """The tool frame's origin in the world, from the simulated plant."""
        return self.plant.GetFrameByName(TOOL_FRAME).CalcPoseInWorld(plant_context).translation()


# Signals logged by default: name -> (system attribute, output port name).
LOGGED_SIGNALS = {
    "desired_pose": ("plan_source", "desired_pose"),
    "desired_velocity": ("plan_source", "desired_velocity"),
    "desired_acceleration": ("plan_source", "desired_acceleration"),
    "force_target": ("plan_source", "force_target"),
    "force_axes": ("plan_source", "force_axes"),
    "measured_force": ("sensor", "force"),
    "measured_torque": ("sensor", "torque"),
    "tool_pose": ("controller", "tool_pose"),
    "tool_velocity": ("controller", "tool_velocity"),
    "stiffness": ("controller", "stiffness"),
    "force_error": ("controller", "force_error"),
    "commanded_wrench": ("controller", "commanded_wrench"),
    "joint_torques": ("controller", "joint_torques"),
}


def build_station(scenario: Scenario, meshcat: Meshcat | None = None, *,
                  controller_kind: str | None = None, log: bool = True,
                  source: str = "<scenario>") -> Station:
    """The scenario's station as a Diagram (issue 2; design.md "Layout").

    `controller_kind` overrides `scenario.controller.kind`. With `log`, every
    signal in LOGGED_SIGNALS and the plant state are logged at the control rate.
    """
    builder = DiagramBuilder()
    config = MultibodyPlantConfig(time_step=scenario.time_step, discrete_contact_approximation="sap",
                                  contact_model="hydroelastic_with_fallback")
    plant, scene_graph = AddMultibodyPlant(config, builder)
    plant.set_name("plant")
    iiwa, tool_instance = add_arm_and_tool(plant, scenario.tool)
    add_environment(plant, scenario)
    plant.Finalize()
    _filter_robot_self_collisions(plant, scene_graph, [iiwa, tool_instance])

    controller_plant = make_controller_plant(scenario.tool)
    q0 = initial_positions(scenario, controller_plant, source)
    plan = TaskPlan.from_scenario(scenario.plan)
    c = scenario.controller
    period = 1.0 / c.control_rate_hz

    ch = scenario.contact_handling
    if ch.enabled:
        plan_source = builder.AddNamedSystem("plan", TrajectoryRetimer(
            plan, collision_stiffness=ch.collision_stiffness, impactless_stiffness=c.stiffness_max,
            period_s=period))
    else:
        plan_source = builder.AddNamedSystem("plan", TaskPlanSource(plan))
    sensor = builder.AddNamedSystem("wrench_sensor", WrenchSensor(
        plant, plant.GetBodyByName(TOOL_FRAME, tool_instance), plant.GetFrameByName(SENSOR_FRAME),
        period_s=scenario.time_step, force_noise_std=scenario.sensor.force_noise_std,
        torque_noise_std=scenario.sensor.torque_noise_std, cutoff_hz=scenario.sensor.cutoff_hz,
        seed=scenario.seed, spike_times_s=scenario.sensor.spike_times_s,
        spike_force_N=scenario.sensor.spike_force_N))
    law = base_law = make_control_law(controller_kind or c.kind, c, source)
    host = AVICController if isinstance(law, AVICLaw) else TaskSpaceController
    if ch.enabled:
        law, host = TransitionBlendLaw(base_law), TaskSpaceController
    controller = builder.AddNamedSystem("controller", host(
        controller_plant, law, period_s=period, nominal_posture=q0,
        nullspace_stiffness=c.nullspace_stiffness, nullspace_damping=c.nullspace_damping))

    builder.Connect(plant.get_reaction_forces_output_port(), sensor.GetInputPort("reaction_forces"))
    builder.Connect(plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    builder.Connect(plant.get_body_spatial_velocities_output_port(), sensor.GetInputPort("body_spatial_velocities"))
    builder.Connect(plant.get_body_spatial_accelerations_output_port(),
                    sensor.GetInputPort("body_spatial_accelerations"))
    builder.Connect(plant.get_state_output_port(iiwa), controller.GetInputPort("robot_state"))
    for name in ("desired_pose", "desired_velocity", "desired_acceleration", "force_target", "force_axes"):
        builder.Connect(plan_source.GetOutputPort(name), controller.GetInputPort(name))
    builder.Connect(sensor.GetOutputPort("force"), controller.GetInputPort("measured_force"))
    builder.Connect(sensor.GetOutputPort("torque"), controller.GetInputPort("measured_torque"))
    builder.Connect(controller.GetOutputPort("joint_torques"), plant.get_actuation_input_port(iiwa))
    if scenario.force_field is not None:
        field = builder.AddNamedSystem("force_field", ForceField(
            plant, plant.GetBodyByName(TOOL_FRAME, tool_instance), scenario.force_field, plan.duration_s))
        builder.Connect(plant.get_body_poses_output_port(), field.GetInputPort("body_poses"))
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        field.GetInputPort("body_spatial_velocities"))
        builder.Connect(field.get_output_port(), plant.get_applied_spatial_force_input_port())

    mode_detector = None
    md = scenario.mode_detection
    if md.enabled and isinstance(base_law, AVICLaw):
        library = ModeLibrary(threshold=md.threshold, confidence_threshold=md.confidence_threshold)
        mode_detector = builder.AddNamedSystem("mode_detector", ModeDetector(library, md, period))  # md IS-A DetectorParams
        builder.Connect(sensor.GetOutputPort("force"), mode_detector.GetInputPort("measured_force"))
        for name in ("tool_velocity", "tool_pose", "prediction_error"):
            builder.Connect(controller.GetOutputPort(name), mode_detector.GetInputPort(name))
        builder.Connect(mode_detector.GetOutputPort("mode"), controller.GetInputPort("mode"))
        builder.Connect(mode_detector.GetOutputPort("in_detection"), controller.GetInputPort("force_max_stiffness"))

    collision_detector = anticipator = learner = None
    if ch.enabled:
        collision_detector, anticipator, learner = _add_contact_handling(
            builder, scenario, plan_source, controller, sensor, period)

    systems = {"plan_source": plan_source, "sensor": sensor, "controller": controller,
               "mode_detector": mode_detector}
    loggers: dict[str, VectorLogSink] = {}
    if log:
        for name, (system, port) in LOGGED_SIGNALS.items():
            loggers[name] = LogVectorOutput(systems[system].GetOutputPort(port), builder, period)
        for name in law.OUTPUTS:                   # the law's own signals (λ, predictions, ...)
            loggers[name] = LogVectorOutput(controller.GetOutputPort(name), builder, period)
        if mode_detector is not None:
            for name in ("mode", "confidence", "runner_up_confidence", "in_detection"):
                loggers[name] = LogVectorOutput(mode_detector.GetOutputPort(name), builder, period)
        if ch.enabled:
            extra = {plan_source: ("plan_time", "transition_alpha", "transition_stiffness"),
                     collision_detector: ("collision_count", "collision_state"),
                     anticipator: ("next_contact_kind", "distance_to_region", "in_region")}
            for system, names in extra.items():
                for name in names:
                    loggers[name] = LogVectorOutput(system.GetOutputPort(name), builder, period)
        loggers["robot_state"] = LogVectorOutput(plant.get_state_output_port(iiwa), builder, period)

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    diagram.set_name(scenario.name)
    return Station(diagram=diagram, plant=plant, scene_graph=scene_graph,
                   controller_plant=controller_plant, controller=controller, sensor=sensor,
                   plan_source=plan_source, plan=plan, iiwa=iiwa, initial_positions=q0,
                   loggers=loggers, visualizer=visualizer, mode_detector=mode_detector,
                   collision_detector=collision_detector, anticipator=anticipator, contact_learner=learner)


def _add_contact_handling(builder: DiagramBuilder, scenario: Scenario, retimer: TrajectoryRetimer,
                          controller: TaskSpaceController, sensor: WrenchSensor, period: float):
    """The CollisionDetector and ContactAnticipator, wired to the retimer and the blended law."""
    ch = scenario.contact_handling
    beliefs = ContactBeliefs.from_expected(
        scenario.expected_contacts, process_std=ch.process_std_m, R=np.full(3, ch.measurement_std_m**2),
        region_n_std=ch.region_n_std, discovery_std=ch.discovery_std_m)
    learner = ContactLearner(beliefs, ch.approach_settings(scenario.desired_impact_force_N), ch.region_n_std,
                             ch.blend_time_s)
    detector = builder.AddNamedSystem("collision_detector", CollisionDetector(ch.collision_params(), period))
    anticipator = builder.AddNamedSystem("contact_anticipator", ContactAnticipator(
        beliefs, period, ch.region_n_std))
    for system in (detector, anticipator):
        for name in ("tool_pose", "tool_velocity"):
            builder.Connect(controller.GetOutputPort(name), system.GetInputPort(name))
    builder.Connect(sensor.GetOutputPort("force"), detector.GetInputPort("measured_force"))
    builder.Connect(detector.GetOutputPort("collision_count"), retimer.GetInputPort("collision_count"))
    builder.Connect(detector.GetOutputPort("collision_count"), anticipator.GetInputPort("collision_count"))
    for name in ("transition_alpha", "transition_stiffness", "transition_kind"):
        builder.Connect(retimer.GetOutputPort(name), controller.GetInputPort(name))
    return detector, anticipator, learner
