"""The real arm's guards and torque-rate limit (core.safety), numpy only."""
import numpy as np

from drake_avic.core.safety import (
    EXTERNAL_TORQUE, JOINT_LIMIT, WORKSPACE, SafetyLimits, guard, rate_limited, workspace_box)

LOWER, UPPER = -np.ones(7), np.ones(7)
BOX = (np.array([0.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]))
LIMIT = np.array(SafetyLimits().external_torque_limit_N_m)


def _guard(q=np.zeros(7), p=np.array([0.5, 0.0, 0.5]), tau_ext=np.zeros(7)):
    return guard(q, LOWER, UPPER, 0.035, p, *BOX, tau_ext, LIMIT)


def test_rate_limit_moves_each_joint_at_most_one_step():
    out = rate_limited(np.zeros(3), np.array([5.0, -0.4, -2.0]), 1.0)
    np.testing.assert_array_equal(out, [1.0, -0.4, -1.0])


def test_guards_hold_inside_and_name_the_first_that_fails():
    assert _guard() == 0
    q = np.zeros(7)
    q[3] = 1.0 - 0.03                    # closer than the margin to the upper limit
    assert _guard(q=q) == JOINT_LIMIT
    assert _guard(p=np.array([0.5, 0.0, -0.01])) == WORKSPACE
    tau = np.zeros(7)
    tau[6] = -5.0                        # joint 7's limit is 4.8 N·m
    assert _guard(tau_ext=tau) == EXTERNAL_TORQUE
    assert _guard(q=q, tau_ext=tau) == JOINT_LIMIT


def test_external_torque_limits_sit_below_the_drivers_freeze():
    driver = 60.0 * np.array([1, 1, 1, 0.5, 0.2, 0.2, 0.1])   # drake-iiwa-driver's defaults
    assert np.all(LIMIT < driver)


def test_workspace_is_the_points_box_grown_by_the_margin():
    lo, hi = workspace_box(np.array([[0.5, -0.3, 0.2], [0.6, 0.3, 0.35]]), 0.1)
    np.testing.assert_allclose(lo, [0.4, -0.4, 0.1])
    np.testing.assert_allclose(hi, [0.7, 0.4, 0.45])
