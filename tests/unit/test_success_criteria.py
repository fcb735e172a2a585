"""A trial's success (issue 15, '"ok" is not success'): the force-tracking metric, the task-level
criteria, the results contract's checker, the trial line and the exit code (no simulation)."""
import math

import numpy as np
import pytest

from drake_avic.cli import _exit_code
from drake_avic.config import ScenarioError, SuccessCriteria, parse_scenario
from drake_avic.core.learning.contact_learning import contact_record
from drake_avic.io import metrics, results
from drake_avic.closed_loop import judge
from drake_avic.runner import trial_line

SCENE = """\
name: press
plan:
  start: [0.6, -0.3, 0.25]
  segments:
    - {to: [0.6, -0.3, 0.22], duration: 1.0}
    - {to: [0.6, 0.0, 0.22], duration: 3.0, force: [0, 0, -10]}
expected_contacts:
  - {name: table, kind: collision, position: [0.6, -0.3, 0.22], std: [0.01, 0.01, 0.01]}
"""


def _log(weight_z: np.ndarray, applied_z: np.ndarray) -> dict:
    """A log pressing 10 N down: the z force weight and the applied force given per sample."""
    n = len(weight_z)
    zeros = np.zeros((n, 3))
    force_axes = zeros.copy()
    force_axes[:, 2] = weight_z
    target = zeros.copy()
    target[:, 2] = -10.0
    measured = zeros.copy()
    measured[:, 2] = -applied_z          # the sensor reads the force on the tool
    return {"t": np.arange(n) * 1e-3, "desired_pose": np.zeros((n, 6)), "tool_pose": np.zeros((n, 6)),
            "force_axes": force_axes, "force_target": target, "measured_force": measured,
            "tool_velocity": np.zeros((n, 6)), "stiffness": np.full((n, 6), 300.0)}


def test_the_force_error_counts_only_fully_force_controlled_samples():
    weight = np.r_[np.linspace(0, 0.99, 100), np.ones(800), np.linspace(0.99, 0, 100)]   # blend in, press, out
    applied = np.r_[np.zeros(100), np.full(800, -9.0), np.zeros(100)]             # 9 N, lifted off in the blends
    numbers = metrics.trial_metrics(_log(weight, applied), plan_end_s=1.0)
    assert numbers["force_error_rms_N"] == pytest.approx(1.0)                     # not the blends' 10 N
    assert numbers["force_error_max_N"] == pytest.approx(1.0)


def test_without_force_control_the_force_error_is_null():
    numbers = metrics.trial_metrics(_log(np.zeros(50), np.zeros(50)), plan_end_s=1.0)
    assert numbers["force_error_rms_N"] is None and numbers["force_error_max_N"] is None


def _entry(**fields) -> dict:
    entry = {**results.empty_trial(1), "completed": True, "tracking_error_rms_m": 0.002, "force_error_rms_N": 0.5,
             "contacts": [contact_record("table", "collision", detected=True)]}
    entry.update(fields)
    return entry


def test_each_criterion_that_fails_is_named_with_its_numbers():
    criteria = SuccessCriteria()
    assert metrics.failed_criteria(_entry(), criteria, ["table"]) == []
    failed = metrics.failed_criteria(
        _entry(tracking_error_rms_m=0.0123, force_error_rms_N=3.1, contacts=[contact_record("table", "collision")]),
        criteria, ["table"])
    assert failed == ["tracking_error_rms_m: 12.30 mm > 10 mm", "force_error_rms_N: 3.10 N > 2 N",
                      "expected_contacts: table not felt"]
    assert metrics.failed_criteria(_entry(completed=False, failure="diverged at t = 1 s"), criteria) == [
        "completed: diverged at t = 1 s"]


def test_a_criterion_set_to_null_is_off_and_a_missed_unexpected_contact_fails_nothing():
    off = SuccessCriteria(max_tracking_error_rms_m=None, max_force_error_rms_N=None, expected_contacts_felt=False)
    assert metrics.failed_criteria(_entry(tracking_error_rms_m=1.0, force_error_rms_N=50.0,
                                          contacts=[]), off, ["table"]) == []
    entry = _entry(contacts=[contact_record("table", "collision", detected=True),
                             contact_record("discovered_1", "impactless")])     # found earlier, not felt now
    assert metrics.failed_criteria(entry, SuccessCriteria(), ["table"]) == []


def test_the_scenario_sets_the_criteria_and_judge_applies_them():
    scenario = parse_scenario(SCENE, "scene.yaml", ["success.max_tracking_error_rms_m=0.001"])
    assert scenario.success.max_force_error_rms_N == 2.0 and scenario.success.expected_contacts_felt
    entry = _entry(contacts=[])
    judge(entry, scenario, contacts_learned=True)
    assert not entry["succeeded"]
    assert entry["failed_criteria"] == ["tracking_error_rms_m: 2.00 mm > 1 mm", "expected_contacts: table not felt"]
    judge(entry, scenario, contacts_learned=False)             # no contact handling: contacts are not judged
    assert entry["failed_criteria"] == ["tracking_error_rms_m: 2.00 mm > 1 mm"]
    off = parse_scenario(SCENE, "scene.yaml", ["success={max_tracking_error_rms_m: null}"])
    assert off.success.max_tracking_error_rms_m is None
    with pytest.raises(ScenarioError, match="success.max_force_error_rms_N: must be > 0"):
        parse_scenario(SCENE, "scene.yaml", ["success.max_force_error_rms_N=-1"])


def test_the_trial_line_says_which_criterion_failed_and_what_was_not_felt():
    entry = _entry(contacts=[contact_record("wall", "collision")])
    judge(entry, parse_scenario(SCENE.replace("name: table", "name: wall"), "scene.yaml"))
    line = trial_line(entry)
    assert line.startswith("trial 1: completed, NOT SUCCEEDED: expected_contacts: wall not felt; "
                           "tracking rms 2.00 mm, force error rms 0.50 N")
    assert line.endswith("impacts: none; not felt: wall")


@pytest.mark.parametrize("trials, code", [
    ([{"completed": True, "succeeded": True}], 0),
    ([{"completed": True, "succeeded": True}, {"completed": False, "succeeded": False}], 1),
    ([{"completed": True, "succeeded": False, "failed_criteria": ["force_error_rms_N: 3 N > 2 N"]}], 3),
    ([{"completed": True}], 0),                     # a summary from before `succeeded`: its `completed`
])
def test_the_exit_code_tells_completed_from_succeeded(trials, code):
    assert _exit_code([{"trial": k + 1, **t} for k, t in enumerate(trials)]) == code


def test_the_contract_checker_finds_missing_fields_wrong_types_and_non_finite_numbers():
    head = {"scenario": "s", "controller": "avic", "package_version": "0", "drake_version": "0",
            "nominal_duration_s": 6.0}
    good = contact_record("wall", "collision", estimate_mean=[0.5, 0.16, 0.22], estimate_std=[1e-3] * 3)
    assert results.contract_problems({**head, "trials": [{**results.empty_trial(1), "contacts": [good]}]}) == []
    trial = {**results.empty_trial(1), "peak_force_N": math.inf, "succeeded": 1, "failed_criteria": [3],
             "contacts": [{**good, "kind": "bump", "impact_force_N": "8"}]}
    del trial["force_error_rms_N"]
    problems = results.contract_problems({**head, "trials": [trial]})
    assert problems == ["trials[0].force_error_rms_N: missing", "trials[0].succeeded: 1 is not bool",
                        "trials[0].peak_force_N: inf is not int or float",
                        "trials[0].contacts[0].impact_force_N: '8' is not int or float or null",
                        "trials[0].contacts[0].kind: 'bump' is not one of ('collision', 'impactless')",
                        "trials[0].failed_criteria[0]: 3 is not a string"]
