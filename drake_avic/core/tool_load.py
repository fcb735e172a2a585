"""The tool's own load on a wrist force–torque sensor, removed by Newton–Euler (numba; no Drake).

The sensor measures the flange's reaction on the tool at the weld. What the environment
exerts on the tool is that reaction minus what it takes to carry and accelerate the tool:

    f_env = m (a_cm − g) − f_weld
    τ_env,cm = I_W α + ω × (I_W ω) − (τ_weld + (p_S − p_cm) × f_weld),   τ_env,S = τ_env,cm + (p_cm − p_S) × f_env
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def environment_wrench(R_WB: np.ndarray, p_WB: np.ndarray, R_BS: np.ndarray, p_BS: np.ndarray,
                       p_BoBcm: np.ndarray, I_Bcm: np.ndarray, mass: float, gravity: np.ndarray,
                       f_weld_S: np.ndarray, tau_weld_S: np.ndarray, w: np.ndarray, alpha: np.ndarray,
                       a_Bo: np.ndarray) -> np.ndarray:
    """[force, torque about the sensor origin S] the environment exerts on the tool body B, world
    frame, from B's pose, angular velocity w, angular acceleration alpha and origin acceleration
    a_Bo, and the weld's reaction on B expressed in S (f_weld_S, tau_weld_S)."""
    R_WS = R_WB @ R_BS
    p_S = p_WB + R_WB @ p_BS
    p_cm = p_WB + R_WB @ p_BoBcm
    f_weld = R_WS @ f_weld_S                                   # on the tool, from the flange
    tau_weld = R_WS @ tau_weld_S
    r = p_cm - p_WB                                            # a_cm from the origin's acceleration
    a_cm = a_Bo + _cross(alpha, r) + _cross(w, _cross(w, r))
    I_W = R_WB @ I_Bcm @ R_WB.T
    f_ext = mass * (a_cm - gravity) - f_weld
    tau_ext_cm = I_W @ alpha + _cross(w, I_W @ w) - (tau_weld + _cross(p_S - p_cm, f_weld))
    out = np.empty(6)
    out[:3] = f_ext
    out[3:] = tau_ext_cm + _cross(p_cm - p_S, f_ext)
    return out


@njit(cache=True)
def environment_wrench_of(X_WB: np.ndarray, R_BS: np.ndarray, p_BS: np.ndarray, p_BoBcm: np.ndarray,
                          I_Bcm: np.ndarray, mass: float, gravity: np.ndarray, F_weld_S: np.ndarray,
                          V_WB: np.ndarray, A_WB: np.ndarray) -> np.ndarray:
    """`environment_wrench` from B's pose as a 3×4 matrix [R | p] and the weld's reaction, B's
    spatial velocity and acceleration as Drake's [rotational; translational] 6-vectors."""
    return environment_wrench(np.ascontiguousarray(X_WB[:, :3]), np.ascontiguousarray(X_WB[:, 3]), R_BS, p_BS,
                              p_BoBcm, I_Bcm, mass, gravity, F_weld_S[3:], F_weld_S[:3], V_WB[:3], A_WB[:3],
                              A_WB[3:])
