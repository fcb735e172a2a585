"""Transition windows from beliefs, the schedule's time map and alpha (eq:ctrl_interp, eq:vel_prof)."""
import numpy as np
import pytest

from drake_avic.core.estimators.contact_beliefs import ContactBeliefs
from drake_avic.core.motion.transition_schedule import TransitionSchedule, TransitionWindow, transition_windows
from drake_avic.core.motion.plan import TaskPlan

# 0.6 m along +y in 6 s (1 s ramps: cruise 0.6 / 5 m/s), then 0.1 m down in 2 s
PLAN = TaskPlan([0.55, -0.3, 0.3], [[0.55, 0.3, 0.3], [0.55, 0.3, 0.2]], [6.0, 2.0], [np.zeros(3)] * 2)
CRUISE = 0.6 / 5.0


def _beliefs(*contacts):
    return ContactBeliefs.from_expected([{"name": n, "kind": k, "position": p, "std": s, "segment": seg}
                                         for n, k, p, s, seg in contacts])


def test_a_collision_window_starts_at_the_region_boundary_and_slows_to_the_approach_speed():
    beliefs = _beliefs(("wall", "collision", [0.55, 0.1, 0.3], 0.01, 0))
    (w,) = transition_windows(PLAN, beliefs, {"wall": 0.02}, n_std=2.0)
    assert PLAN.sample(w.tau_in).position[1] == pytest.approx(0.1 - 0.02, abs=1e-3)   # p_c: 2 std before
    assert w.tau_out == pytest.approx(6.0, abs=0.01)             # held to the segment's end
    assert w.scale == pytest.approx(0.02 / CRUISE, rel=1e-6)
    schedule = TransitionSchedule([w], blend_s=0.3)
    (sw,) = schedule.scheduled
    tm = schedule.time_map
    assert float(tm.tau(sw.t2)) == pytest.approx(w.tau_in, abs=1e-9)     # complete exactly at p_c
    assert float(tm.dtau_dt(sw.t2)) == pytest.approx(w.scale, rel=1e-9)
    speed_at_pc = np.linalg.norm(PLAN.sample(w.tau_in).velocity) * float(tm.dtau_dt(sw.t2))
    assert speed_at_pc == pytest.approx(0.02, rel=1e-6)
    assert schedule.alpha(sw.t1) == 0.0 and schedule.alpha(sw.t2) == 1.0 and schedule.alpha(sw.t3) == 1.0
    assert schedule.alpha(sw.t4 + 1e-6) == 0.0
    assert float(tm.dtau_dt(sw.t4 + 0.1)) == pytest.approx(1.0)   # back to the plan's speed


def test_alpha_and_the_speed_scale_are_continuous():
    beliefs = _beliefs(("wall", "collision", [0.55, 0.1, 0.3], 0.01, 0))
    schedule = TransitionSchedule(transition_windows(PLAN, beliefs, {"wall": 0.02}), 0.3)
    t = np.arange(0.0, 20.0, 1e-4)
    alpha = np.array([schedule.alpha(x) for x in t])
    scale = schedule.time_map.dtau_dt(t)
    assert np.abs(np.diff(alpha)).max() < 1e-3                # T = 0.3 s: at most 2.2e-4·(1/0.3)·...
    assert np.abs(np.diff(scale)).max() < 1e-3
    assert alpha.min() == 0.0 and alpha.max() == 1.0


def test_after_contact_keeps_the_past_and_returns_to_the_nominal_speed_at_once():
    beliefs = _beliefs(("wall", "collision", [0.55, 0.1, 0.3], 0.01, 0))
    schedule = TransitionSchedule(transition_windows(PLAN, beliefs, {"wall": 0.02}), 0.3)
    sw = schedule.scheduled[0]
    t_contact = sw.t2 + 0.5
    after = schedule.after_contact(t_contact)
    past = np.linspace(0.0, t_contact, 200)
    assert np.allclose(after.time_map.tau(past), schedule.time_map.tau(past), atol=1e-12)
    (sw2,) = after.scheduled
    assert sw2.t3 == pytest.approx(t_contact, abs=1e-9)
    assert float(after.time_map.dtau_dt(t_contact + 0.3)) == pytest.approx(1.0)
    end = PLAN.duration_s
    assert after.time_map.t_of_tau(end) < schedule.time_map.t_of_tau(end) - 1.0
    assert after.time_in_transition_s() < schedule.time_in_transition_s()


def test_impactless_windows_keep_the_speed_and_overlapping_windows_merge():
    beliefs = _beliefs(("A->B", "impactless", [0.55, 0.0, 0.3], 0.01, 0),
                       ("wall", "collision", [0.55, 0.01, 0.3], 0.01, 0))
    (w,) = transition_windows(PLAN, beliefs, {"wall": 0.02})
    assert w.kind == "collision" and w.name == "A->B+wall" and w.scale < 1
    (w,) = transition_windows(PLAN, _beliefs(("A->B", "impactless", [0.55, 0.0, 0.3], 0.01, 0)), {})
    assert w.kind == "impactless" and w.scale == 1.0
    assert PLAN.sample(w.tau_out).position[1] == pytest.approx(0.02, abs=1e-3)        # leaves the region
    schedule = TransitionSchedule([w], 0.3)
    assert np.allclose(schedule.time_map.tau(np.linspace(0, 8, 50)), np.linspace(0, 8, 50))
    assert schedule.alpha(schedule.time_map.t_of_tau(w.tau_in)) == pytest.approx(1.0)


def test_a_region_the_plan_does_not_enter_gives_no_window_and_bad_blend_is_named():
    beliefs = _beliefs(("far", "collision", [0.9, 0.1, 0.3], 0.01, None))
    assert transition_windows(PLAN, beliefs, {"far": 0.02}) == []
    with pytest.raises(ValueError, match="blend time"):
        TransitionSchedule([TransitionWindow("x", "collision", 1.0, 2.0, 0.5)], blend_s=0.0)


def test_a_collision_just_after_an_impactless_window_is_still_met_at_the_approach_speed():
    # multi_collision, trial 5 with a phantom impact-less belief along the wall: its window ended
    # 17 mm before the block's region, and the blend back of a speed that never changed held the
    # block's blend off until past the region's boundary (the block hit at 66 mm/s, 36 N)
    beliefs = _beliefs(("A->B", "impactless", [0.55, -0.025, 0.3], 0.04, 0),
                       ("wall", "collision", [0.55, 0.1, 0.3], 0.01, 0))
    impactless, collision = transition_windows(PLAN, beliefs, {"wall": 0.02})
    assert impactless.tau_out < collision.tau_in < impactless.tau_out + 0.3    # apart, within a blend
    schedule = TransitionSchedule([impactless, collision], blend_s=0.3)
    sw = schedule.scheduled[1]
    assert float(schedule.time_map.tau(sw.t2)) == pytest.approx(collision.tau_in, abs=1e-9)
    assert float(schedule.time_map.dtau_dt(sw.t2)) == pytest.approx(collision.scale, rel=1e-9)
    t = np.arange(0.0, 20.0, 1e-4)                                  # alpha still falls smoothly
    assert np.abs(np.diff([schedule.alpha(x) for x in t])).max() < 1e-3
