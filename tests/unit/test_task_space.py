"""The operational-space algebra (`core/task_space.py`) against its definitions."""
from __future__ import annotations

import math

import numpy as np
import pytest

from drake_avic.core.task_space import (LAMBDA_REGULARISATION, joint_torques, operational_space, pose_error,
                                       rotation_error, rpy_to_matrix, spd_inverse)


def _rotation(axis, angle: float) -> np.ndarray:
    """Rodrigues: exp(angle [a]×) for a unit axis a."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


@pytest.mark.parametrize("axis, angle", [
    ((0.0, 0.0, 1.0), 1e-12), ((1.0, 2.0, -0.5), 0.3), ((-0.2, 0.7, 0.4), 2.5),
    ((1.0, -1.0, 0.0), math.pi - 1e-8),          # a half-turn whose axis has mixed signs
    ((0.3, 0.5, -0.8), math.pi - 1e-7), ((0.0, 0.0, 1.0), math.pi)])
def test_rotation_error_is_the_rotation_still_to_go(axis, angle):
    rng = np.random.default_rng(0)
    R = _rotation(rng.normal(size=3), 0.9)
    R_desired = _rotation(axis, angle) @ R
    e = rotation_error(R_desired, R)
    assert abs(np.linalg.norm(e) - angle) < 1e-6
    np.testing.assert_allclose(_rotation(e, np.linalg.norm(e)) @ R, R_desired, atol=1e-6)


def test_pose_error_reads_drakes_roll_pitch_yaw():
    rpy = np.array([0.3, -0.4, 1.2])
    R = rpy_to_matrix(rpy)
    # Rz(yaw) Ry(pitch) Rx(roll), built from the elementary rotations
    expected = _rotation((0, 0, 1), rpy[2]) @ _rotation((0, 1, 0), rpy[1]) @ _rotation((1, 0, 0), rpy[0])
    np.testing.assert_allclose(R, expected, atol=1e-15)
    e = pose_error(np.r_[0.5, 0.1, 0.2, rpy], np.array([0.4, 0.1, 0.25]), R)
    np.testing.assert_allclose(e, [0.1, 0.0, -0.05, 0, 0, 0], atol=1e-12)


def test_null_space_torque_does_not_move_the_tool():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(7, 7))
    M = A @ A.T + 7 * np.eye(7)
    J = rng.normal(size=(6, 7))
    M_inv, Lambda = operational_space(M, J)
    A_task = J @ np.linalg.inv(M) @ J.T + LAMBDA_REGULARISATION * np.eye(6)
    np.testing.assert_allclose(Lambda @ A_task, np.eye(6), atol=1e-9)
    posture = rng.normal(size=7)
    effort = np.full(7, 1e9)
    tau_null = joint_torques(J, M_inv, Lambda, np.zeros(6), np.zeros(7), posture, effort)
    # dynamically consistent: the posture torque causes no task-space acceleration
    unprojected = np.linalg.norm(J @ M_inv @ posture)
    assert np.linalg.norm(J @ M_inv @ tau_null) < 1e-6 * unprojected
    tau = joint_torques(J, M_inv, Lambda, np.ones(6), np.zeros(7), np.zeros(7), np.full(7, 0.5))
    assert np.all(np.abs(tau) <= 0.5)


def test_spd_inverse_is_the_inverse_and_symmetric_and_falls_back_off_positive_definite():
    rng = np.random.default_rng(2)
    for n, conditioning in ((7, 7.0), (6, 1e-6)):          # a mass matrix; a Λ near a singular pose
        A = rng.normal(size=(n, n))
        S = A @ A.T + conditioning * np.eye(n)
        S_inv = spd_inverse(S)
        np.testing.assert_array_equal(S_inv, S_inv.T)
        np.testing.assert_allclose(S_inv @ S, np.eye(n), atol=1e-9 * np.linalg.cond(S))
        np.testing.assert_allclose(S_inv, np.linalg.inv(S), rtol=1e-9 * np.linalg.cond(S))
    indefinite = np.diag([2.0, -1.0, 3.0])                   # no Cholesky factor: the general inverse
    np.testing.assert_allclose(spd_inverse(indefinite), np.diag([0.5, -1.0, 1 / 3]), rtol=1e-15)
