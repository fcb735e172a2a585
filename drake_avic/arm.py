"""The arm and its tool as a Drake model: the iiwa14 welded to the world, the tool block welded
to its flange through the force/torque sensor's frame (models/iiwa14.sdf, models/tool_block.sdf).

Both the station (the simulated world) and the controller (its model-based terms), and the
scenario's reachability checks, build the same model from a `Tool`.
"""

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, ModelInstanceIndex

from drake_avic.io.resources import models_dir

__all__ = ["HYDROELASTIC_MODULUS_RANGE_PA", "SENSOR_FRAME", "TOOL_FRAME", "TOOL_MASS_RANGE_KG", "Tool",
           "add_arm_and_tool", "base_cylinder", "make_controller_plant"]

TOOL_FRAME = "tool_body"          # the tool frame T: the block's geometric centre
SENSOR_FRAME = "ft_sensor"        # on the tool's top face, welded to the flange
BASE_LINK = "iiwa_link_0"         # welded at the world origin

#: The tool's plausible mass (kg): up to the iiwa14's rated payload, and heavy enough that its own
#: dynamics do not vanish against the contact's.
TOOL_MASS_RANGE_KG = (0.01, 14.0)
#: The tool's plausible hydroelastic modulus (Pa): from soft foam (1e4 Pa sinks about 3 mm under a
#: 10 N press on the 8 cm tool; softer, the press goes unfelt) to hard plastic.
HYDROELASTIC_MODULUS_RANGE_PA = (1.0e4, 1.0e9)


@dataclass
class Tool:
    size: list[float] = field(default_factory=lambda: [0.08, 0.08, 0.04])  # m
    mass: float = 0.4  # kg
    friction: float = 0.6
    hydroelastic_modulus: float = 1.0e5  # Pa (docs/architecture.md, "Contact")
    hunt_crossley_dissipation: float = 5.0  # s/m (TAMSI, Lagged, Similar)
    relaxation_time: float = 0.0005  # s, the dissipation SAP uses (docs/architecture.md, "Contact")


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


def base_cylinder() -> tuple[tuple[float, float, float], float, float]:
    """The robot base's collision cylinder (link 0, vertical, welded at the world origin) as
    models/iiwa14.sdf gives it: (centre, radius, length), m."""
    root = ET.parse(models_dir() / "iiwa14.sdf").getroot()
    collision = root.find(f".//link[@name='{BASE_LINK}']/collision")
    x, y, z = (float(v) for v in collision.find("pose").text.split()[:3])
    cylinder = collision.find("geometry/cylinder")
    return (x, y, z), float(cylinder.find("radius").text), float(cylinder.find("length").text)


def add_arm_and_tool(plant: MultibodyPlant, tool: Tool) -> tuple[ModelInstanceIndex, ModelInstanceIndex]:
    """The iiwa14 welded to the world and the tool welded to its flange via the sensor frame."""
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(models_dir() / "package.xml"))
    (iiwa,) = parser.AddModels(url="package://drake_avic/iiwa14.sdf")
    (tool_instance,) = parser.AddModelsFromString(_tool_sdf(tool), "sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(BASE_LINK, iiwa))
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
