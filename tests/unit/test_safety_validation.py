"""`robot.safety` (core.safety.SafetyLimits) is validated with the rest of the scenario (issue 36,
item 4): every limit positive and finite, the torque limit one per joint; a bad one is a one-line
ScenarioError naming `robot.safety.<field>` and `drake-avic run` exits 2 before anything is made."""
import dataclasses

import pytest

from drake_avic.cli import main
from drake_avic.config import ScenarioError, parse_scenario
from drake_avic.core.safety import SafetyLimits
from conftest import TINY_MOVE, one_line_error

FIELDS = [f.name for f in dataclasses.fields(SafetyLimits)]


def _with_safety(section: str) -> str:
    """TINY_MOVE with a `robot.safety` section (flow style)."""
    return TINY_MOVE + f"robot:\n  safety: {{{section}}}\n"


def test_the_defaults_and_a_full_section_are_accepted():
    parse_scenario(TINY_MOVE, "<test>")
    defaults = SafetyLimits()
    full = ", ".join(f"{name}: {getattr(defaults, name)}" for name in FIELDS)
    assert parse_scenario(_with_safety(full), "<test>").robot.safety == defaults


BAD = [
    ("torque_rate_N_m_per_tick: -1", "torque_rate_N_m_per_tick", "must be > 0, got -1"),
    ("torque_rate_N_m_per_tick: 0", "torque_rate_N_m_per_tick", "must be > 0, got 0"),
    ("torque_rate_N_m_per_tick: .inf", "torque_rate_N_m_per_tick", "must be finite, got inf"),
    ("joint_limit_margin_rad: -0.035", "joint_limit_margin_rad", "must be > 0, got -0.035"),
    ("joint_limit_margin_rad: .nan", "joint_limit_margin_rad", "must be finite, got nan"),
    ("workspace_margin_m: 0", "workspace_margin_m", "must be > 0, got 0"),
    ("external_torque_limit_N_m: [48, 48]", "external_torque_limit_N_m", "expected 7 values, got 2"),
    ("external_torque_limit_N_m: []", "external_torque_limit_N_m", "expected 7 values, got 0"),
    ("external_torque_limit_N_m: [48, 48, 48, 24, 9.6, 9.6, 4.8, 4.8]", "external_torque_limit_N_m",
     "expected 7 values, got 8"),
    ("external_torque_limit_N_m: [48, 48, 48, 24, 9.6, -9.6, 4.8]", "external_torque_limit_N_m[5]",
     "must be > 0, got -9.6"),
    ("external_torque_limit_N_m: [48, 48, 48, .inf, 9.6, 9.6, 4.8]", "external_torque_limit_N_m[3]",
     "must be finite, got inf"),
    ("watchdog_s: 0", "watchdog_s", "must be > 0, got 0"),
    ("watchdog_s: -0.02", "watchdog_s", "must be > 0, got -0.02"),
    ("hold_damping_N_m_s: -5", "hold_damping_N_m_s", "must be > 0, got -5"),
    ("hold_s: 0", "hold_s", "must be > 0, got 0"),
    ("hold_s: .nan", "hold_s", "must be finite, got nan"),
]


def test_every_field_of_safety_limits_has_a_bad_case():
    assert {case[1].split("[")[0] for case in BAD} == set(FIELDS)


@pytest.mark.parametrize("section, field, message", BAD)
def test_a_bad_safety_limit_is_a_scenario_error_naming_the_field(section, field, message):
    with pytest.raises(ScenarioError) as refused:
        parse_scenario(_with_safety(section), "<test>")
    assert (refused.value.field, refused.value.message) == (f"robot.safety.{field}", message)


@pytest.mark.parametrize("section, field, message", [BAD[0], BAD[6], BAD[11]])
@pytest.mark.parametrize("robot", [[], ["--robot", "lcm", "--sim-robot", "--dry-run"]], ids=["sim", "lcm"])
def test_run_exits_2_with_one_line_and_makes_nothing(tmp_path, capsys, section, field, message, robot):
    scenario = tmp_path / "safety.yaml"
    scenario.write_text(_with_safety(section))
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out), *robot]) == 2
    assert one_line_error(capsys).endswith(f"{scenario}: robot.safety.{field}: {message}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["safety.yaml"]


def test_an_override_of_a_safety_limit_is_checked_too(tmp_path, capsys):
    scenario = tmp_path / "tiny.yaml"
    scenario.write_text(TINY_MOVE)
    assert main(["run", str(scenario), "--out", str(tmp_path / "out"),
                 "--set", "robot.safety.torque_rate_N_m_per_tick=-1"]) == 2
    assert "robot.safety.torque_rate_N_m_per_tick: must be > 0, got -1" in one_line_error(capsys)
    assert not (tmp_path / "out").exists()
