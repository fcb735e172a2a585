"""Velocity-profile shaping and time maps (sec:velocity-profile, eq:vel_prof)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from drake_avic.core.motion.profiles import (
    septic_step,
    septic_step_derivatives,
    septic_step_integral,
    smooth_step,
    smooth_step_derivatives,
    smooth_step_derivatives_upto3,
    smooth_step_integral,
    smooth_step_integral_exact,
    smooth_step_third_derivative,
)
from drake_avic.core.motion.retiming import (
    SEPTIC,
    SMOOTH,
    BlendedRate,
    RetimedPlan,
    ScaleSegment,
    SpeedProfile,
    TimeMap,
    Transition,
    plan_slowdown,
    retime,
    retime_sample,
)
from drake_avic.core.motion.plan import TaskPlan

V1, V2 = 1.2, 0.5


def _profile(blend):
    return SpeedProfile(V1, V2, t1=0.4, t2=1.4, t3=2.0, t4=2.7, blend=blend)


# ----------------------------------------------------------------- sigma, septic


def test_sigma_derivatives_up_to_third_vanish_at_the_ends_and_match_existing():
    tau = np.linspace(-0.3, 1.3, 160001)
    h = tau[1] - tau[0]
    s, d1, d2, d3 = smooth_step_derivatives_upto3(tau)
    e1, e2 = smooth_step_derivatives(tau)
    assert np.array_equal(s, smooth_step(tau))
    assert np.abs(d1 - e1).max() < 1e-12 and np.abs(d2 - e2).max() < 1e-10
    assert np.abs(np.gradient(d2, h) - d3).max() < 1e-4 * np.abs(d3).max()
    assert np.array_equal(smooth_step_third_derivative(tau), d3)
    for end in (0.0, 1.0):
        vals = smooth_step_derivatives_upto3(np.array([end]))
        assert [float(v[0]) for v in vals[1:]] == [0.0, 0.0, 0.0]
        # and they go to 0 approaching the end from inside (all one-sided limits are 0)
        near = np.array([end + 1e-3 if end == 0.0 else end - 1e-3])
        assert all(abs(float(v[0])) < 1e-300 for v in smooth_step_derivatives_upto3(near)[1:])
    # extreme arguments stay finite
    edge = smooth_step_derivatives_upto3(np.array([1e-300, 1e-200, 1 - 1e-16, -1e300, 1e300]))
    assert all(np.all(np.isfinite(v)) for v in edge)


def _sigma_complex(z, near_one=False):
    """sigma on complex z; near tau = 1 return sigma - 1 = -b / (a + b) (same derivatives, no rounding)."""
    a, b = np.exp(-1.0 / z), np.exp(-1.0 / (1.0 - z))
    return (-b if near_one else a) / (a + b)


def _cauchy_derivative(t0, n, r, m=128):
    th = 2.0 * np.pi * np.arange(m) / m
    return (math.factorial(n) / r**n * np.mean(_sigma_complex(t0 + r * np.exp(1j * th), t0 > 0.5)
                                               * np.exp(-1j * n * th))).real


def test_sigma_all_orders_flatten_at_the_ends():
    """Orders 1..8 by the Cauchy integral (sigma is analytic on (0, 1)): -> 0 at both ends."""
    ref = smooth_step_derivatives_upto3(0.3)
    for n in (1, 2, 3):                          # the Cauchy estimate is accurate
        assert _cauchy_derivative(0.3, n, 0.1) == pytest.approx(float(ref[n]), rel=1e-9)
    for n in range(1, 9):
        prev = math.inf
        for d in (0.02, 0.01, 0.005):
            mags = [abs(_cauchy_derivative(t0, n, d / 2.5)) for t0 in (d, 1.0 - d)]
            assert max(mags) < prev
            prev = max(mags)
        assert prev < 1e-40


def test_exact_integral_of_sigma():
    tau = np.linspace(-0.5, 1.5, 2001)
    ex = smooth_step_integral_exact(tau)
    assert float(smooth_step_integral_exact(1.0)) == 0.5
    assert np.abs(ex - smooth_step_integral(tau)).max() < 5e-8         # the table is ~1e-8
    # against a fine composite Simpson rule on [0, 0.7]
    x = np.linspace(0.0, 0.7, 20001)
    y = smooth_step(x)
    simpson = (x[1] - x[0]) / 3 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum())
    assert float(smooth_step_integral_exact(0.7)) == pytest.approx(simpson, abs=1e-13)
    assert np.allclose(ex[tau > 1], 0.5 + tau[tau > 1] - 1) and np.all(ex[tau < 0] == 0)


def test_septic_step_is_c3_not_c4():
    tau = np.linspace(-0.2, 1.2, 140001)
    h = tau[1] - tau[0]
    S = septic_step(tau)
    d1, d2, d3, d4 = septic_step_derivatives(tau)
    assert np.abs(np.gradient(S, h) - d1).max() < 1e-7
    assert np.abs(np.gradient(d1, h) - d2).max() < 1e-6
    assert np.abs(np.gradient(d2, h)[1:-1] - d3[1:-1]).max() < 1e-2   # kink of d3 at the ends
    inner = (tau > 0.01) & (tau < 0.99)
    assert np.abs(np.gradient(d3, h) - d4)[inner].max() < 1e-5
    assert np.abs(np.gradient(septic_step_integral(tau), h) - S).max() < 1e-8
    ends = np.array([0.0, 1.0])
    assert np.all(np.array(septic_step_derivatives(ends)[:3]) == 0.0)
    eps = 1e-9
    assert septic_step_derivatives(eps)[3] == pytest.approx(840.0, rel=1e-6)       # S'''' jumps
    assert septic_step_derivatives(1 - eps)[3] == pytest.approx(-840.0, rel=1e-6)
    assert septic_step(0.0) == 0.0 and septic_step(1.0) == 1.0 and float(septic_step_integral(1.0)) == 0.5


# ----------------------------------------------------------------- speed profile


@pytest.mark.parametrize("blend", [SMOOTH, SEPTIC])
def test_profiles_go_exactly_from_v1_to_v2_and_back(blend):
    p = _profile(blend)
    assert p.speed(0.4) == V1 and p.speed(1.4) == V2 and p.speed(2.0) == V2 and p.speed(2.7) == V1
    t = np.linspace(-1, 4, 5001)
    v = p.speed(t)
    assert np.all(v[t <= 0.4] == V1) and np.all(v[(t >= 1.4) & (t <= 2.0)] == V2) and np.all(v[t >= 2.7] == V1)
    assert np.all((v >= V2) & (v <= V1))
    # arc length: exact integral (1/2 of each blend's span at the mean speed)
    assert float(p.arc_length(1.4) - p.arc_length(0.4)) == pytest.approx(1.0 * (V1 + V2) / 2, abs=1e-14)
    h = t[1] - t[0]
    assert np.abs(np.gradient(p.arc_length(t), h) - v).max() < 1e-5


@pytest.mark.parametrize("blend", [SMOOTH, SEPTIC])
def test_v_a_jerk_are_continuous_at_the_switch_points(blend):
    p = _profile(blend)
    fs = [p.speed, p.acceleration, p.jerk, p.snap]
    for tk in p.switch_times:
        for h in (1e-4, 1e-5):
            for f, g, gnext in zip(fs[:3], fs[1:], fs[2:] + [None]):
                left = (f(tk) - f(tk - h)) / h
                right = (f(tk + h) - f(tk)) / h
                grid = np.linspace(tk - 50 * h, tk + 50 * h, 101)
                gv = g(grid)
                slope_bound = np.abs(np.diff(gv)).max() / h + 1e-12 if gnext is None else np.abs(gnext(grid)).max()
                # one-sided differences agree with each other and with the analytic derivative
                assert abs(left - right) <= slope_bound * h + 1e-9
                assert abs(left - g(tk)) <= slope_bound * h + 1e-9
                # no jump larger than |f'| * step (mean value theorem on the grid)
                assert np.abs(np.diff(f(grid))).max() <= np.abs(gv).max() * h * (1 + 1e-6) + 1e-12


def test_snap_derivative_jumps_for_septic_not_for_sigma():
    T = 1.0
    for blend, jump in ((SMOOTH, 0.0), (SEPTIC, (V2 - V1) * 840.0 / T**4)):
        p = SpeedProfile(V1, V2, 0.0, T, blend=blend)
        h = 1e-6
        right = (p.snap(h) - p.snap(0.0)) / h
        left = (p.snap(0.0) - p.snap(-h)) / h
        assert left == 0.0
        assert right == pytest.approx(jump, rel=1e-4, abs=1e-6)
        assert p.snap(0.5 * h) == pytest.approx(0.0, abs=1e-2)       # snap itself is continuous


@pytest.mark.parametrize("blend", [SMOOTH, SEPTIC])
def test_plan_slowdown_reaches_s_c_at_t2_with_v2(blend):
    s_c, T = 3.7, 0.8
    for s0, t0 in ((0.0, 0.0), (0.4, 1.5)):
        t1 = plan_slowdown(s_c, V1, V2, T, s0=s0, t0=t0)
        assert t1 == pytest.approx(t0 + (s_c - s0 - T * (V1 + V2) / 2) / V1, abs=1e-15)
        p = SpeedProfile(V1, V2, t1, t1 + T, s0=s0, t0=t0, blend=blend)
        assert abs(float(p.arc_length(t1 + T)) - s_c) < 1e-9
        assert abs(float(p.speed(t1 + T)) - V2) < 1e-9
        assert abs(float(p.arc_length(t1)) - (s0 + V1 * (t1 - t0))) < 1e-12
        assert abs(float(p.time_at(s_c)) - (t1 + T)) < 1e-9
    q = SpeedProfile.slowdown(s_c, V1, V2, T, hold=0.5, T_return=0.6, blend=blend)
    assert q.t2 - q.t1 == pytest.approx(T) and q.t4 - q.t3 == pytest.approx(0.6)
    assert abs(float(q.arc_length(q.t2)) - s_c) < 1e-9
    with pytest.raises(ValueError):
        plan_slowdown(0.1, V1, V2, T)                 # no room to slow down before s_c


# ----------------------------------------------------------------- time map


def _time_map(blend=SMOOTH):
    return TimeMap([ScaleSegment(1.0, 2.0, 0.4), ScaleSegment(3.0, 3.5, 1.5),
                    ScaleSegment(3.5, 5.0, 0.7), ScaleSegment(6.0, 6.3, 1.0)], t0=0.5, tau0=0.2, blend=blend)


@pytest.mark.parametrize("blend", [SMOOTH, SEPTIC])
def test_time_map_monotone_invertible_and_derivatives(blend):
    tm = _time_map(blend)
    t = np.linspace(-1.0, 8.0, 90001)
    h = t[1] - t[0]
    tau = tm.tau(t)
    assert np.all(np.diff(tau) > 0)
    assert float(tm.tau(0.5)) == pytest.approx(0.2, abs=1e-15)
    x = np.linspace(float(tau[0]), float(tau[-1]), 3001)
    assert np.abs(tm.tau(tm.t_of_tau(x)) - x).max() < 1e-12
    assert np.abs(tm.t_of_tau(tau[::97]) - t[::97]).max() < 1e-11
    assert float(tm.tau(tm.t_of_tau(1.234))) == pytest.approx(1.234, abs=1e-12)    # scalar path
    d1, d2, d3 = tm.dtau_dt(t), tm.d2tau_dt2(t), tm.d3tau_dt3(t)
    assert np.abs(np.gradient(tau, h) - d1)[1:-1].max() < 1e-6
    assert np.abs(np.gradient(d1, h) - d2)[1:-1].max() < 1e-5 * max(1.0, np.abs(d2).max())
    assert np.abs(np.gradient(d2, h) - d3)[1:-1].max() < 2e-4 * max(1.0, np.abs(d3).max())
    # piecewise holds: slope equals the scale factor between blends
    assert float(tm.dtau_dt(2.5)) == 0.4 and float(tm.dtau_dt(5.5)) == 0.7 and float(tm.dtau_dt(7.0)) == 1.0
    # exact per-segment integral: a hold piece is linear
    assert float(tm.tau(2.9) - tm.tau(2.1)) == pytest.approx(0.4 * 0.8, abs=1e-14)


def test_blended_rate_validation():
    with pytest.raises(ValueError):
        BlendedRate(1.0, [Transition(0.0, 1.0, 0.5), Transition(0.5, 2.0, 1.0)])       # overlap
    with pytest.raises(ValueError):
        BlendedRate(1.0, [Transition(1.0, 1.0, 0.5)])                                   # zero length
    with pytest.raises(ValueError):
        TimeMap([ScaleSegment(0.0, 1.0, -0.1)])                                         # tau must increase


# ----------------------------------------------------------------- retimed path


def test_retime_chain_rule_matches_finite_differences():
    tm = _time_map()
    p = lambda s: np.stack([np.cos(s), np.sin(2 * s), s**3 / 6], axis=-1)
    dp = lambda s: np.stack([-np.sin(s), 2 * np.cos(2 * s), s**2 / 2], axis=-1)
    d2p = lambda s: np.stack([-np.cos(s), -4 * np.sin(2 * s), s], axis=-1)
    d3p = lambda s: np.stack([np.sin(s), -8 * np.cos(2 * s), np.ones_like(s)], axis=-1)
    t = np.linspace(0.0, 7.0, 70001)
    h = t[1] - t[0]
    r = retime(tm, t, p, dp, d2p, d3p)
    assert np.allclose(r.position, p(tm.tau(t)))
    assert np.abs(np.gradient(r.position, h, axis=0) - r.velocity)[1:-1].max() < 1e-6
    assert np.abs(np.gradient(r.velocity, h, axis=0) - r.acceleration)[1:-1].max() < 1e-6 * np.abs(r.acceleration).max()
    # O(h^2) central-difference error only (it shrinks 4x when h halves)
    assert np.abs(np.gradient(r.acceleration, h, axis=0) - r.jerk)[1:-1].max() < 2e-5 * np.abs(r.jerk).max()
    assert retime(tm, 1.3, p, dp, d2p).jerk is None


def test_retimed_line_reaches_p_c_at_v2():
    u = np.array([0.0, 0.6, -0.8])
    p0 = np.array([0.5, 0.0, 0.4])
    v1, v2, T = 0.1, 0.04, 0.5
    p = lambda s: p0 + v1 * np.multiply.outer(s, u)
    dp = lambda s: v1 * np.multiply.outer(np.ones_like(s), u)
    zero = lambda s: np.zeros(np.shape(s) + (3,))
    tau_c = 2.5
    tm = TimeMap.slowdown(tau_c, v2 / v1, T, hold=1.0)
    t1 = tau_c - T * (1 + v2 / v1) / 2
    t2 = t1 + T
    r = retime(tm, t2, p, dp, zero, zero)
    assert np.abs(r.position - p(tau_c)).max() < 1e-9
    assert np.abs(r.velocity - v2 * u).max() < 1e-9
    assert np.abs(r.acceleration).max() < 1e-9 and np.abs(r.jerk).max() < 1e-9
    assert float(tm.t_of_tau(tau_c)) == pytest.approx(t2, abs=1e-9)


def test_retimed_task_plan_reaches_p_c_at_v2():
    start, end = np.array([0.5, 0.0, 0.4]), np.array([0.5, 0.0, 0.1])
    plan = TaskPlan(start, [end], [4.0], [np.zeros(3)])      # ramp 1 s, cruise 0.1 m/s in [1, 3] s
    p_c = np.array([0.5, 0.0, 0.2])
    tau_c = 2.5                                               # plan time at p_c (cruise)
    assert np.allclose(plan.sample(tau_c).position, p_c)
    v1 = float(np.linalg.norm(plan.sample(tau_c).velocity))
    v2, T = 0.04, 0.5
    tm = TimeMap.slowdown(tau_c, v2 / v1, T, hold=0.6)
    t2 = float(tm.t_of_tau(tau_c))
    r = retime_sample(plan.sample, tm, t2)
    assert np.abs(r.position - p_c).max() < 1e-9
    assert np.abs(r.velocity - np.array([0.0, 0.0, -v2])).max() < 1e-9
    assert np.abs(r.jerk).max() < 1e-6
    rp = RetimedPlan(plan.sample, tm)
    s = rp.sample(t2)
    assert np.allclose(s.position, p_c) and np.allclose(s.velocity, [0, 0, -v2]) and s.force.shape == (3,)
    # the retimed trajectory's velocity/acceleration stay consistent with its position
    ts = np.arange(1.5, 4.5, 1e-3)
    pos = np.array([rp.sample(x).position for x in ts])
    vel = np.array([rp.sample(x).velocity for x in ts])
    assert np.abs(np.gradient(pos, 1e-3, axis=0) - vel)[1:-1].max() < 1e-6


def test_plot_profiles(tmp_path):
    from drake_avic.io.plots import plot_profiles

    out = plot_profiles(tmp_path / "velprofeg.png")
    assert out.exists() and out.stat().st_size > 10_000


def test_derivatives_at_one_time_match_the_array_form_in_holds_and_blends():
    from drake_avic.core.motion.retiming import ScaleSegment
    tm = TimeMap([ScaleSegment(1.0, 1.5, 0.3), ScaleSegment(3.0, 3.4, 1.0), ScaleSegment(5.0, 5.2, 0.5)])
    for t in np.linspace(-1.0, 7.0, 801):
        fast = tm.derivatives_at(float(t))
        slow = [float(x) for x in tm.derivatives(float(t))]
        assert np.allclose(fast, slow, rtol=1e-12, atol=1e-12), t
