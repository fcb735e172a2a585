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
    Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, ProximityProperties, Role, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import RandomSource

from drake_avic.arm import SENSOR_FRAME, TOOL_FRAME, Tool, add_arm_and_tool
from drake_avic.config import Scenario
from drake_avic.resolved import ResolvedScenario
from drake_avic.systems.force_field import ForceField
from drake_avic.systems.state_outputs import SIGNALS_PORT
from drake_avic.systems.wrench_sensor import WrenchSensor, add_noise_source, seed_noise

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


# The world's ports (manipulation's HardwareStation style); the controller stack has the same names.
WORLD_PORTS = {
    "iiwa.state_estimated": "out: [q; v] of the arm (14)",
    "iiwa.torque": "in: joint torques commanded (7), gravity compensation included",
    "tool.wrench_measured": "out: [force; torque] the environment exerts on the tool (6), the sensor's",
    "iiwa.generalized_contact_forces": "out: the contact forces on the arm in joint space (7), for SimIiwaDriver",
    # (added) for the results only, never the controllers: what the physics did, not what was measured
    "tool.wrench_true": "out: [force; torque] the environment exerts on the tool (6), the physics' (no sensor noise or fault)",
}
TRUE_WRENCH_PORT = "tool.wrench_true"


@dataclass
class Station:
    """The world of a scenario: its diagram (exporting WORLD_PORTS) and the pieces a caller needs."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    sensor: WrenchSensor | None                               # None: built without sensing
    iiwa: ModelInstanceIndex
    initial_positions: np.ndarray
    seed: int = 0                                             # trial k's sensor noise: seed + k - 1
    sensor_noise: RandomSource | None = None                  # with a sensor noise std > 0
    visualizer: MeshcatVisualizer | None = None

    def set_initial_state(self, root_context, trial: int = 1) -> None:
        """The arm at rest at its initial positions; the sensor noise stream of `trial` (seed + trial - 1)."""
        plant_ctx = self.plant.GetMyMutableContextFromRoot(root_context)
        self.plant.SetPositions(plant_ctx, self.iiwa, self.initial_positions)
        self.plant.SetVelocities(plant_ctx, self.iiwa, np.zeros(len(self.initial_positions)))
        if self.sensor_noise is not None:
            seed_noise(self.sensor_noise, root_context, self.seed + trial - 1)

    def tool_position(self, plant_context) -> np.ndarray:
        """The tool frame's origin in the world, from the simulated plant."""
        return self.plant.GetFrameByName(TOOL_FRAME).CalcPoseInWorld(plant_context).translation()


def build_station(resolved: ResolvedScenario, meshcat: Meshcat | None = None, *, sensing: bool = True) -> Station:
    """The scenario's world as a Diagram: the plant with hydroelastic contact, its scene graph,
    the wrench sensor and the force field, exporting the robot's interface (`WORLD_PORTS`).
    Without `sensing`: the plant and its scene graph only (no Python system, no
    `tool.wrench_measured`; the cost of the physics alone, benchmarks/bench_station.py).

    With `meshcat`, a MeshcatVisualizer draws the scene (as manipulation's MakeHardwareStation).
    The arm's initial and default positions are the resolved ones.
    """
    scenario, q0 = resolved.scenario, resolved.initial_positions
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
    plant.SetDefaultPositions(iiwa, q0)      # so a default or random Context (Monte Carlo) starts there too

    sensor = sensor_noise = None
    if sensing:
        sensor, sensor_noise = _add_sensing(builder, scenario, plant, tool_body, resolved.plan.duration_s)
    builder.ExportOutput(plant.get_state_output_port(iiwa), "iiwa.state_estimated")
    builder.ExportInput(plant.get_actuation_input_port(iiwa), "iiwa.torque")
    if sensor is not None:
        builder.ExportOutput(sensor.GetOutputPort(SIGNALS_PORT), "tool.wrench_measured")   # [force; torque]
        builder.ExportOutput(sensor.get_true_wrench_output_port(), TRUE_WRENCH_PORT)
    builder.ExportOutput(plant.get_generalized_contact_forces_output_port(iiwa), "iiwa.generalized_contact_forces")
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram=diagram, plant=plant, scene_graph=scene_graph, sensor=sensor, iiwa=iiwa,
                   initial_positions=q0, seed=scenario.seed, sensor_noise=sensor_noise, visualizer=visualizer)


def _add_sensing(builder: DiagramBuilder, scenario: Scenario, plant: MultibodyPlant,
                 tool_body, duration_s: float) -> tuple[WrenchSensor, RandomSource | None]:
    """The wrench sensor (with its noise source) and the force field, on the plant's ports."""
    sensor = builder.AddNamedSystem("wrench_sensor", WrenchSensor(
        plant, tool_body, plant.GetFrameByName(SENSOR_FRAME),
        period_s=scenario.time_step, force_noise_std=scenario.sensor.force_noise_std,
        torque_noise_std=scenario.sensor.torque_noise_std, cutoff_hz=scenario.sensor.cutoff_hz,
        spike_times_s=scenario.sensor.spike_times_s, spike_force_N=scenario.sensor.spike_force_N,
        faults=scenario.faults))
    sensor_noise = add_noise_source(builder, sensor) if sensor.noisy else None
    builder.Connect(plant.get_reaction_forces_output_port(), sensor.get_reaction_forces_input_port())
    builder.Connect(plant.get_body_poses_output_port(), sensor.get_body_poses_input_port())
    builder.Connect(plant.get_body_spatial_velocities_output_port(), sensor.get_body_spatial_velocities_input_port())
    builder.Connect(plant.get_body_spatial_accelerations_output_port(),
                    sensor.get_body_spatial_accelerations_input_port())
    if scenario.force_field is not None:
        field = builder.AddNamedSystem("force_field", ForceField(plant, tool_body, scenario.force_field, duration_s))
        builder.Connect(plant.get_body_poses_output_port(), field.get_body_poses_input_port())
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        field.get_body_spatial_velocities_input_port())
        builder.Connect(field.get_output_port(), plant.get_applied_spatial_force_input_port())
    return sensor, sensor_noise
