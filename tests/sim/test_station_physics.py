"""The station's physics and sensor, checked against real Drake simulations."""
import numpy as np
import pytest

from conftest import simulate, window
from drake_avic.config import ScenarioError, combined_friction

FREE_SPACE = """
name: free_space
plan:
  start: [0.55, -0.2, 0.40]
  segments:
    - {to: [0.60, 0.15, 0.32], duration: 2.0}
    - {to: [0.60, 0.15, 0.32], duration: 0.5}
"""

PRESS = """
name: press
plan:
  start: [0.55, 0.0, 0.30]
  segments:
    - {to: [0.55, 0.0, 0.222], duration: 1.5}
    - {to: [0.55, 0.0, 0.222], duration: 2.5, force: [0, 0, -12]}
"""

# Two patches along y; the tool slides over both at a constant 0.1 m/s.
SLIDE = """
name: slide
surfaces:
  - {name: low, center: [0.55, -0.15], size: [0.3, 0.3], friction: 0.15}
  - {name: high, center: [0.55, 0.15], size: [0.3, 0.3], friction: 0.55}
plan:
  start: [0.55, -0.26, 0.28]
  segments:
    - {to: [0.55, -0.26, 0.218], duration: 1.5}
    - {to: [0.55, 0.26, 0.218], duration: 6.2, force: [0, 0, -10]}
"""


def test_free_space_tracking_within_a_few_mm():
    log = simulate(FREE_SPACE)
    err = np.linalg.norm(log["desired_pose"][:, :3] - log["tool_pose"][:, :3], axis=1)
    assert err.max() < 3e-3, err.max()
    # No contact in free space: the compensated sensor reads (almost) nothing
    # although the tool accelerates: weight and inertial load are taken out.
    assert np.abs(log["measured_force"]).max() < 0.05
    assert np.abs(log["measured_torque"]).max() < 0.01


def test_pressing_the_table_reaches_the_force_target():
    log = simulate(PRESS)
    steady = window(log, 3.0, 4.0)
    applied = -log["measured_force"][steady, 2]
    assert abs(applied.mean() - (-12.0)) < 1.2, applied.mean()
    assert applied.std() < 0.5


def test_sliding_friction_matches_mu_times_normal_force():
    log = simulate(SLIDE)
    y = log["tool_pose"][:, 1]
    cruise = window(log, 2.6, 6.6)               # at constant speed (ramps excluded)
    half_tool = 0.04
    for lo, hi, mu_patch in ((-0.3 + half_tool, 0.0 - half_tool, 0.15), (0.0 + half_tool, 0.3 - half_tool, 0.55)):
        on_patch = cruise & (y > lo + 0.005) & (y < hi - 0.005)
        assert on_patch.sum() > 200
        f = log["measured_force"][on_patch]
        mu_measured = np.linalg.norm(f[:, :2], axis=1).mean() / f[:, 2].mean()
        mu_expected = combined_friction(0.6, mu_patch)
        assert abs(mu_measured - mu_expected) < 0.15 * mu_expected, (mu_patch, mu_measured, mu_expected)
        # Smooth sliding: the normal force holds, no chatter.
        assert f[:, 2].min() > 7.0 and f[:, 2].std() < 1.0


def test_impact_peak_grows_with_approach_speed():
    peaks = []
    for duration in (2.0, 0.6):             # the same 8 cm descent, slow and fast
        text = f"""
name: impact
plan:
  start: [0.55, 0.0, 0.30]
  segments:
    - {{to: [0.55, 0.0, 0.18], duration: {duration}}}
    - {{to: [0.55, 0.0, 0.18], duration: 0.5}}
"""
        log = simulate(text)
        peaks.append(np.abs(log["measured_force"][:, 2]).max())
    assert peaks[1] > 1.3 * peaks[0], peaks


def test_sensor_noise_is_seeded_and_the_low_pass_filter_smooths_it():
    noisy = "sensor: {force_noise_std: 0.5, torque_noise_std: 0.05}\n" + PRESS
    a = simulate(noisy, 3.5)
    b = simulate(noisy, 3.5)
    filtered = simulate("sensor: {force_noise_std: 0.5, torque_noise_std: 0.05, cutoff_hz: 20}\n" + PRESS, 3.5)
    steady = window(a, 3.0, 3.5)
    assert np.array_equal(a["measured_force"], b["measured_force"])          # same seed, same noise
    assert 0.4 < a["measured_force"][steady, 0].std() < 0.6
    assert filtered["measured_force"][steady, 0].std() < 0.5 * a["measured_force"][steady, 0].std()
    other_seed = simulate(noisy.replace("name: press", "name: press\nseed: 7"), 3.5)
    assert not np.array_equal(a["measured_force"], other_seed["measured_force"])


def test_the_viscous_field_is_felt_by_the_sensor_as_minus_b_v():
    text = """
name: porridge_short
force_field: {kind: viscous, damping_start_N_s_m: 60.0, damping_end_N_s_m: 60.0}
plan:
  start: [0.62, 0.0, 0.35]
  segments:
    - {to: [0.62, 0.0, 0.35], duration: 4.0, circle_center: [0.52, 0.0, 0.35], circle_turns: 0.5}
"""
    with pytest.raises(ScenarioError, match="circle_center"):
        simulate(text)                                   # half a turn does not end at `to`
    log = simulate(text.replace("[0.62, 0.0, 0.35], duration", "[0.42, 0.0, 0.35], duration"))
    cruise = window(log, 1.5, 2.5)
    expected = -60.0 * log["tool_velocity"][cruise, :3]
    measured = log["measured_force"][cruise]
    assert np.linalg.norm(expected, axis=1).min() > 3.0
    assert np.abs(measured - expected).max() < 0.05 * np.abs(expected).max()


def test_springs_pull_towards_their_anchors():
    text = """
name: one_spring
force_field:
  kind: springs
  springs: [{anchor: [0.55, 0.2, 0.35], stiffness_N_m: 100.0, rest_length_m: 0.05}]
plan:
  start: [0.55, 0.0, 0.35]
  segments:
    - {to: [0.55, 0.0, 0.35], duration: 1.0}
"""
    log = simulate(text)
    f = log["measured_force"][-1]
    p = log["tool_pose"][-1, :3]
    stretch = np.linalg.norm([0.55, 0.2, 0.35] - p) - 0.05
    assert f[1] == pytest.approx(100.0 * stretch, rel=0.02)      # towards the anchor (+y)
    assert abs(f[0]) < 0.05 and abs(f[2]) < 0.05


def test_sensor_faults_reach_the_controller_through_the_station():
    """A bias and a 3-sample delay (the `faults:` section) in the closed loop: in free space the
    measured force is the bias, and the press's force rise arrives 3 ms late."""
    quiet = simulate(PRESS, 2.0)
    free = window(quiet, 0.2, 0.8)
    biased = simulate(PRESS, 0.8, ["faults.force_bias_N=[0.0, 0.0, 2.0]"])
    offset = biased["measured_force"][window(biased, 0.2, 0.8)] - quiet["measured_force"][free]
    assert np.abs(offset - [0.0, 0.0, 2.0]).max() < 0.05
    delayed = simulate(PRESS, 2.0, ["faults.delay_s=0.003"])

    def rise(log) -> int:       # the first sample 3 N above the free-space reading
        return int(np.argmax(np.abs(log["measured_force"][:, 2] - log["measured_force"][free][0, 2]) > 3.0))
    assert rise(quiet) > 0 and rise(delayed) - rise(quiet) == 3
