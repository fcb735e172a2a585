"""The hold at a felt contact (core/motion/contact_hold.py): the reference stops along the motion,
smoothly, its derivatives consistent, and lets go once the plan backs out."""
import math

import numpy as np
import pytest

from drake_avic.core.motion.contact_hold import HOLD_BLEND_S, HOLD_ROW, ContactHold, holds_from_rows, release_tau
from drake_avic.core.motion.plan import TaskPlan

# Into a wall along +y, then back out (4 s each way); the collision is confirmed at t = 2.
PLAN = TaskPlan([0.5, 0.0, 0.3], [[0.5, 0.2, 0.3], [0.5, 0.0, 0.3]], [4.0, 4.0], [[0, 0, 0], [0, 0, 0]])
D, T0 = np.array([0.0, 1.0, 0.0]), 2.0


def _motion(tau: float):
    s = PLAN.sample(tau)
    return s.position, s.velocity


def _hold(t0: float = T0) -> ContactHold:
    """The hold of a collision confirmed at t0 (plan time = time: no re-timing)."""
    rows = np.concatenate([[t0], D, -3.0 * D, np.full(HOLD_ROW.size, np.nan)])      # the force change against d
    holds = holds_from_rows(rows, lambda t: (t, *_motion(t)), _motion, PLAN.duration_s)
    assert len(holds) == 1
    return holds[0]


def _held(hold: ContactHold, t: float):
    s = PLAN.sample(t)
    return hold.apply(t, t, np.asarray(s.position), np.asarray(s.velocity), np.asarray(s.acceleration))


def test_the_reference_stops_along_the_motion_and_lets_go_when_the_plan_backs_out():
    hold = _hold()
    v0 = PLAN.sample(T0).velocity[1]
    assert hold.level == pytest.approx(0.1) and hold.speed == pytest.approx(v0)
    stop = 0.1 + 0.5 * v0 * HOLD_BLEND_S                       # where the smooth stop ends
    # on its way out the plan passes the stop T/2 before it passes 0.1 (at t = 6, by symmetry)
    assert hold.tau_release == pytest.approx(6.0 - 0.5 * HOLD_BLEND_S, abs=0.006)
    for t in (2.5, 3.0, 4.0, 5.0, 5.95):
        p, v, a = _held(hold, t)
        assert p[1] == pytest.approx(stop, abs=1e-12) and v[1] == 0.0 and a[1] == 0.0
        assert p[0] == 0.5 and p[2] == 0.3                      # the other axes follow the plan
    for t in (1.0, 6.5, 7.5):                                   # before the contact, after the release
        np.testing.assert_array_equal(_held(hold, t)[0], PLAN.sample(t).position)
    ys = [_held(hold, t)[0][1] for t in np.linspace(T0, T0 + 2 * HOLD_BLEND_S, 200)]
    assert np.all(np.diff(ys) >= 0) and max(ys) == pytest.approx(stop)    # it never goes back


def test_the_held_velocity_and_acceleration_are_the_derivatives_of_the_held_position():
    hold = _hold()
    t = np.linspace(T0, T0 + 2 * HOLD_BLEND_S, 801)
    h = t[1] - t[0]
    p, v, a = (np.array(x)[:, 1] for x in zip(*(_held(hold, float(s)) for s in t)))
    np.testing.assert_allclose(np.gradient(p, h)[2:-2], v[2:-2], atol=1e-3 * np.abs(v).max())
    np.testing.assert_allclose(np.gradient(v, h)[2:-2], a[2:-2], atol=1e-2 * np.abs(a).max())
    assert v[0] == pytest.approx(hold.speed) and abs(v[-1]) < 1e-12 # from the plan's speed to rest


def test_a_plan_that_never_backs_out_holds_for_the_rest_of_the_trial():
    into = TaskPlan([0.5, 0.0, 0.3], [[0.5, 0.2, 0.3]], [4.0], [[0, 0, 0]])
    motion = lambda tau: (into.sample(tau).position, into.sample(tau).velocity)   # noqa: E731
    assert release_tau(motion, 2.0, 4.0, D, 0.1) == math.inf
    assert holds_from_rows(np.full(2 * HOLD_ROW.size, np.nan), None, None, 4.0) == []


def test_a_collision_on_a_force_controlled_axis_gets_no_hold():
    """A tool sliding along x, pressed along +y by a force target, meets a wall along y: the force
    control presses as asked, and a hold along the motion (mostly +y here) would stop the slide."""
    d = np.array([0.5, 0.85, 0.0]) / np.linalg.norm([0.5, 0.85, 0.0])
    slide_y = lambda tau: np.array([0.0, 1.0, 0.0])                          # noqa: E731
    reference = lambda t: (t, *_motion(t))                                    # noqa: E731
    for change, force_axes, held in (([-2.0, -20.0, 0.0], slide_y, False),    # the wall's normal on y
                                     ([-20.0, -2.0, 0.0], slide_y, True),     # a block ahead along x
                                     ([-2.0, -20.0, 0.0], lambda tau: np.zeros(3), True)):
        row = np.concatenate([[T0], d, change])
        assert len(holds_from_rows(row, reference, _motion, PLAN.duration_s, force_axes)) == int(held), change
