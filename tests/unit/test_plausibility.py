"""Plausibility limits of a scenario (issue 15, "Implausible scenarios accepted"): each a named
one-line error before anything is built or simulated."""
import pytest

from drake_avic.cli import main
from drake_avic.config import ScenarioError, check_plan_clear_of_scene, load_scenario, parse_scenario
from drake_avic.io.resources import builtin_diagrams
from drake_avic import runner
from drake_avic.resolved import MAX_RUN_STEPS, resolve

# down 13 cm in 2 s, then +y 30 cm pressing 10 N, then +y 30 cm
SCENE = """\
name: plausible
plan:
  start: [0.6, -0.3, 0.35]
  segments:
    - {to: [0.6, -0.3, 0.22], duration: 2.0}
    - {to: [0.6, 0.0, 0.22], duration: 3.0, force: [0, 0, -10]}
    - {to: [0.6, 0.3, 0.22], duration: 3.0}
"""
COLLISION = builtin_diagrams()["multi_collision"]


def error(overrides, text=SCENE) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "scene.yaml", overrides)
    assert "\n" not in str(info.value) and info.value.source in ("scene.yaml", "--set")   # --set: its own field
    return info.value


@pytest.mark.parametrize("override, field, words", [
    ("controller.stiffness_max=[1e308, 2000, 2000, 150, 150, 150]", "controller.stiffness_max[0]", "5000 N/m"),
    ("controller.stiffness_free=[300, 300, 300, 30, 30, 1e4]", "controller.stiffness_free[5]", "300 N·m/rad"),
    ("contact_handling.collision_stiffness=[1e6, 1000, 1000, 100, 100, 100]",
     "contact_handling.collision_stiffness[0]", "5000 N/m"),
    ("plan.segments[1].force=[0, 0, -1e308]", "plan.segments[1].force", "150 N"),
    ("controller.desired_impact_force_N=1e4", "controller.desired_impact_force_N", "150 N"),
    ("contact_handling.desired_impact_force_N=500", "contact_handling.desired_impact_force_N", "150 N"),
    ("tool.hydroelastic_modulus=1e-9", "tool.hydroelastic_modulus", "[10000, 1e+09] Pa"),
    ("tool.mass=1e-6", "tool.mass", "[0.01, 14] kg"),
    ("tool.mass=500", "tool.mass", "[0.01, 14] kg"),
    ("plan.segments[0].duration=1e-9", "plan.segments[0].duration", "at least 0.1 s"),
    ("controller.control_rate_hz=0.001", "controller.control_rate_hz", "[100, 10000] Hz"),
    ("time_step=1e-7", "time_step", "[0.0001, 0.01] s"),
])
def test_implausible_values_are_named(override, field, words):
    err = error([override])
    assert err.field == field and words in err.message, str(err)


def test_a_segment_too_fast_for_the_arm_is_named_with_its_speed():
    err = error(["plan.segments[1].duration=0.25"])                # 30 cm in 0.25 s
    assert err.field == "plan.segments[1].duration" and "1.71 m/s, above the plausible 1 m/s" in err.message


def test_a_short_hop_accelerating_beyond_1_g_is_named():
    err = error(["plan.segments[0]={to: [0.6, -0.3, 0.33], duration: 0.1}"])     # 2 cm in 0.1 s
    assert err.field == "plan.segments[0].duration" and "m/s², above the plausible 10 m/s²" in err.message


def test_a_force_target_on_the_axis_the_segment_moves_along_is_named():
    err = error(["plan.segments[1].force=[0, -10, -10]"])         # moves 30 cm along y
    assert err.field == "plan.segments[1].force[1]"
    assert "force-controls y, along which the segment moves 30 cm" in err.message


def test_a_force_target_across_an_arc_is_named():
    err = error(["plan.start=[0.62, 0.0, 0.35]",
                 "plan.segments=[{to: [0.62, 0.0, 0.35], duration: 12, circle_center: [0.52, 0.0, 0.35], "
                 "force: [5, 0, 0]}]"])
    assert err.field == "plan.segments[0].force[0]" and "moves 20 cm" in err.message


def test_limits_at_their_bounds_are_accepted():
    scenario = parse_scenario(SCENE, "scene.yaml", [
        "controller.stiffness_max=[5000, 5000, 5000, 300, 300, 300]", "plan.segments[1].force=[0, 0, -150]",
        "tool.hydroelastic_modulus=1e4", "time_step=1e-4", "controller.control_rate_hz=10000"])
    assert scenario.time_step == 1e-4


# -- the scene against the robot's base and the tool's swept path (no simulation) -------------


def test_every_builtin_diagram_is_plausible_and_clear_of_the_scene():
    for name, path in builtin_diagrams().items():
        scenario = load_scenario(path)
        check_plan_clear_of_scene(scenario, name)          # its contacts are touched, not crossed
        resolve(scenario, source=name).check_run_size(5)                  # make demo runs 3 trials, reproduce h4 5


def test_an_obstacle_across_the_path_between_waypoints_is_named():
    with pytest.raises(ScenarioError) as info:
        check_plan_clear_of_scene(load_scenario(COLLISION, [
            "obstacles[1]={name: post, center: [0.5, 0.0, 0.215], size: [0.05, 0.05, 0.03]}"]), "scene.yaml")
    err = info.value
    assert err.field == "plan.segments[1]" and "3.5 cm inside obstacles[1] (post)" in err.message   # its top
    assert "% of the way to [0.500, 0.175, 0.215]" in err.message      # the waypoints themselves are clear


@pytest.mark.parametrize("override, field", [
    ("obstacles[1]={name: crate, center: [0.1, 0.1, 0.1], size: [0.1, 0.1, 0.1]}", "obstacles[1]"),
    ("table={center: [0.3, 0.0, 0.1], size: [0.8, 1.2, 0.2]}", "table"),
])
def test_the_scene_cutting_into_the_robot_base_is_named(override, field):
    with pytest.raises(ScenarioError) as info:
        check_plan_clear_of_scene(load_scenario(COLLISION, [override]), "scene.yaml")
    assert info.value.field == field and "cuts into the robot's base" in info.value.message


def test_an_obstacle_beside_the_base_is_accepted():
    check_plan_clear_of_scene(load_scenario(COLLISION, [
        "obstacles[1]={name: crate, center: [0.0, -0.3, 0.1], size: [0.1, 0.1, 0.1]}"]), "scene.yaml")


# -- the run's size ------------------------------------------------------------------------


def test_a_run_of_too_many_steps_is_refused_naming_the_estimate():
    scenario = load_scenario(COLLISION, ["time_step=1e-4", "controller.control_rate_hz=1000"])
    with pytest.raises(ScenarioError) as info:
        resolve(scenario, source="scene.yaml").check_run_size(3)
    err = info.value
    assert err.field == "time_step" and f"above {MAX_RUN_STEPS}; give --force" in err.message
    assert "3 trial(s) of about 21 s" in err.message     # trial 1, re-timed around the wide regions, and 0.5 s


def test_the_cli_refuses_a_long_run_before_anything_is_written_unless_forced(capsys, tmp_path, monkeypatch):
    out = tmp_path / "run"
    assert main(["run", "multi_collision", "--trials", "30", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "give --force" in err and "30 trial(s)" in err
    assert not out.exists()
    started = []            # with --force the run starts (stopped here: 30 trials are ~1 h of simulation)
    monkeypatch.setattr(runner, "run_trials", lambda resolved, out, options: started.append(options.trials)
                        or {"trials": []})
    assert main(["run", "multi_collision", "--trials", "30", "--out", str(out), "--force"]) == 0
    assert started == [30]
