"""Checks of a scenario's plan against the arm and the scene: the table and obstacles clear of the
robot's base, the tool clear of them at the plan's points and along its whole path (every
SWEEP_SPACING_M), `robot.initial_positions` at `plan.start`, every plan point reachable with the
tool facing down (checked every REACH_SPACING_M along each segment). They build the arm's model,
so they run after `validate` (the CLI's `run`, sweeps; `build_station` solves the initial positions).
"""
from __future__ import annotations

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant

from drake_avic.arm import base_cylinder, make_controller_plant
from drake_avic.config.errors import ScenarioError
from drake_avic.config.schema import Scenario
from drake_avic.core.motion.plan import FACING_DOWN_RPY, TaskPlan
from drake_avic.kinematics import ToolIK, tool_pose

__all__ = ["check_initial_positions", "check_plan_clear_of_scene", "check_plan_reachable", "initial_positions"]

START_TOLERANCE_M = 0.01          # robot.initial_positions must put the tool this close to plan.start ...
START_TOLERANCE_RAD = np.radians(5.0)   # ... and this close to facing down
LIMIT_MARGIN_RAD = 0.01           # ... with every joint this far inside its limits
REACH_SPACING_M = 0.05            # reachability is checked this often along each segment
SWEEP_SPACING_M = 0.005           # the tool's clearance of the scene this often (the depth is allowed 2 cm)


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


def _penetration(p, half: np.ndarray, center, size) -> np.ndarray:
    """How far a box of half-extents `half` at each of the points p (N, 3) must move to clear the box
    (center, size), per point; <= 0: clear."""
    p, center, half_b = np.asarray(p, dtype=float), np.asarray(center, dtype=float), 0.5 * np.asarray(size)
    return np.minimum(p + half - (center - half_b), center + half_b - (p - half)).min(axis=-1)


def _boxes(scenario: Scenario) -> list[tuple[str, str, list[float], list[float]]]:
    """(field path, name in messages, centre, size) of the table and every obstacle."""
    boxes = [("table", "the table", scenario.table.center, scenario.table.size)]
    return boxes + [(f"obstacles[{i}]", f"obstacles[{i}] ({o.name})", o.center, o.size)
                    for i, o in enumerate(scenario.obstacles)]


def _check_base_clear(scenario: Scenario, source: str) -> None:
    """Raise ScenarioError if the table or an obstacle cuts into the robot's base (link 0's cylinder)."""
    (cx, cy, cz), radius, length = base_cylinder()
    for field_path, name, center, size in _boxes(scenario):
        lo, hi = np.asarray(center) - 0.5 * np.asarray(size), np.asarray(center) + 0.5 * np.asarray(size)
        nearest = np.clip([cx, cy], lo[:2], hi[:2])         # the box's point nearest the base's axis
        if np.hypot(*(nearest - [cx, cy])) < radius and lo[2] < cz + 0.5 * length and hi[2] > cz - 0.5 * length:
            raise ScenarioError(source, field_path, f"{name} cuts into the robot's base (a cylinder of radius "
                                                    f"{radius:g} m and height {length:g} m around the origin)")


def _deepest(scenario: Scenario, points) -> tuple[float, np.ndarray, int, str]:
    """(depth, point, its index, box name) of the deepest of `points` the tool centred there reaches
    into the table or an obstacle (depth <= 0: clear of them all)."""
    half, points = 0.5 * np.asarray(scenario.tool.size, dtype=float), np.asarray(points, dtype=float)
    found = []
    for _, name, center, size in _boxes(scenario):
        depth = _penetration(points, half, center, size)
        k = int(np.argmax(depth))
        found.append((float(depth[k]), points[k], k, name))
    return max(found, key=lambda f: f[0])


def _check_clear(scenario: Scenario, source: str, field_path: str, points, where=lambda k: "") -> None:
    """Raise ScenarioError if the tool centred at any of `points` is more than half its height
    inside a box, naming the deepest; `where(k)` describes point k in the message."""
    depth, p, k, name = _deepest(scenario, points)
    half_height = 0.5 * scenario.tool.size[2]
    if depth > half_height:
        raise ScenarioError(source, field_path,
                            f"the tool (a {' x '.join(f'{v:g}' for v in scenario.tool.size)} m box centred "
                            f"at {_point(p)}{where(k)}) would be {100 * depth:.1f} cm inside {name}; at most "
                            f"{100 * half_height:g} cm (half the tool's height) is allowed")


def check_plan_clear_of_scene(scenario: Scenario, source: str = "<scenario>", plan: TaskPlan | None = None) -> None:
    """Raise ScenarioError if the table or an obstacle cuts into the robot's base, or if the tool, at
    plan.start, a waypoint or anywhere on the path between them, is deep inside one.

    Contact plans push the tool a little past a surface on purpose; more than half
    the tool's height is taken as a mistake.
    """
    _check_base_clear(scenario, source)
    _check_clear(scenario, source, "plan.start", [scenario.plan.start])
    for i, seg in enumerate(scenario.plan.segments):
        _check_clear(scenario, source, f"plan.segments[{i}].to", [seg.to])
    plan = TaskPlan.from_scenario(scenario.plan) if plan is None else plan
    for i, (seg, path) in enumerate(zip(scenario.plan.segments, plan.paths)):
        samples = _path_samples(path, SWEEP_SPACING_M)
        if samples:
            _check_clear(scenario, source, f"plan.segments[{i}]", [p for _, p in samples],
                         lambda k: f", {samples[k][0]:.0%} of the way to {_point(seg.to)}")


def _path_samples(path, spacing: float = REACH_SPACING_M) -> list[tuple[float, np.ndarray]]:
    """(s, point) strictly inside a segment's path, at most `spacing` apart along it."""
    dense = np.array([path.at(s)[0] for s in np.linspace(0.0, 1.0, 101)])
    length = np.linalg.norm(np.diff(dense, axis=0), axis=1).sum()
    n = int(np.ceil(length / spacing))
    return [(s, path.at(s)[0]) for s in np.linspace(0.0, 1.0, n + 1)[1:-1]]


def check_plan_reachable(scenario: Scenario, source: str = "<scenario>",
                         controller_plant: MultibodyPlant | None = None, plan: TaskPlan | None = None) -> None:
    """Raise ScenarioError naming the first plan point the arm cannot reach facing down.

    Also checks, first, that plan points are clear of the scene and that
    robot.initial_positions put the tool at plan.start. Points along each segment
    are checked every REACH_SPACING_M, not only its end.
    """
    plan = TaskPlan.from_scenario(scenario.plan) if plan is None else plan
    check_plan_clear_of_scene(scenario, source, plan)
    plant = controller_plant or make_controller_plant(scenario.tool)
    if scenario.robot.initial_positions is not None:
        check_initial_positions(np.asarray(scenario.robot.initial_positions, dtype=float), plant,
                                scenario.plan.start, source)
    ik = ToolIK(plant)
    q = _solve_facing_down(ik, scenario.plan.start, "plan.start", source)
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
