"""Plans and robot settings that cannot run are bad input (ScenarioError), not failed trials."""
import numpy as np
import pytest

from drake_avic.core.laws.avic import FixedGMMParams
from drake_avic.law_factory import fit_fixed_model, make_control_law
from drake_avic.io.resources import builtin_diagrams
from drake_avic.config import ScenarioError, load_scenario, parse_scenario
from drake_avic.closed_loop import build_closed_loop
from drake_avic.arm import make_controller_plant
from drake_avic.config import check_plan_reachable, initial_positions

SPRING = builtin_diagrams()["multi_spring"]
COLLISION = builtin_diagrams()["multi_collision"]


def check(path, overrides=()):
    check_plan_reachable(load_scenario(path, overrides), "scene.yaml")


def error(path, overrides=()) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        check(path, overrides)
    assert str(info.value).startswith("scene.yaml: ")
    return info.value


@pytest.fixture(scope="module")
def start_q():
    """The IK solution for multi_spring's plan.start, as a list."""
    scenario = load_scenario(SPRING)
    return [float(v) for v in initial_positions(scenario, make_controller_plant(scenario.tool))]


# -- robot.initial_positions ---------------------------------------------------------


def test_initial_positions_that_put_the_tool_at_plan_start_are_accepted(start_q):
    check(SPRING, [f"robot.initial_positions={start_q}"])


def test_initial_joint_beyond_its_limit_is_named(start_q):
    q = start_q[:6] + [9.0]
    err = error(SPRING, [f"robot.initial_positions={q}"])
    assert err.field == "robot.initial_positions[6]"
    assert "joint 7" in err.message and "3.054" in err.message


def test_initial_positions_far_from_plan_start_are_rejected():
    err = error(SPRING, ["robot.initial_positions=[0, 0, 0, 0, 0, 0, 0]"])
    assert err.field == "robot.initial_positions"
    assert "plan.start" in err.message and "1.156 m" in err.message


def test_initial_positions_that_tilt_the_tool_are_rejected(start_q):
    q = list(start_q)
    q[6] += 0.3                              # the flange turns 17 degrees about the tool axis
    err = error(SPRING, [f"robot.initial_positions={q}"])
    assert err.field == "robot.initial_positions" and "17.2 deg" in err.message


def test_build_closed_loop_checks_initial_positions_too():
    scenario = load_scenario(SPRING, ["robot.initial_positions=[0, 0, 0, 0, 0, 0, 0]"])
    with pytest.raises(ScenarioError, match="robot.initial_positions"):
        build_closed_loop(scenario, log=False, source="scene.yaml")


# -- reachability along segments and clearance of the scene --------------------------


def test_an_arc_leaving_the_reach_between_its_ends_is_rejected():
    err = error(SPRING, ["plan.segments[0].circle_center=[-0.3, 0, 0.35]"])
    assert err.field == "plan.segments[0]"
    assert "arc" in err.message and "reach" in err.message


def test_a_line_through_the_robot_base_is_rejected():
    err = error(SPRING, ["plan.start=[0.5, -0.5, 0.35]",
                         "plan.segments[0]={to: [-0.5, 0.5, 0.35], duration: 12}"])
    assert err.field == "plan.segments[0]"
    point = [float(v) for v in err.message.split(" at [")[1].split("]")[0].split(",")]
    assert 0.1 < np.hypot(point[0], point[1]) < 0.45           # first unreachable point, before the base


def test_a_reachable_line_is_accepted():
    check(SPRING, ["plan.start=[0.5, -0.3, 0.35]", "plan.segments[0]={to: [0.5, 0.3, 0.35], duration: 12}"])


def test_plan_start_inside_the_table_is_rejected():
    err = error(SPRING, ["plan.start=[0.6, 0.0, 0.10]",
                         "plan.segments[0]={to: [0.6, 0.1, 0.35], duration: 12}"])
    assert err.field == "plan.start" and "inside the table" in err.message


def test_waypoint_deep_in_an_obstacle_is_rejected():
    # The wall moved 2 cm towards the plan (moving the waypoint instead would make the next segment
    # travel along the wall's normal, which it force-controls: another error).
    err = error(COLLISION, ["obstacles[0].center=[0.6, 0.20, 0.215]"])       # 3.5 cm into the wall
    assert err.field == "plan.segments[1].to" and "3.5 cm inside obstacles[0] (wall)" in err.message


def test_contact_plans_may_push_a_little_past_surfaces():
    check(COLLISION)          # its waypoints are 5 mm into the table and 1.5 cm into the walls


# -- controller.fixed_gmm_log ----------------------------------------------------------


def test_fixed_gmm_log_that_does_not_exist_is_named_even_with_another_kind(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(SPRING, [f"controller.fixed_gmm_log={tmp_path / 'absent.npz'}"])
    assert info.value.field == "controller.fixed_gmm_log" and "absent.npz" in info.value.message


def _params(log):
    scenario = load_scenario(SPRING)
    scenario.controller.laws["fixed_gmm"] = FixedGMMParams(log=str(log))   # after validation: the file vanished
    return scenario.controller


def test_fixed_gmm_log_that_vanished_after_validation_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError) as info:
        make_control_law(_params(tmp_path / "absent.npz"), "fixed_gmm", "scene.yaml")
    assert str(info.value).startswith("scene.yaml: controller.fixed_gmm_log: ")
    assert "absent.npz" in info.value.message and "no such file" in info.value.message


def test_fixed_gmm_log_that_is_not_an_npz_is_a_scenario_error(tmp_path):
    log = tmp_path / "notes.txt"
    log.write_text("not a log\n")
    scenario = load_scenario(SPRING, [f"controller.fixed_gmm_log={log}"])
    with pytest.raises(ScenarioError) as info:
        build_closed_loop(scenario, controller_kind="fixed_gmm", log=False, source="scene.yaml")
    assert info.value.field == "controller.fixed_gmm_log" and "notes.txt" in info.value.message
    assert "not an .npz archive" in info.value.message


def test_fixed_gmm_log_without_the_signals_is_a_scenario_error(tmp_path):
    log = tmp_path / "log.npz"
    np.savez(log, t=np.zeros(3))
    with pytest.raises(ScenarioError, match="no 'tool_velocity' signal"):
        fit_fixed_model(log)


def test_fixed_gmm_fits_on_a_log_with_the_signals(tmp_path):
    rng = np.random.default_rng(0)
    log = tmp_path / "log.npz"
    np.savez(log, tool_velocity=rng.normal(size=(200, 6)), measured_force=rng.normal(size=(200, 3)),
             measured_torque=rng.normal(size=(200, 3)))
    assert fit_fixed_model(log, 2).n_components == 2


def test_tool_straddling_a_thin_obstacle_is_inside_it():
    text = """
name: t
obstacles: [{name: fin, center: [0.6, 0.0, 0.215], size: [0.4, 0.01, 0.03]}]
plan:
  start: [0.6, 0.0, 0.3]
  segments: [{to: [0.6, 0.0, 0.215], duration: 2}]
"""
    with pytest.raises(ScenarioError) as info:
        check_plan_reachable(parse_scenario(text), "t")    # 1 cm of overlap in y, but 3.5 cm to get out (up)
    assert info.value.field == "plan.segments[0].to" and "3.5 cm inside obstacles[0] (fin)" in info.value.message
