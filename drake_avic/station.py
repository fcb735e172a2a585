"""The world of a scenario (manipulation's HardwareStation): the iiwa14 with its tool, the
table and its friction patches, obstacles, the wrench sensor and the force field, exporting the
robot's interface as named ports (`WORLD_PORTS`). The controller stack (`controllers.py`)
has the same port names; `closed_loop.build_closed_loop` joins the two.

Contact (docs/architecture.md, "Contact"): the tool block is compliant
hydroelastic; the table, its patches and obstacles are rigid hydroelastic.
The arm's links keep primitive collision shapes without hydroelastic
properties (point contact is the fallback should they touch the scene) and
never collide with each other or with the tool.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import (
    AddContactMaterial, AddRigidHydroelasticProperties, Box, CollisionFilterDeclaration,
    GeometrySet, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, ProximityProperties,
    Role, SceneGraph)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant, CoulombFriction, MultibodyPlant, MultibodyPlantConfig)
from pydrake.multibody.tree import FixedOffsetFrame, ModelInstanceIndex
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Multiplexer

from drake_avic.kinematics import ToolIK, tool_pose
from drake_avic.core.motion.plan import FACING_DOWN_RPY, TaskPlan
from drake_avic.io.resources import models_dir
from drake_avic.scenario import Scenario, ScenarioError, Tool
from drake_avic.systems.force_field import ForceField
from drake_avic.systems.wrench_sensor import WrenchSensor

TOOL_FRAME = "tool_body"          # the tool frame T: the block's geometric centre
SENSOR_FRAME = "ft_sensor"        # on the tool's top face, welded to the flange
TABLE_LAYER_M = 0.01              # thickness of the table-top tiles carrying friction
START_TOLERANCE_M = 0.01          # robot.initial_positions must put the tool this close to plan.start ...
START_TOLERANCE_RAD = np.radians(5.0)   # ... and this close to facing down
LIMIT_MARGIN_RAD = 0.01           # ... with every joint this far inside its limits
REACH_SPACING_M = 0.05            # reachability is checked this often along each segment


def _tool_sdf(tool: Tool) -> str:
    """models/tool_block.sdf with the scenario's tool values substituted."""
    ET.register_namespace("drake", "http://drake.mit.edu")
    tree = ET.parse(models_dir() / "tool_block.sdf")
    root = tree.getroot()
    sx, sy, sz = tool.size
    m = tool.mass
    inertia = {"ixx": m / 12 * (sy**2 + sz**2), "iyy": m / 12 * (sx**2 + sz**2),
               "izz": m / 12 * (sx**2 + sy**2)}
    for el in root.iter("mass"):
        el.text = repr(m)
    for name, value in inertia.items():
        for el in root.iter(name):
            el.text = repr(value)
    for el in root.iter("size"):
        el.text = f"{sx!r} {sy!r} {sz!r}"
    ns = "{http://drake.mit.edu}"
    values = {"hydroelastic_modulus": tool.hydroelastic_modulus,
              "relaxation_time": tool.relaxation_time,
              "hunt_crossley_dissipation": tool.hunt_crossley_dissipation,
              "mu_dynamic": tool.friction, "mu_static": tool.friction}
    for name, value in values.items():
        for el in root.iter(ns + name):
            el.text = repr(value)
    return ET.tostring(root, encoding="unicode")


def add_arm_and_tool(plant: MultibodyPlant, tool: Tool) -> tuple[ModelInstanceIndex, ModelInstanceIndex]:
    """The iiwa14 welded to the world and the tool welded to its flange via the sensor frame."""
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(models_dir() / "package.xml"))
    (iiwa,) = parser.AddModels(url="package://drake_avic/iiwa14.sdf")
    (tool_instance,) = parser.AddModelsFromString(_tool_sdf(tool), "sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0", iiwa))
    tool_body = plant.GetBodyByName(TOOL_FRAME, tool_instance)
    sensor = plant.AddFrame(FixedOffsetFrame(
        SENSOR_FRAME, tool_body.body_frame(), RigidTransform([0.0, 0.0, -0.5 * tool.size[2]])))
    plant.WeldFrames(plant.GetFrameByName("iiwa_flange", iiwa), sensor, RigidTransform())
    return iiwa, tool_instance


def make_controller_plant(tool: Tool) -> MultibodyPlant:
    """An arm-and-tool plant (continuous, no scene) for the controller's model-based terms."""
    plant = MultibodyPlant(time_step=0.0)
    add_arm_and_tool(plant, tool)
    plant.Finalize()
    return plant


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


# The world's ports (manipulation's HardwareStation style); the controller stack has the same names.
WORLD_PORTS = {
    "iiwa.state_estimated": "out: [q; v] of the arm (14)",
    "iiwa.torque": "in: joint torques commanded (7), gravity compensation included",
    "tool.wrench_measured": "out: [force; torque] the environment exerts on the tool (6), the sensor's",
    "iiwa.generalized_contact_forces": "out: the contact forces on the arm in joint space (7), for SimIiwaDriver",
}


@dataclass
class Station:
    """The world of a scenario: its diagram (exporting WORLD_PORTS) and the pieces a caller needs."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    sensor: WrenchSensor
    iiwa: ModelInstanceIndex
    visualizer: MeshcatVisualizer | None = None

    def tool_position(self, plant_context) -> np.ndarray:
        """The tool frame's origin in the world, from the simulated plant."""
        return self.plant.GetFrameByName(TOOL_FRAME).CalcPoseInWorld(plant_context).translation()


def _solve_facing_down(ik: ToolIK, point, field: str, source: str, guess=None) -> np.ndarray:
    q = ik.solve(np.asarray(point, dtype=float), guess)
    if q is None:
        raise ScenarioError(source, field, f"{list(point)} is not reachable with the tool facing down")
    return q


def _point(p) -> str:
    return "[" + ", ".join(f"{v:.3f}" for v in p) + "]"


def check_initial_positions(q: np.ndarray, controller_plant: MultibodyPlant, start,
                            source: str = "<scenario>") -> None:
    """Raise ScenarioError unless q is inside the joint limits and puts the tool at `start` facing down."""
    lower, upper = controller_plant.GetPositionLowerLimits(), controller_plant.GetPositionUpperLimits()
    for j, (v, lo, hi) in enumerate(zip(q, lower, upper)):
        if not lo + LIMIT_MARGIN_RAD <= v <= hi - LIMIT_MARGIN_RAD:
            raise ScenarioError(source, f"robot.initial_positions[{j}]",
                                f"joint {j + 1} at {v:g} rad is not inside its limits [{lo:.3f}, {hi:.3f}] rad "
                                f"(by at least {LIMIT_MARGIN_RAD:g} rad)")
    X = tool_pose(controller_plant, q)
    off = float(np.linalg.norm(X.translation() - np.asarray(start, dtype=float)))
    if off > START_TOLERANCE_M:
        raise ScenarioError(source, "robot.initial_positions",
                            f"puts the tool at {_point(X.translation())}, {off:.3f} m from plan.start "
                            f"{_point(start)} (tolerance {START_TOLERANCE_M:g} m)")
    R_down = RotationMatrix(RollPitchYaw(FACING_DOWN_RPY))
    tilt = X.rotation().InvertAndCompose(R_down).ToAngleAxis().angle()
    if tilt > START_TOLERANCE_RAD:
        raise ScenarioError(source, "robot.initial_positions",
                            f"turns the tool {np.degrees(tilt):.1f} deg from the plan's facing-down orientation "
                            f"(roll-pitch-yaw [pi, 0, pi]; tolerance {np.degrees(START_TOLERANCE_RAD):g} deg)")


def initial_positions(scenario: Scenario, controller_plant: MultibodyPlant,
                      source: str = "<scenario>") -> np.ndarray:
    """`robot.initial_positions` (checked against plan.start), or the IK solution for `plan.start`."""
    if scenario.robot.initial_positions is not None:
        q = np.asarray(scenario.robot.initial_positions, dtype=float)
        check_initial_positions(q, controller_plant, scenario.plan.start, source)
        return q
    return _solve_facing_down(ToolIK(controller_plant), scenario.plan.start, "plan.start", source)


def _penetration(p, half: np.ndarray, center, size) -> float:
    """How far a box of half-extents `half` at p must move to clear the box (center, size); <= 0: clear."""
    p, center, half_b = np.asarray(p, dtype=float), np.asarray(center, dtype=float), 0.5 * np.asarray(size)
    return float(np.minimum(p + half - (center - half_b), center + half_b - (p - half)).min())


def check_plan_clear_of_scene(scenario: Scenario, source: str = "<scenario>") -> None:
    """Raise ScenarioError if the tool, at plan.start or a waypoint, is deep inside the table or an obstacle.

    Contact plans push the tool a little past a surface on purpose; more than half
    the tool's height is taken as a mistake.
    """
    half = 0.5 * np.asarray(scenario.tool.size, dtype=float)
    boxes = [("the table", scenario.table.center, scenario.table.size)]
    boxes += [(f"obstacles[{i}] ({o.name})", o.center, o.size) for i, o in enumerate(scenario.obstacles)]
    points = [("plan.start", scenario.plan.start)]
    points += [(f"plan.segments[{i}].to", seg.to) for i, seg in enumerate(scenario.plan.segments)]
    for field_path, p in points:
        for name, center, size in boxes:
            depth = _penetration(p, half, center, size)
            if depth > half[2]:
                raise ScenarioError(source, field_path,
                                    f"the tool (a {' x '.join(f'{v:g}' for v in scenario.tool.size)} m box centred "
                                    f"at {_point(p)}) would be {100 * depth:.1f} cm inside {name}; at most "
                                    f"{100 * half[2]:g} cm (half the tool's height) is allowed")


def _path_samples(path, spacing: float = REACH_SPACING_M) -> list[tuple[float, np.ndarray]]:
    """(s, point) strictly inside a segment's path, at most `spacing` apart along it."""
    dense = np.array([path.at(s)[0] for s in np.linspace(0.0, 1.0, 101)])
    length = np.linalg.norm(np.diff(dense, axis=0), axis=1).sum()
    n = int(np.ceil(length / spacing))
    return [(s, path.at(s)[0]) for s in np.linspace(0.0, 1.0, n + 1)[1:-1]]


def check_plan_reachable(scenario: Scenario, source: str = "<scenario>",
                         controller_plant: MultibodyPlant | None = None) -> None:
    """Raise ScenarioError naming the first plan point the arm cannot reach facing down.

    Also checks, first, that plan points are clear of the scene and that
    robot.initial_positions put the tool at plan.start. Points along each segment
    are checked every REACH_SPACING_M, not only its end.
    """
    check_plan_clear_of_scene(scenario, source)
    plant = controller_plant or make_controller_plant(scenario.tool)
    if scenario.robot.initial_positions is not None:
        check_initial_positions(np.asarray(scenario.robot.initial_positions, dtype=float), plant,
                                scenario.plan.start, source)
    ik = ToolIK(plant)
    q = _solve_facing_down(ik, scenario.plan.start, "plan.start", source)
    plan = TaskPlan.from_scenario(scenario.plan)
    for i, (seg, path) in enumerate(zip(scenario.plan.segments, plan.paths)):
        for s, point in _path_samples(path):
            q_next = ik.solve(point, q)
            if q_next is None:
                _solve_facing_down(ik, seg.to, f"plan.segments[{i}].to", source)   # the end itself?
                shape = "line" if seg.circle_center is None else "arc"
                raise ScenarioError(source, f"plan.segments[{i}]",
                                    f"the {shape} leaves the arm's reach (tool facing down) at {_point(point)}, "
                                    f"{s:.0%} of the way to {_point(seg.to)}")
            q = q_next
        q = _solve_facing_down(ik, seg.to, f"plan.segments[{i}].to", source, q)


def build_station(scenario: Scenario, meshcat: Meshcat | None = None) -> Station:
    """The scenario's world as a Diagram: the plant with hydroelastic contact, its scene graph,
    the wrench sensor and the force field, exporting the robot's interface (`WORLD_PORTS`).

    With `meshcat`, a MeshcatVisualizer draws the scene (as manipulation's MakeHardwareStation).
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
    tool_body = plant.GetBodyByName(TOOL_FRAME, tool_instance)

    sensor = builder.AddNamedSystem("wrench_sensor", WrenchSensor(
        plant, tool_body, plant.GetFrameByName(SENSOR_FRAME),
        period_s=scenario.time_step, force_noise_std=scenario.sensor.force_noise_std,
        torque_noise_std=scenario.sensor.torque_noise_std, cutoff_hz=scenario.sensor.cutoff_hz,
        seed=scenario.seed, spike_times_s=scenario.sensor.spike_times_s,
        spike_force_N=scenario.sensor.spike_force_N))
    builder.Connect(plant.get_reaction_forces_output_port(), sensor.GetInputPort("reaction_forces"))
    builder.Connect(plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    builder.Connect(plant.get_body_spatial_velocities_output_port(), sensor.GetInputPort("body_spatial_velocities"))
    builder.Connect(plant.get_body_spatial_accelerations_output_port(),
                    sensor.GetInputPort("body_spatial_accelerations"))
    wrench = builder.AddNamedSystem("wrench_join", Multiplexer([3, 3]))
    builder.Connect(sensor.GetOutputPort("force"), wrench.get_input_port(0))
    builder.Connect(sensor.GetOutputPort("torque"), wrench.get_input_port(1))
    if scenario.force_field is not None:
        duration_s = TaskPlan.from_scenario(scenario.plan).duration_s
        field = builder.AddNamedSystem("force_field", ForceField(plant, tool_body, scenario.force_field, duration_s))
        builder.Connect(plant.get_body_poses_output_port(), field.GetInputPort("body_poses"))
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        field.GetInputPort("body_spatial_velocities"))
        builder.Connect(field.get_output_port(), plant.get_applied_spatial_force_input_port())

    builder.ExportOutput(plant.get_state_output_port(iiwa), "iiwa.state_estimated")
    builder.ExportInput(plant.get_actuation_input_port(iiwa), "iiwa.torque")
    builder.ExportOutput(wrench.get_output_port(), "tool.wrench_measured")
    builder.ExportOutput(plant.get_generalized_contact_forces_output_port(iiwa), "iiwa.generalized_contact_forces")
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram=diagram, plant=plant, scene_graph=scene_graph, sensor=sensor, iiwa=iiwa,
                   visualizer=visualizer)
