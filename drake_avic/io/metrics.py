"""Trial metrics of the results contract, computed from a trial's logs (numpy only).

A log is a mapping name -> array, with `t` (N,) and one (N, k) array per
logged signal (`closed_loop.add_loggers`; docs/formats.md, "Trial logs").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import numpy as np

#: Window (s) of the moving average applied to the acceleration before the jerk.
JERK_SMOOTHING_S = 0.005
#: An axis counts as force-controlled once the plan's blend into force control is complete (its
#: weight is 1): in a blend the force is shared with motion control, and where a segment leaves
#: force control the target is held while the tool lifts off (the error there is the blend's).
FULL_FORCE_WEIGHT = 1.0 - 1e-9
#: A joint's torque ratio at least this is at its effort limit: the controller saturated its command.
SATURATED_RATIO = 1.0 - 1e-9


@dataclass
class SuccessCriteria:
    """A trial's task-level criteria: the scenario's `success` section (docs/formats.md); the summary
    reports `succeeded` and `failed_criteria`. A threshold of null turns its criterion off."""

    # The built-in plans end their approaches 1–1.5 cm past a contact on purpose (the tool meets it
    # moving): a trial off its plan by a centimetre on average has not followed it.
    max_tracking_error_rms_m: Optional[float] = 0.01
    # A fifth of the 10 N the built-in plans press with.
    max_force_error_rms_N: Optional[float] = 2.0
    # With contact handling: every expected contact felt (`detected`) in the trial.
    expected_contacts_felt: bool = True


def motion_axis_tracking_error(log: Mapping[str, np.ndarray]) -> np.ndarray:
    """Per-sample norm of the position error on motion-controlled axes (m).

    An axis counts as motion-controlled while its force-control weight is below 0.5.
    """
    err = log["desired_pose"][:, :3] - log["tool_pose"][:, :3]
    motion = log["force_axes"] < 0.5
    return np.linalg.norm(np.where(motion, err, 0.0), axis=1)


def force_axis_tracking_error(log: Mapping[str, np.ndarray],
                              force: str = "measured_force") -> tuple[np.ndarray, np.ndarray]:
    """Per-sample norm of the force error F_target − F_applied (N) on the fully force-controlled
    axes (FULL_FORCE_WEIGHT), and which samples have such an axis. F_applied is −`force`: the
    sensor's (`measured_force`) or the physics' (`contact_force`)."""
    full = log["force_axes"] >= FULL_FORCE_WEIGHT
    err = np.where(full, log["force_target"] + log[force], 0.0)    # F_applied = −measured
    return np.linalg.norm(err, axis=1), full.any(axis=1)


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

    Tracking error is over the plan (t <= plan_end_s), motion axes only; the force error over the
    plan on fully force-controlled axes (None without any).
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
    contact = np.linalg.norm(log["contact_force"], axis=1) if "contact_force" in log else None
    force_err, force_controlled = force_axis_tracking_error(log)
    force_err = force_err[within & force_controlled]
    contact_err = (force_axis_tracking_error(log, "contact_force")[0][within & force_controlled]
                   if contact is not None else None)
    return {
        "tracking_error_rms_m": float(np.sqrt(np.mean(err**2))) if err.size else 0.0,
        "tracking_error_max_m": float(np.max(err)) if err.size else 0.0,
        "force_error_rms_N": float(np.sqrt(np.mean(force_err**2))) if force_err.size else None,
        "force_error_max_N": float(np.max(force_err)) if force_err.size else None,
        "stiffness_mean_N_m": float(np.mean(log["stiffness"][:, :3])) if len(t) else 0.0,
        "peak_force_N": float(np.max(force)) if len(t) else 0.0,
        # (added) the physics' (null without it in the log: over LCM); the sensor's are
        # peak_force_N and force_error_rms_N
        "peak_contact_force_N": (float(np.max(contact)) if len(t) else 0.0) if contact is not None else None,
        "contact_force_error_rms_N": (float(np.sqrt(np.mean(contact_err**2)))
                                      if contact_err is not None and contact_err.size else None),
        # (added) set by the simulation's monitor (closed_loop.JointLimitPeaks); null over LCM
        "peak_joint_velocity_ratio": None, "peak_joint_torque_ratio": None, "joint_limit_peaks": None,
        "peak_acceleration_m_s2": float(np.max(np.linalg.norm(acc, axis=1))) if len(t) else 0.0,
        "peak_jerk_m_s3": float(np.max(np.linalg.norm(jerk, axis=1))) if len(t) else 0.0,
    }


def failed_criteria(entry: Mapping, criteria: SuccessCriteria, expected_contacts: Sequence[str] = ()) -> list[str]:
    """The criteria a summary trial entry does not meet, each "name: why" (empty: it succeeded):
    `completed`, then `criteria`'s thresholds, then `expected_contacts` (names) all detected."""
    failed = [] if entry["completed"] else [f"completed: {entry.get('failure', 'stopped')}"]
    limit, rms = criteria.max_tracking_error_rms_m, entry["tracking_error_rms_m"]
    if limit is not None and rms > limit:
        failed.append(f"tracking_error_rms_m: {1e3 * rms:.2f} mm > {1e3 * limit:g} mm")
    limit, rms = criteria.max_force_error_rms_N, entry["force_error_rms_N"]
    sensed = limit is not None and rms is not None and rms > limit
    if sensed:
        failed.append(f"force_error_rms_N: {rms:.2f} N > {limit:g} N")
    # The same threshold on the physics' force: a sensor that reads the target while the tool
    # presses otherwise (a bias, a lost signal) must not make the trial a success. Named where
    # the sensor's error held (where both fail, the sensor's names it; both numbers are in the entry).
    rms = entry.get("contact_force_error_rms_N")
    if limit is not None and rms is not None and rms > limit and not sensed:
        failed.append(f"contact_force_error_rms_N: {rms:.2f} N > {limit:g} N (the physics' force; "
                      f"the sensor's {entry['force_error_rms_N']:.2f} N)")
    failed += joint_limit_criteria(entry.get("joint_limit_peaks"))
    felt = {c["name"] for c in entry["contacts"] if c["detected"]}
    missed = [name for name in expected_contacts if name not in felt]
    if criteria.expected_contacts_felt and missed:
        failed.append(f"expected_contacts: {', '.join(missed)} not felt")
    return failed


def joint_limit_criteria(peaks: Mapping | None) -> list[str]:
    """The physical limits a trial went past, from its `joint_limit_peaks` (None: not watched, as
    over LCM, where the arm's safety layer stops it instead): `joint_velocity_limit` where a joint's
    |velocity| exceeded its limit, `joint_torque_limit` where a joint's commanded torque reached its
    effort limit (the controller saturates its command there: it asked for more than the joint
    gives). Never a threshold of the scenario's: a result never claims success past a physical limit."""
    failed = []
    for kind, name, unit in (("velocity", "joint_velocity_limit", "rad/s"), ("torque", "joint_torque_limit", "N·m")):
        over = [p for p in (peaks or {}).get(kind, [])
                if (p["ratio"] > 1.0 if kind == "velocity" else p["ratio"] >= SATURATED_RATIO)]
        if over:
            failed.append(f"{name}: " + ", ".join(
                f"joint {p['joint']} at {p['ratio']:.2f}x its limit ({p['limit']:g} {unit}) at t = {p['t']:.3f} s"
                for p in sorted(over, key=lambda p: -p["ratio"])))
    return failed
