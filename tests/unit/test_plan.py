"""The task plan P (numpy only): waypoints, continuity, force-control blending."""
import numpy as np
import pytest

from drake_avic.core.motion.profiles import smooth_step, smooth_step_derivatives, smooth_step_integral
from drake_avic.core.motion.plan import TaskPlan

PLAN = TaskPlan([0.6, -0.3, 0.35], [[0.6, -0.3, 0.215], [0.6, 0.3, 0.215], [0.5, 0.3, 0.215]],
                [3.0, 6.0, 2.0], [[0, 0, 0], [0, 0, -10], [0, 0, -5]])


def _samples(dt=1e-3):
    t = np.arange(0.0, PLAN.duration_s + 0.5, dt)
    s = [PLAN.sample(x) for x in t]
    return t, {k: np.array([getattr(x, k) for x in s]) for k in ("position", "velocity", "acceleration",
                                                                  "force", "force_axes")}


def test_plan_passes_through_its_waypoints_at_rest():
    for end_time, waypoint in zip(np.cumsum(PLAN.durations), PLAN.ends):
        s = PLAN.sample(end_time)
        assert np.allclose(s.position, waypoint, atol=1e-9)
        assert np.allclose(s.velocity, 0.0, atol=1e-9)
    assert np.allclose(PLAN.sample(100.0).position, PLAN.ends[-1])


def test_velocity_is_the_derivative_of_position_and_both_are_continuous():
    t, s = _samples()
    dt = t[1] - t[0]
    assert np.abs(np.gradient(s["position"], dt, axis=0) - s["velocity"]).max() < 1e-4
    assert np.abs(np.gradient(s["velocity"], dt, axis=0) - s["acceleration"]).max() < 1e-2
    assert np.abs(np.diff(s["velocity"], axis=0)).max() < 1e-3            # no jumps
    assert np.abs(np.diff(s["acceleration"], axis=0)).max() < 0.02


def test_cruise_speed_is_constant_in_the_middle_of_a_segment():
    speeds = [np.linalg.norm(PLAN.sample(t).velocity) for t in np.linspace(4.5, 7.5, 20)]
    assert np.ptp(speeds) < 1e-12
    assert speeds[0] == pytest.approx(0.6 / (6.0 - 1.0))


def test_force_axis_enters_with_its_target_and_blends_between_targets():
    t, s = _samples()
    entering = (t > 3.0) & (t < 4.0)
    assert np.all(s["force"][entering, 2] == -10.0)                     # target at once ...
    assert np.all(np.diff(s["force_axes"][entering, 2]) >= 0)             # ... weight ramps in
    assert s["force_axes"][np.searchsorted(t, 3.0) - 1, 2] == 0.0
    assert s["force_axes"][np.searchsorted(t, 5.0), 2] == 1.0
    between = (t > 9.0) & (t < 9.6)
    assert np.all(np.diff(s["force"][between, 2]) >= 0)                   # -10 -> -5 smoothly
    assert PLAN.sample(10.9).force[2] == pytest.approx(-5.0)
    assert np.all(s["force_axes"][:, :2] == 0.0)


def test_smooth_step_is_the_eq_vel_prof_blend():
    tau = np.linspace(-0.5, 1.5, 20001)
    sigma = smooth_step(tau)
    assert sigma[0] == 0.0 and sigma[-1] == 1.0 and smooth_step(0.5) == pytest.approx(0.5)
    d1, d2 = smooth_step_derivatives(tau)
    h = tau[1] - tau[0]
    assert np.abs(np.gradient(sigma, h) - d1).max() < 1e-5
    assert np.abs(np.gradient(d1, h) - d2).max() < 1e-3
    assert smooth_step_integral(1.0) == pytest.approx(0.5)
    assert np.abs(np.gradient(smooth_step_integral(tau), h) - sigma).max() < 1e-4


def test_a_circle_segment_is_continuous_and_closes():
    start = np.array([0.6, 0.0, 0.35])
    plan = TaskPlan(start, [start], [10.0], [np.zeros(3)], [[0.5, 0.0, 0.35]], [1.0])
    t = np.arange(0.0, 10.0, 1e-3)
    p = np.array([plan.sample(x).position for x in t])
    v = np.array([plan.sample(x).velocity for x in t])
    a = np.array([plan.sample(x).acceleration for x in t])
    assert np.allclose(np.linalg.norm(p[:, :2] - [0.5, 0.0], axis=1), 0.1)
    assert np.allclose(plan.sample(10.0).position, start, atol=1e-9)
    assert np.abs(np.gradient(p, 1e-3, axis=0) - v).max() < 1e-4
    assert np.abs(np.gradient(v, 1e-3, axis=0) - a).max() < 1e-3
    cruise = np.linalg.norm(v[(t > 2) & (t < 8)], axis=1)
    assert np.ptp(cruise) < 1e-9 and cruise[0] == pytest.approx(2 * np.pi * 0.1 / 9.0)
