"""TrajectoryRetimer: the task plan under the transition schedule's time map (`eq:vel_prof`).

The plan P is sampled at plan time τ(t) of the schedule's `retiming.TimeMap`,
and the desired motion follows by the chain rule: ẋ = p′τ̇, ẍ = p″τ̇² + p′τ̈, and
the jerk. Same ports as `TaskPlanSource` (a drop-in replacement) plus
`desired_jerk` (6), `plan_time` (1, the time map), `transition_alpha` (1, α
of `eq:ctrl_interp`), `transition_stiffness` (6, Kp* of the window in
force: `collision_stiffness` or `impactless_stiffness`) and `transition_kind`
(1: 0 collision, 1 impact-less, −1 none). Force targets follow
plan time. With an empty schedule it reproduces the plan.

The input `collision_count` (from the CollisionDetector; optional) ends the
window in force when it grows (`TransitionSchedule.after_contact`): the speed
blends back to the plan's at once, α stays on the transition-phase controller
until the window's planned end (`tau_release`) and then blends back. The schedule is the system's
attribute, set between trials with `set_schedule`; its changes during a trial
are kept in `schedule` (read by the runner).
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus

from drake_avic.core.estimators.contact_beliefs import CONTACT_KINDS
from drake_avic.core.motion.retiming import retime_sample
from drake_avic.core.motion.transition_schedule import TransitionSchedule
from drake_avic.core.motion.plan import PlanSample, TaskPlan
from drake_avic.systems.task_plan_source import TaskPlanSource


class TrajectoryRetimer(TaskPlanSource):
    def __init__(self, plan: TaskPlan, schedule: TransitionSchedule | None = None, *,
                 collision_stiffness=np.zeros(6), impactless_stiffness=np.zeros(6),
                 period_s: float = 1e-3) -> None:
        self._stiffness = {"collision": np.asarray(collision_stiffness, dtype=float),
                           "impactless": np.asarray(impactless_stiffness, dtype=float)}
        self._tau = 0.0
        self._alpha = 0.0
        self._kstar = np.zeros(6)
        self._kind = -1.0
        super().__init__(plan)
        self.set_schedule(schedule or TransitionSchedule())
        self._count_port = self.DeclareVectorInputPort("collision_count", 1)
        self._seen = self.DeclareDiscreteState(1)      # collisions already acted upon
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcCollisionResponse)
        self.DeclareVectorOutputPort("desired_jerk", 6, self.CalcJerk, prerequisites_of_calc={
            self.time_ticket(), self.discrete_state_ticket(self._seen)})
        for name, size, value in (("plan_time", 1, lambda: np.array([self._tau])),
                                  ("transition_alpha", 1, lambda: np.array([self._alpha])),
                                  ("transition_stiffness", 6, lambda: self._kstar),
                                  ("transition_kind", 1, lambda: np.array([self._kind]))):
            self.DeclareVectorOutputPort(name, size, self._extra(value), prerequisites_of_calc={
                self.time_ticket(), self.discrete_state_ticket(self._seen)})

    def set_schedule(self, schedule: TransitionSchedule) -> None:
        """Use another schedule (between trials)."""
        self.schedule = schedule
        self._cache_time = None

    def sample(self, t: float) -> PlanSample:
        if t != self._cache_time:
            r = retime_sample(self.plan.sample, self.schedule.time_map, t, jerk_step=None)
            self._tau = float(r.tau)
            self._alpha = self.schedule.alpha(t)
            active = self.schedule.active(t)
            self._kstar = self._stiffness[active.window.kind] if active else np.zeros(6)
            self._kind = float(CONTACT_KINDS.index(active.window.kind)) if active else -1.0
            self._cache = PlanSample(position=r.position, velocity=r.velocity, acceleration=r.acceleration,
                                     force=r.source.force, force_axes=r.source.force_axes)
            self._cache_time = t
        return self._cache

    def CalcJerk(self, context, output: BasicVector) -> None:
        """The jerk (on demand: it costs two more plan samples, and the controller does not use it)."""
        r = retime_sample(self.plan.sample, self.schedule.time_map, context.get_time())
        output.SetFromVector(np.concatenate([r.jerk, np.zeros(3)]))

    def _extra(self, value):
        def calc(context, output: BasicVector) -> None:
            self.sample(context.get_time())
            output.SetFromVector(value())
        return calc

    def CalcCollisionResponse(self, context, discrete_state) -> EventStatus:
        if not self._count_port.HasValue(context):
            return EventStatus.DidNothing()
        count = self._count_port.Eval(context)[0]
        seen = context.get_discrete_state(self._seen).value()[0]
        if count > seen:
            self.set_schedule(self.schedule.after_contact(context.get_time()))
            discrete_state.get_mutable_vector(self._seen).SetFromVector([count])
        return EventStatus.Succeeded()
