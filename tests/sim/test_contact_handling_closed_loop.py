"""Contact handling on the real station: beliefs, approach speed and discovery over trials (H4)."""
import numpy as np

from drake_avic.runner import RunOptions, run_trials
from conftest import ONE_WALL
from drake_avic.config import parse_scenario



def test_after_two_trials_the_wall_is_known_within_mm_and_the_impact_nears_the_target(tmp_path):
    summary = run_trials(parse_scenario(ONE_WALL, "<test>"), tmp_path, RunOptions(trials=2, progress=False))
    t1, t2 = summary["trials"]
    assert t1["completed"] and t2["completed"]
    (c1,), (c2,) = ([c for c in t["contacts"] if not c["recontact"]] for t in (t1, t2))
    assert c1["name"] == c2["name"] == "wall" and not c1["discovered"]
    assert all(c["name"] == "wall" for c in t1["contacts"] + t2["contacts"])   # a bounce is no new contact
    assert abs(c2["estimate_mean"][1] - 0.16) < 0.003                  # true face 0.20 − half tool 0.04
    assert max(c2["estimate_std"]) < 0.005
    assert abs(c2["impact_force_N"] - 8.0) < abs(c1["impact_force_N"] - 8.0)
    assert c2["commanded_approach_velocity_m_s"] < 0.05                 # slowed from the safe first speed
    assert t2["duration_s"] < t1["duration_s"]                           # the region shrank: less slow travel
    assert 0 < t2["time_in_transition_s"] < t1["time_in_transition_s"]


SURFACE_CHANGE = """
name: surface_change
table: {center: [0.6, 0.0, 0.1], size: [0.8, 1.2, 0.2], friction: 0.3}
surfaces:
  - {name: A, center: [0.55, -0.15], size: [0.3, 0.3], friction: 0.2}
  - {name: B, center: [0.55, 0.15], size: [0.3, 0.3], friction: 0.6}
plan:
  start: [0.55, -0.15, 0.235]
  segments:
    - {to: [0.55, -0.15, 0.215], duration: 1.0}
    - {to: [0.55, 0.15, 0.215], duration: 3.0, force: [0, 0, -10]}
expected_contacts:
  - {name: table, kind: collision, position: [0.55, -0.15, 0.22], std: [0.01, 0.01, 0.01], segment: 0}
controller: {kind: avic}
mode_detection: {enabled: true}
contact_handling: {enabled: true}
"""


def test_a_surface_change_discovered_in_trial_1_is_anticipated_in_trial_2(tmp_path):
    summary = run_trials(parse_scenario(SURFACE_CHANGE, "<test>"), tmp_path, RunOptions(trials=2, progress=False))
    t1, t2 = summary["trials"]
    assert t1["completed"] and t2["completed"]
    found = [c for c in t1["contacts"] if c["kind"] == "impactless"]
    assert len(found) == 1 and found[0]["discovered"], t1["contacts"]
    assert abs(found[0]["measured_position"][1] - 0.0) < 0.06          # the A/B boundary, leading edge
    again = [c for c in t2["contacts"] if c["kind"] == "impactless"]
    assert [c["name"] for c in again] == [found[0]["name"]] and not again[0]["discovered"]
    log = np.load(tmp_path / "trial_2" / "log.npz")
    near = np.abs(log["t"] - again[0]["t"]) < 0.05
    assert log["transition_alpha"][near].min() > 0.99                  # on the transition controller there ...
    assert np.allclose(log["stiffness"][near, :3], 2000.0)             # ... at Kmax (impact-less)
    assert max(again[0]["estimate_std"]) < max(found[0]["estimate_std"])
