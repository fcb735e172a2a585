"""Scenario loading, overrides and validation (no simulation)."""

import copy
import pickle

import pytest
from pydrake.common.yaml import yaml_dump

from drake_avic.config import (
    CONTROLLER_KINDS,
    Scenario,
    ScenarioError,
    apply_override,
    combined_friction,
    load_scenario,
    parse_scenario,
    validate,
)

SOURCE = "scene.yaml"

MINIMAL = """\
name: test_scene
plan:
  start: [0.6, -0.3, 0.35]
  segments:
    - {to: [0.6, -0.3, 0.22], duration: 2.0}
    - {to: [0.6, 0.0, 0.22], duration: 3.0, force: [0, 0, -10]}
    - {to: [0.6, 0.3, 0.22], duration: 3.0}
surfaces:
  - {name: S1, center: [0.55, -0.25], size: [0.3, 0.3], friction: 0.15}
  - {name: S2, center: [0.55, 0.25], size: [0.3, 0.3], friction: 0.6}
"""

BASE = {
    "name": "test_scene",
    "plan": {
        "start": [0.6, -0.3, 0.35],
        "segments": [
            {"to": [0.6, -0.3, 0.22], "duration": 2.0},
            {"to": [0.6, 0.0, 0.22], "duration": 3.0, "force": [0, 0, -10]},
            {"to": [0.6, 0.3, 0.22], "duration": 3.0},
        ],
    },
    "surfaces": [
        {"name": "S1", "center": [0.55, -0.25], "size": [0.3, 0.3], "friction": 0.15},
        {"name": "S2", "center": [0.55, 0.25], "size": [0.3, 0.3], "friction": 0.6},
    ],
}


def base():
    return copy.deepcopy(BASE)


def dump(raw):
    return yaml_dump(raw)


def expect_error(text, field, source=SOURCE, overrides=()):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source=SOURCE, overrides=overrides)
    err = info.value
    line = str(err)
    assert "\n" not in line
    assert err.field == field, line
    assert err.source == source, line
    assert line == f"{source}: {field}: {err.message}"
    return err


# -- valid input -------------------------------------------------------------


def test_minimal_scenario_loads_with_defaults():
    s = parse_scenario(MINIMAL, source=SOURCE)
    assert isinstance(s, Scenario)
    assert s.name == "test_scene"
    assert s.seed == 0 and s.time_step == 0.001 and s.trials == 1
    assert s.robot.initial_positions is None
    assert s.tool.size == [0.08, 0.08, 0.04] and s.tool.mass == 0.4
    assert s.tool.hydroelastic_modulus == 1.0e5 and s.tool.relaxation_time == 0.0005
    assert s.table.center == [0.6, 0.0, 0.1] and s.table.size == [0.8, 1.2, 0.2]
    assert s.sensor.cutoff_hz == 0.0
    assert s.force_field is None
    assert s.obstacles == [] and s.expected_contacts == []
    assert s.controller.kind == "impedance"
    assert s.controller.law.gains == "max"
    assert s.controller.stiffness_free == [300, 300, 300, 30, 30, 30]
    assert s.controller.stiffness_max == [2000, 2000, 2000, 150, 150, 150]
    assert [seg.duration for seg in s.plan.segments] == [2.0, 3.0, 3.0]
    assert s.plan.segments[0].force == [0.0, 0.0, 0.0]
    assert s.plan.segments[1].force == [0.0, 0.0, -10.0]
    assert s.surfaces[1].name == "S2" and s.surfaces[1].friction == 0.6
    assert s.nominal_duration_s == pytest.approx(8.0)
    assert "impedance" in CONTROLLER_KINDS


def test_full_scenario_loads():
    text = MINIMAL + """\
seed: 3
time_step: 5e-4
trials: 2
robot: {initial_positions: [0, 0.6, 0, -1.5, 0, 1.0, 0]}
tool: {size: [0.08, 0.08, 0.04], mass: 0.4, friction: 0.6, hydroelastic_modulus: 5.0e6}
sensor: {force_noise_std: 0.1, torque_noise_std: 0.01, cutoff_hz: 50}
table: {center: [0.6, 0.0, 0.1], size: [0.8, 1.2, 0.2], friction: 0.3}
obstacles:
  - {name: wall, center: [0.6, 0.42, 0.25], size: [0.6, 0.04, 0.1]}
force_field: {kind: springs, springs: [{anchor: [0.6, 0, 0.3], stiffness_N_m: 50}]}
expected_contacts:
  - {name: table, kind: collision, position: [0.62, -0.3, 0.23], std: [0.1, 0.1, 0.1]}
controller: {kind: impedance, impedance_gains: free, control_rate_hz: 500}
"""
    s = parse_scenario(text, source=SOURCE)
    assert s.seed == 3 and s.trials == 2
    assert s.time_step == pytest.approx(5e-4)  # "5e-4" is a YAML 1.1 string
    assert s.tool.hydroelastic_modulus == 5.0e6
    assert len(s.robot.initial_positions) == 7
    assert s.obstacles[0].friction == 0.3
    assert s.force_field.kind == "springs"
    assert s.force_field.springs[0].rest_length_m == 0.0
    assert s.expected_contacts[0].kind == "collision"
    assert s.controller.law.gains == "free"


def test_touching_surfaces_and_friction_two_are_accepted():
    raw = base()
    raw["surfaces"][1]["center"] = [0.55, 0.05]  # shares the edge y = -0.1
    raw["surfaces"][1]["friction"] = 2.0
    s = parse_scenario(dump(raw), source=SOURCE)
    assert s.surfaces[1].friction == 2.0


def test_empty_section_means_defaults():
    s = parse_scenario(MINIMAL + "robot:\nobstacles:\n", source=SOURCE)
    assert s.robot.initial_positions is None and s.obstacles == []


# -- schema errors -----------------------------------------------------------


def test_unknown_top_level_key():
    err = expect_error(MINIMAL + "frition: 0.3\n", "frition")
    assert "unknown field 'frition'" in err.message
    assert "known:" in err.message


def test_unknown_nested_key():
    raw = base()
    raw["plan"]["segments"][1] = {"to": [0.6, 0.0, 0.22], "durattion": 3.0}
    err = expect_error(dump(raw), "plan.segments[1].durattion")
    assert "unknown field 'durattion'" in err.message


def test_wrong_type():
    raw = base()
    raw["surfaces"][0]["friction"] = "abc"
    err = expect_error(dump(raw), "surfaces[0].friction")
    assert err.message == "expected a number, got 'abc'"


def test_bool_is_not_a_number():
    raw = base()
    raw["tool"] = {"mass": True}
    expect_error(dump(raw), "tool.mass")


def test_list_where_a_number_is_expected():
    raw = base()
    raw["time_step"] = [0.001]
    expect_error(dump(raw), "time_step")


def test_missing_plan():
    raw = base()
    del raw["plan"]
    err = expect_error(dump(raw), "plan")
    assert err.message == "missing required field"


def test_missing_segment_duration():
    raw = base()
    del raw["plan"]["segments"][2]["duration"]
    err = expect_error(dump(raw), "plan.segments[2].duration")
    assert err.message == "missing required field"


@pytest.mark.parametrize("text", ["", "# only a comment\n", "- 1\n- 2\n"])
def test_empty_or_non_mapping_file(text):
    expect_error(text, "<root>")


def test_yaml_syntax_error():
    expect_error("name: [oops\n", "<yaml>")


# -- semantic errors ---------------------------------------------------------


def test_non_positive_duration():
    raw = base()
    raw["plan"]["segments"][2]["duration"] = 0.0
    err = expect_error(dump(raw), "plan.segments[2].duration")
    assert "> 0" in err.message


def test_negative_size():
    raw = base()
    raw["tool"] = {"size": [0.08, -0.08, 0.04]}
    expect_error(dump(raw), "tool.size[1]")


@pytest.mark.parametrize("friction", [0.0, 2.5, -0.1])
def test_friction_out_of_range(friction):
    raw = base()
    raw["surfaces"][1]["friction"] = friction
    err = expect_error(dump(raw), "surfaces[1].friction")
    assert "(0, 2]" in err.message


def test_overlapping_surfaces():
    raw = base()
    raw["surfaces"].append(
        {"name": "S3", "center": [0.6, -0.2], "size": [0.1, 0.1], "friction": 0.3}
    )
    err = expect_error(dump(raw), "surfaces[2]")
    assert err.message == "overlaps surfaces[0] (S1)"


def test_surface_leaving_the_table():
    raw = base()
    raw["surfaces"][1]["center"] = [0.55, 0.5]  # y up to 0.65 > 0.6
    err = expect_error(dump(raw), "surfaces[1].size")
    assert "leaves the table top" in err.message
    raw["surfaces"][1]["center"] = [1.5, 0.25]
    expect_error(dump(raw), "surfaces[1].center")


def test_duplicate_surface_names():
    raw = base()
    raw["surfaces"][1]["name"] = "S1"
    expect_error(dump(raw), "surfaces[1].name")


@pytest.mark.parametrize(
    "section, key, value, field",
    [
        ("plan", "start", [0.6, 0.0], "plan.start"),
        ("tool", "size", [0.1, 0.1], "tool.size"),
        ("controller", "stiffness_max", [2000, 2000, 2000], "controller.stiffness_max"),
        ("robot", "initial_positions", [0, 0, 0], "robot.initial_positions"),
    ],
)
def test_wrong_vector_length(section, key, value, field):
    raw = base()
    raw.setdefault(section, {})[key] = value
    err = expect_error(dump(raw), field)
    assert "expected" in err.message and "values" in err.message


def test_surface_center_length():
    raw = base()
    raw["surfaces"][0]["center"] = [0.55, -0.25, 0.2]
    expect_error(dump(raw), "surfaces[0].center")


def test_bad_controller_kind():
    raw = base()
    raw["controller"] = {"kind": "nonsense"}
    err = expect_error(dump(raw), "controller.kind")
    assert "nonsense" in err.message


def test_stiffness_free_above_max():
    raw = base()
    raw["controller"] = {"stiffness_free": [3000, 300, 300, 30, 30, 30]}
    expect_error(dump(raw), "controller.stiffness_free[0]")


def test_control_rate_not_a_multiple_of_time_step():
    raw = base()
    raw["controller"] = {"control_rate_hz": 300.0}
    expect_error(dump(raw), "controller.control_rate_hz")


@pytest.mark.parametrize("value", [0.0, 0.02, float("nan")])
def test_bad_time_step(value):
    raw = base()
    raw["time_step"] = value
    expect_error(dump(raw), "time_step")


def test_bad_expected_contact_kind():
    raw = base()
    raw["expected_contacts"] = [
        {"name": "t", "kind": "bump", "position": [0, 0, 0], "std": [0.1, 0.1, 0.1]}
    ]
    expect_error(dump(raw), "expected_contacts[0].kind")


def test_validate_directly():
    s = parse_scenario(MINIMAL)
    s.trials = 0
    with pytest.raises(ScenarioError, match=r"^here: trials: "):
        validate(s, "here")


# -- overrides ---------------------------------------------------------------


def test_override_changes_value():
    s = parse_scenario(MINIMAL, source=SOURCE, overrides=["surfaces[1].friction=0.3"])
    assert s.surfaces[1].friction == 0.3


def test_override_list_value():
    s = parse_scenario(MINIMAL, source=SOURCE, overrides=["tool.size=[0.1,0.1,0.05]"])
    assert s.tool.size == [0.1, 0.1, 0.05]


def test_override_creates_missing_sections():
    s = parse_scenario(
        MINIMAL,
        source=SOURCE,
        overrides=["controller.kind=impedance", "controller.control_rate_hz=500", "tool.size[2]=0.05"],
    )
    assert s.controller.kind == "impedance"
    assert s.controller.control_rate_hz == 500.0
    assert s.tool.size == [0.08, 0.08, 0.05]


def test_apply_override_on_raw_dict():
    raw = base()
    apply_override(raw, "plan.segments[0].duration=4")
    apply_override(raw, "force_field={kind: viscous, damping_start_N_s_m: 5}")
    assert raw["plan"]["segments"][0]["duration"] == 4
    assert raw["force_field"]["kind"] == "viscous"


@pytest.mark.parametrize(
    "assignment, field",
    [
        ("surfaces[1].frictoin=0.3", "surfaces[1].frictoin"),
        ("nonsense=1", "nonsense"),
        ("controller.gain=1", "controller.gain"),
        ("surfaces[5].friction=0.3", "surfaces[5].friction"),
        ("plan.segments[3].duration=1", "plan.segments[3].duration"),
    ],
)
def test_bad_override_path(assignment, field):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(MINIMAL, source=SOURCE, overrides=[assignment])
    assert info.value.source == "--set"
    assert info.value.field == field
    assert str(info.value).startswith(f"--set: {field}: ")


def test_out_of_range_index_message():
    with pytest.raises(ScenarioError, match="out of range"):
        apply_override(base(), "surfaces[2].friction=0.3")


def test_override_without_equals():
    with pytest.raises(ScenarioError) as info:
        apply_override(base(), "tool.mass")
    assert info.value.source == "--set"


def test_override_making_scenario_invalid():
    with pytest.raises(ScenarioError) as info:
        parse_scenario(MINIMAL, source=SOURCE, overrides=["plan.segments[0].duration=-1"])
    assert info.value.field == "plan.segments[0].duration"
    assert "\n" not in str(info.value)


# -- files and helpers -------------------------------------------------------


def test_load_scenario_from_file(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(MINIMAL)
    s = load_scenario(path, overrides=["trials=3"])
    assert s.trials == 3


def test_load_scenario_error_names_the_file(tmp_path):
    path = tmp_path / "broken_scene.yaml"
    raw = base()
    raw["plan"]["segments"][2]["duration"] = -2.0
    path.write_text(dump(raw))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    line = str(info.value)
    assert "broken_scene.yaml" in line and "plan.segments[2].duration" in line
    assert "\n" not in line


def test_load_missing_file(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "absent.yaml")
    assert info.value.field == "<file>"
    assert "absent.yaml" in str(info.value)


def test_scenario_error_is_value_error_and_pickles():
    err = ScenarioError("a.yaml", "tool.mass", "must be > 0")
    assert isinstance(err, ValueError)
    assert str(err) == "a.yaml: tool.mass: must be > 0"
    again = pickle.loads(pickle.dumps(err))
    assert (again.source, again.field, again.message) == (err.source, err.field, err.message)


def test_combined_friction():
    assert combined_friction(0.6, 0.15) == pytest.approx(0.24)
    assert combined_friction(0.3, 0.3) == pytest.approx(0.3)


def test_expected_contact_segment_must_index_the_plan():
    raw = base()
    raw["expected_contacts"] = [
        {"name": "t", "kind": "collision", "position": [0, 0, 0], "std": [0.1, 0.1, 0.1], "segment": 7}
    ]
    err = expect_error(dump(raw), "expected_contacts[0].segment")
    assert "7" in err.message


@pytest.mark.parametrize("key, value", [("blend_time_s", 0.0), ("collision_velocity_loss", 1.0),
                                        ("desired_impact_force_N", -8.0),
                                        ("min_approach_speed_m_s", 0.5),
                                        ("collision_force_threshold_N", 0.4)])   # below the 0.5 N onset
def test_impossible_contact_handling_parameters_are_named(key, value):
    raw = base()
    raw["contact_handling"] = {"enabled": True, key: value}
    expect_error(dump(raw), f"contact_handling.{key}")


@pytest.mark.parametrize("key, value", [("desired_impact_force_N", 0.0), ("force_damping_N_s_m", -1.0)])
def test_impossible_controller_parameters_are_named(key, value):
    raw = base()
    raw["controller"] = {key: value}
    expect_error(dump(raw), f"controller.{key}")


def test_the_impact_force_target_is_the_controllers_unless_contact_handling_gives_one():
    raw = base()
    raw["controller"] = {"desired_impact_force_N": 6.0}
    raw["contact_handling"] = {"enabled": True}
    assert parse_scenario(dump(raw)).desired_impact_force_N == 6.0        # design.md's field
    raw["contact_handling"]["desired_impact_force_N"] = 9.0
    assert parse_scenario(dump(raw)).desired_impact_force_N == 9.0


# -- duplicate keys and messages after --set -----------------------------------------


def test_duplicate_top_level_key_is_named_with_its_line():
    n = MINIMAL.count("\n")
    err = expect_error(MINIMAL + "seed: 0\nseed: 5\n", "seed")
    assert err.message == f"duplicate key 'seed' at line {n + 2} (first given at line {n + 1})"


def test_duplicate_key_in_a_flow_mapping():
    err = expect_error(MINIMAL + "tool: {mass: 0.4, mass: -1}\n", "tool.mass")
    assert err.message.startswith(f"duplicate key 'mass' at line {MINIMAL.count(chr(10)) + 1}")


def test_duplicate_key_inside_a_list_item():
    text = MINIMAL.replace("duration: 2.0}", "duration: 2.0, duration: 1}")
    expect_error(text, "plan.segments[0].duration")


def test_duplicate_key_in_an_override_value():
    with pytest.raises(ScenarioError) as info:
        parse_scenario(MINIMAL, source=SOURCE, overrides=["tool={mass: -1, mass: 0.4}"])
    assert (info.value.source, info.value.field) == ("--set", "tool.mass")


def test_error_caused_by_an_override_elsewhere_mentions_the_override():
    err = expect_error(MINIMAL, "force_field.springs", overrides=["force_field.kind=springs"])
    assert err.message.endswith("(after --set force_field.kind=springs)")


def test_error_without_overrides_does_not_mention_set():
    raw = base()
    raw["force_field"] = {"kind": "springs"}
    assert "--set" not in expect_error(dump(raw), "force_field.springs").message


@pytest.mark.parametrize("key, value", [("forgetting_rows", 0.5), ("forgetting_rows", -10.0), ("split_every", -1),
                                        ("split_threshold", 0.0), ("novelty_p", 1.0)])
def test_bad_igmm_parameter(key, value):
    raw = base()
    raw["controller"] = {"igmm": {key: value}}
    expect_error(dump(raw), f"controller.igmm.{key}")
