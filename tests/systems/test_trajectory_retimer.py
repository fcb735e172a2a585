"""TrajectoryRetimer: the plan under a transition schedule reaches p_c at the approach speed."""
import numpy as np
import pytest

from drake_avic.core.events.collision_detection import MAX_EVENTS
from drake_avic.core.motion.contact_hold import HOLD_BLEND_S, HOLD_ROW
from drake_avic.core.motion.transition_schedule import TransitionSchedule, TransitionWindow
from drake_avic.core.motion.plan import TaskPlan
from drake_avic.systems.task_plan_source import TaskPlanSource
from drake_avic.systems.trajectory_retimer import TrajectoryRetimer

PLAN = TaskPlan([0.55, -0.3, 0.3], [[0.55, 0.3, 0.3]], [6.0], [np.zeros(3)])


def _outputs(system, t):
    ctx = system.CreateDefaultContext()
    ctx.SetTime(t)
    return {p: system.GetOutputPort(p).Eval(ctx) for p in
            ("desired_pose", "desired_velocity", "desired_acceleration", "force_target", "force_axes")}


def test_identity_map_reproduces_the_plan():
    retimer, source = TrajectoryRetimer(PLAN), TaskPlanSource(PLAN)
    for t in (0.0, 0.5, 2.7, 5.9, 7.0):
        a, b = _outputs(retimer, t), _outputs(source, t)
        for name in a:
            assert np.allclose(a[name], b[name], atol=1e-12), (name, t)


def test_slowdown_reaches_p_c_at_the_approach_speed_with_continuous_motion():
    tau_c, scale, T = 4.0, 0.25, 1.0                  # plan cruise 0.12 m/s -> 0.03 m/s at p_c
    schedule = TransitionSchedule([TransitionWindow("wall", "collision", tau_c, 4.4, scale)], T)
    tm = schedule.time_map
    retimer = TrajectoryRetimer(PLAN, schedule, collision_stiffness=np.full(6, 500.0))
    t2 = tm.t_of_tau(tau_c)
    out = _outputs(retimer, float(t2))
    assert np.allclose(out["desired_pose"][:3], PLAN.sample(tau_c).position, atol=1e-9)
    assert np.linalg.norm(out["desired_velocity"][:3]) == pytest.approx(scale * np.linalg.norm(PLAN.sample(tau_c).velocity), rel=1e-9)
    ctx = retimer.CreateDefaultContext()
    ts = np.arange(0.0, float(t2) + 3.0, 1e-3)
    v, a, j = [], [], []
    for t in ts:
        ctx.SetTime(t)
        v.append(retimer.GetOutputPort("desired_velocity").Eval(ctx)[1])
        a.append(retimer.GetOutputPort("desired_acceleration").Eval(ctx)[1])
        j.append(retimer.GetOutputPort("desired_jerk").Eval(ctx)[1])
    v, a, j = map(np.array, (v, a, j))
    # no jumps: each step changes v (a) by no more than its derivative allows
    assert np.abs(np.diff(v)).max() <= 1.05e-3 * np.abs(a).max()
    assert np.abs(np.diff(a)).max() <= 1.05e-3 * np.abs(j).max()
    assert np.abs(np.gradient(v, 1e-3) - a).max() < 1e-3
    assert np.abs(np.gradient(a, 1e-3) - j).max() < 0.05
    ctx.SetTime(float(t2))
    assert retimer.GetOutputPort("plan_time").Eval(ctx)[0] == pytest.approx(tau_c, abs=1e-9)
    assert retimer.GetOutputPort("transition_alpha").Eval(ctx)[0] == 1.0
    assert np.allclose(retimer.GetOutputPort("transition_stiffness").Eval(ctx), 500.0)


def test_a_felt_collision_ends_the_window_and_the_speed_returns():
    from pydrake.systems.analysis import Simulator

    from drake_avic.core.events.collision_detection import MAX_EVENTS

    schedule = TransitionSchedule([TransitionWindow("wall", "collision", 2.0, 5.5, 0.25)], 0.5)
    retimer = TrajectoryRetimer(PLAN, schedule)
    sim = Simulator(retimer)
    ctx = sim.get_mutable_context()
    times = retimer.GetInputPort("collision_times")
    felt = np.full(MAX_EVENTS, np.nan)
    times.FixValue(ctx, felt)
    t_contact = float(schedule.time_map.t_of_tau(2.0)) + 0.2       # inside the window, after p_c
    sim.AdvanceTo(t_contact)
    assert retimer.schedule(ctx).windows == schedule.windows       # nothing felt yet
    felt[0] = t_contact
    times.FixValue(ctx, felt)                                      # the ContactAnticipator records one
    sim.AdvanceTo(t_contact + 1.0)
    (sw,) = retimer.schedule(ctx).scheduled
    assert sw.t3 == pytest.approx(t_contact, abs=1e-12)            # the window ends at the contact
    assert float(retimer.schedule(ctx).time_map.dtau_dt(t_contact + 0.5)) == pytest.approx(1.0)
    # alpha stays on the transition-phase controller until the window's planned end (tau 5.5)
    assert retimer.GetOutputPort("transition_alpha").Eval(ctx)[0] == 1.0
    assert sw.a3 == pytest.approx(float(retimer.schedule(ctx).time_map.t_of_tau(5.5)), abs=1e-9)
    sim.AdvanceTo(sw.a4 + 0.01)
    assert retimer.GetOutputPort("transition_alpha").Eval(ctx)[0] == 0.0


def test_the_schedule_is_a_parameter_of_the_trial_context():
    slow = TransitionSchedule([TransitionWindow("wall", "collision", 2.0, 5.5, 0.25)], 0.5)
    retimer = TrajectoryRetimer(PLAN)
    nominal, trial = retimer.CreateDefaultContext(), retimer.CreateDefaultContext()
    retimer.set_schedule(trial, slow)
    t = float(slow.time_map.t_of_tau(3.0))
    for ctx in (nominal, trial):
        ctx.SetTime(t)
    assert retimer.GetOutputPort("plan_time").Eval(nominal)[0] == pytest.approx(t)      # untouched
    assert retimer.GetOutputPort("plan_time").Eval(trial)[0] == pytest.approx(3.0, abs=1e-9)
    assert retimer.GetOutputPort("transition_alpha").Eval(trial)[0] == 1.0


def test_a_contact_hold_stops_the_reference_along_the_motion_and_only_there():
    retimer = TrajectoryRetimer(PLAN)
    holds = np.full(MAX_EVENTS * HOLD_ROW.size, np.nan)
    holds[:HOLD_ROW.size] = [3.0, 0.0, 1.0, 0.0, 0.0, -5.0, 0.0]     # confirmed at t = 3 s, moving along +y
    ctx = retimer.CreateDefaultContext()
    retimer.GetInputPort("contact_holds").FixValue(ctx, holds)
    y0, v0 = PLAN.sample(3.0).position[1], PLAN.sample(3.0).velocity[1]
    for t in (3.5, 4.5, 6.5):
        ctx.SetTime(t)
        pose = retimer.GetOutputPort("desired_pose").Eval(ctx)
        assert pose[1] == pytest.approx(y0 + 0.5 * v0 * HOLD_BLEND_S, abs=1e-9)     # stopped smoothly
        assert pose[0] == pytest.approx(0.55) and pose[2] == pytest.approx(0.3)
        assert retimer.GetOutputPort("desired_velocity").Eval(ctx)[1] == 0.0
    ctx.SetTime(2.0)                                          # before the collision: the plan
    assert retimer.GetOutputPort("desired_pose").Eval(ctx)[1] == pytest.approx(PLAN.sample(2.0).position[1])
