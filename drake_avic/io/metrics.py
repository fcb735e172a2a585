"""Trial metrics of the results contract, computed from a trial's logs (numpy only).

A log is a mapping name -> array, with `t` (N,) and one (N, k) array per
logged signal (`closed_loop.add_loggers`; docs/formats.md, "Trial logs").
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

#: Window (s) of the moving average applied to the acceleration before the jerk.
JERK_SMOOTHING_S = 0.005


def motion_axis_tracking_error(log: Mapping[str, np.ndarray]) -> np.ndarray:
    """Per-sample norm of the position error on motion-controlled axes (m).

    An axis counts as motion-controlled while its force-control weight is below 0.5.
    """
    err = log["desired_pose"][:, :3] - log["tool_pose"][:, :3]
    motion = log["force_axes"] < 0.5
    return np.linalg.norm(np.where(motion, err, 0.0), axis=1)


def finite_difference(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """dx/dt by first differences, the same length as x (first value repeated)."""
    if len(t) < 2:
        return np.zeros_like(x)
    d = np.diff(x, axis=0) / np.diff(t)[:, None]
    return np.vstack([d[:1], d])


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1 or len(x) < n:
        return x
    kernel = np.ones(n) / n
    return np.column_stack([np.convolve(x[:, j], kernel, mode="same") for j in range(x.shape[1])])


def trial_metrics(log: Mapping[str, np.ndarray], plan_end_s: float) -> dict[str, float]:
    """The per-trial numbers of summary.json that come from the logs.

    Tracking error is over the plan (t <= plan_end_s), motion axes only.
    Acceleration and jerk are finite differences of the tool's linear velocity
    at the log rate; the jerk uses a JERK_SMOOTHING_S moving average of the
    acceleration so that one contact step does not dominate it.
    """
    t = log["t"]
    within = t <= plan_end_s + 1e-9
    err = motion_axis_tracking_error(log)[within]
    acc = finite_difference(t, log["tool_velocity"][:, :3])
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    smooth = moving_average(acc, max(1, int(round(JERK_SMOOTHING_S / dt))))
    jerk = finite_difference(t, smooth)
    force = np.linalg.norm(log["measured_force"], axis=1)
    return {
        "tracking_error_rms_m": float(np.sqrt(np.mean(err**2))) if err.size else 0.0,
        "tracking_error_max_m": float(np.max(err)) if err.size else 0.0,
        "stiffness_mean_N_m": float(np.mean(log["stiffness"][:, :3])) if len(t) else 0.0,
        "peak_force_N": float(np.max(force)) if len(t) else 0.0,
        "peak_acceleration_m_s2": float(np.max(np.linalg.norm(acc, axis=1))) if len(t) else 0.0,
        "peak_jerk_m_s3": float(np.max(np.linalg.norm(jerk, axis=1))) if len(t) else 0.0,
    }
