"""The operational-space algebra of the task-space controller, compiled (numba; no Drake import).

    Λ = (J M⁻¹ Jᵀ)⁻¹,   J̄ = M⁻¹ Jᵀ Λ,   τ = Jᵀ W + b + (I − Jᵀ J̄ᵀ) τ_posture

(`eq:basic_ctrl` in operational-space form; b the Coriolis and gravity terms). For a 7-joint
arm each is a handful of 7×7 products that numpy spends more time dispatching than computing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

#: Regularisation of J M⁻¹ Jᵀ before inversion (near singular postures).
LAMBDA_REGULARISATION = 1e-9


@dataclass
class NullSpaceGains:
    """The posture gains of `control_torques` and their defaults (`controller.nullspace_*`, the
    host's: every law shares them): τ_posture = k (q_nominal − q) − d q̇."""

    nullspace_stiffness: float = 20.0   # k, N·m/rad
    nullspace_damping: float = 4.0      # d, N·m·s/rad


@njit(cache=True)
def spd_inverse(A: np.ndarray) -> np.ndarray:
    """A⁻¹ of a symmetric positive-definite A as L⁻ᵀ L⁻¹, L its Cholesky factor: a third less
    time than a general inverse for these sizes, and symmetric by construction. A matrix that
    is not numerically positive definite gets the general inverse."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        pivot = A[j, j]
        for k in range(j):
            pivot -= L[j, k] * L[j, k]
        if not pivot > 0.0:
            return np.ascontiguousarray(np.linalg.inv(A))
        L[j, j] = math.sqrt(pivot)
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    L_inv = np.zeros((n, n))
    for i in range(n):
        L_inv[i, i] = 1.0 / L[i, i]
        for j in range(i):
            t = 0.0
            for k in range(j, i):
                t -= L[i, k] * L_inv[k, j]
            L_inv[i, j] = t / L[i, i]
    A_inv = np.empty((n, n))
    for i in range(n):
        for j in range(i + 1):
            t = 0.0
            for k in range(i, n):
                t += L_inv[k, i] * L_inv[k, j]
            A_inv[i, j] = A_inv[j, i] = t
    return A_inv


@njit(cache=True)
def operational_space(M: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M⁻¹, Λ) for the mass matrix M (n, n) and the task Jacobian J (6, n)."""
    M_inv = spd_inverse(M)
    A = J @ M_inv @ J.T
    for i in range(A.shape[0]):
        A[i, i] += LAMBDA_REGULARISATION
    return M_inv, spd_inverse(A)


@njit(cache=True)
def joint_torques(J: np.ndarray, M_inv: np.ndarray, Lambda: np.ndarray, wrench: np.ndarray,
                  bias: np.ndarray, tau_posture: np.ndarray, effort: np.ndarray) -> np.ndarray:
    """τ = Jᵀ W + b + Nᵀ τ_posture, Nᵀ = I − Jᵀ J̄ᵀ (dynamically consistent null space),
    saturated at ±effort."""
    J_bar = M_inv @ J.T @ Lambda
    null_part = tau_posture - J.T @ (J_bar.T @ tau_posture)
    tau = J.T @ wrench + bias + null_part
    for i in range(tau.shape[0]):
        tau[i] = min(max(tau[i], -effort[i]), effort[i])
    return tau


@njit(cache=True)
def control_torques(J: np.ndarray, M_inv: np.ndarray, Lambda: np.ndarray, desired_acceleration: np.ndarray,
                    Jdot_v: np.ndarray, law_wrench: np.ndarray, bias: np.ndarray, q_nominal: np.ndarray,
                    q: np.ndarray, v: np.ndarray, k_null: float, d_null: float,
                    effort: np.ndarray) -> np.ndarray:
    """`joint_torques` of W = Λ (ẍ_d − J̇q̇) + u (`eq:basic_ctrl`, u the law's wrench) and the
    posture torque k_null (q_nominal − q) − d_null q̇."""
    wrench = Lambda @ (desired_acceleration - Jdot_v) + law_wrench
    tau_posture = k_null * (q_nominal - q) - d_null * v
    return joint_torques(J, M_inv, Lambda, wrench, bias, tau_posture, effort)


@njit(cache=True)
def task_space_terms(M: np.ndarray, J_wv: np.ndarray, bias_wv: np.ndarray, v: np.ndarray,
                     pose_desired: np.ndarray, p: np.ndarray, R: np.ndarray,
                     desired_velocity: np.ndarray) -> tuple:
    """What a tick needs from Drake's [angular; linear] Jacobian J_wv and bias acceleration
    bias_wv of the tool frame: (J, M⁻¹, Λ, V = J q̇, J̇q̇, Δx, Δẋ), J and J̇q̇ in [linear;
    angular] rows; Δx = `pose_error`, Δẋ = V_d − V."""
    n = J_wv.shape[1]
    J = np.empty((n, 6)).T                     # Fortran order, as the BLAS products expect it
    Jdot_v = np.empty(6)
    for i in range(6):
        row = (i + 3) % 6
        Jdot_v[i] = bias_wv[row]
        for c in range(n):
            J[i, c] = J_wv[row, c]
    M_inv, Lambda = operational_space(M, J)
    V = J @ v
    return J, M_inv, Lambda, V, Jdot_v, pose_error(pose_desired, p, R), desired_velocity - V


@njit(cache=True)
def rotation_error(R_desired: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (world frame) of R_desired Rᵀ: the rotation still to go."""
    R_err = R_desired @ R.T
    cos = min(max(0.5 * (R_err[0, 0] + R_err[1, 1] + R_err[2, 2] - 1.0), -1.0), 1.0)
    angle = math.acos(cos)
    w = np.array([R_err[2, 1] - R_err[1, 2], R_err[0, 2] - R_err[2, 0], R_err[1, 0] - R_err[0, 1]])
    if angle < 1e-9:
        return 0.5 * w
    if math.pi - angle < 1e-6:
        # Near a half-turn w vanishes; the axis a follows from (R_err + R_errᵀ)/2 + I = 2 a aᵀ,
        # read off its largest column (relative signs kept) and turned to agree with w.
        k = 0
        for i in range(1, 3):
            if R_err[i, i] > R_err[k, k]:
                k = i
        axis = np.empty(3)
        for i in range(3):
            axis[i] = 0.5 * (R_err[i, k] + R_err[k, i]) + (1.0 if i == k else 0.0)
        norm = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
        if axis[0] * w[0] + axis[1] * w[1] + axis[2] * w[2] < 0.0:
            norm = -norm
        return angle / norm * axis
    return angle / (2.0 * math.sin(angle)) * w


@njit(cache=True)
def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), Drake's RollPitchYaw convention."""
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@njit(cache=True)
def pose_error(pose_desired: np.ndarray, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """[p_d − p; rotation still to go] for a desired pose [x y z roll pitch yaw]."""
    out = np.empty(6)
    out[:3] = pose_desired[:3] - p
    out[3:] = rotation_error(rpy_to_matrix(pose_desired[3:]), R)
    return out
