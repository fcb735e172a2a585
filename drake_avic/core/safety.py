"""Safety on the real arm's path (numpy only): the limits, the guards and the torque-rate limit.

`TorqueSafety` (systems/torque_safety.py) hosts these between the controller stack and the
iiwa's command; docs/hardware.md says how to set the limits. The defaults sit inside the
limits of drake-iiwa-driver's own safety freeze (joints 1° from their limits, external
torque 60 N·m × [1, 1, 1, 0.5, 0.2, 0.2, 0.1]), so our guards trip first and end the run
with a reason instead of the cabinet freezing the arm.
"""
from dataclasses import dataclass, field

import numpy as np

#: Why the safety layer stopped the controller (the `stop_reason` output's codes, 0: running).
STOP_REASONS: tuple[str, ...] = (
    "",
    "watchdog: no fresh iiwa status",
    "joint limit",
    "workspace",
    "external torque limit",
)
WATCHDOG, JOINT_LIMIT, WORKSPACE, EXTERNAL_TORQUE = 1, 2, 3, 4


@dataclass
class SafetyLimits:
    """The limits `TorqueSafety` enforces (scenario field `robot.safety`; no `from __future__ import
    annotations` here: yaml_load_typed reads these annotations as types)."""

    # Largest change of a joint's commanded torque per control tick (Franka's reference: 1 N·m per 1 ms).
    torque_rate_N_m_per_tick: float = 1.0
    # A joint closer than this to its position limit stops the run (the driver freezes at 1°).
    joint_limit_margin_rad: float = 0.035
    # The tool frame leaving the plan's bounding box grown by this much stops the run.
    workspace_margin_m: float = 0.15
    # |external joint torque| above this stops the run: 80 % of the driver's freeze thresholds.
    external_torque_limit_N_m: list[float] = field(
        default_factory=lambda: [48.0, 48.0, 48.0, 24.0, 9.6, 9.6, 4.8])
    # No new status (its timestamp unchanged) for this long: damped hold, then the run ends.
    watchdog_s: float = 0.02
    # The damped hold: tau = -damping * v (the driver adds gravity compensation).
    hold_damping_N_m_s: float = 5.0
    # How long the damped hold is commanded after a stop before the run ends.
    hold_s: float = 0.2


def rate_limited(previous: np.ndarray, desired: np.ndarray, max_step: float) -> np.ndarray:
    """`desired`, moved at most `max_step` per joint from `previous`."""
    return previous + np.clip(desired - previous, -max_step, max_step)


def guard(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, margin: float, p_tool: np.ndarray,
          box_lower: np.ndarray, box_upper: np.ndarray, tau_external: np.ndarray,
          tau_external_limit: np.ndarray) -> int:
    """The first guard that does not hold (a STOP_REASONS index), or 0."""
    if np.any(q < lower + margin) or np.any(q > upper - margin):
        return JOINT_LIMIT
    if np.any(p_tool < box_lower) or np.any(p_tool > box_upper):
        return WORKSPACE
    if np.any(np.abs(tau_external) > tau_external_limit):
        return EXTERNAL_TORQUE
    return 0


def workspace_box(points: np.ndarray, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned bounding box of `points` (N, 3) grown by `margin_m`."""
    points = np.asarray(points, dtype=float)
    return points.min(axis=0) - margin_m, points.max(axis=0) + margin_m
