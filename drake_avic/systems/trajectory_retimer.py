"""TrajectoryRetimer: the task plan under the transition schedule's time map (`eq:vel_prof`).

The plan P is sampled at plan time τ(t) of the schedule's `retiming.TimeMap`,
and the desired motion follows by the chain rule: ẋ = p′τ̇, ẍ = p″τ̇² + p′τ̈, and
the jerk. Same ports as `TaskPlanSource` (a drop-in replacement) plus
`desired_jerk` (6), `plan_time` (1, the time map), `transition_alpha` (1, α
of `eq:ctrl_interp`), `transition_stiffness` (6, Kp* of the window in
force: `collision_stiffness` or `impactless_stiffness`) and `transition_kind`
(1: 0 collision, 1 impact-less, −1 none). Force targets follow
plan time. With an empty schedule it reproduces the plan.

The trial's schedule is a Context parameter (abstract, an immutable
`TransitionSchedule`), set between trials with `set_schedule(context, ...)`.
The input `collision_times` (from the ContactAnticipator, which records when
the CollisionDetector's count grows; NaN padded; optional) ends the window in
force at each (`TransitionSchedule.after_contact`): the speed blends back to
the plan's at once, α stays on the transition-phase controller until the
window's planned end (`tau_release`) and then blends back. The input
`contact_holds` (the CollisionDetector's; optional) holds the reference at each
collision felt (`contact_hold`: the plan no longer goes on into the contact).
The effective schedule and the holds, a pure function of (parameter, collision
times, holds), are a cache entry (`schedule(context)`, `holds(context)`); the
outputs share one retimed sample per time (another).
"""
from __future__ import annotations

import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (AbstractParameterIndex, BasicVector, CacheEntry, Context, InputPort,
                                       LeafSystem,
                                       ValueProducer)

from drake_avic.core.estimators.contact_beliefs import CONTACT_KINDS
from drake_avic.core.events.collision_detection import MAX_EVENTS
from drake_avic.core.layout import Layout
from drake_avic.core.motion.contact_hold import HOLD_ROW, ContactHold, holds_from_rows
from drake_avic.core.motion.plan import PLAN_SAMPLE, TaskPlan, write_sample_values
from drake_avic.core.motion.retiming import retime_sample, retimed_reference, retimed_values
from drake_avic.core.motion.transition_schedule import TransitionSchedule
from drake_avic.systems.state_outputs import SIGNALS_PORT, declare_slice_outputs, layout_slices

#: The retimed sample: the plan sample, then the transition's signals.
_EXTRA = Layout(plan_time=1, transition_alpha=1, transition_stiffness=6, transition_kind=1)
_PLAN_TIME, _ALPHA, _KIND = (PLAN_SAMPLE.size + _EXTRA.slices[name].start
                             for name in ("plan_time", "transition_alpha", "transition_kind"))
_STIFFNESS = slice(PLAN_SAMPLE.size + _EXTRA.slices["transition_stiffness"].start,
                   PLAN_SAMPLE.size + _EXTRA.slices["transition_stiffness"].stop)
_NO_TIMES = np.full(MAX_EVENTS, np.nan)
_NO_HOLDS = np.full(MAX_EVENTS * HOLD_ROW.size, np.nan)


def _declare_sample_cache(system: LeafSystem, size: int, calc, prerequisites: set) -> CacheEntry:
    """A BasicVector cache entry of `size`, computed in place by calc(context, out: np.ndarray): the
    retimed sample the output ports share (one per time, not one per port)."""
    def producer(context, value) -> None:
        calc(context, value.get_mutable_value().get_mutable_value())
    return system.DeclareCacheEntry("plan sample", ValueProducer(
        allocate=lambda: AbstractValue.Make(BasicVector(size)), calc=producer), prerequisites)


def _declare_plan_outputs(system: LeafSystem, sample_cache: CacheEntry, slices: dict[str, slice]) -> None:
    """An output port per name of `slices` (of the cached sample), and the whole sample as
    `SIGNALS_PORT`."""
    def read(context) -> np.ndarray:
        return sample_cache.Eval(context).value()

    prerequisites = {sample_cache.ticket()}
    declare_slice_outputs(system, slices, read, prerequisites)
    size = max(sl.stop for sl in slices.values())
    system.DeclareVectorOutputPort(SIGNALS_PORT, size, lambda context, output: output.SetFromVector(read(context)),
                                   prerequisites_of_calc=prerequisites)


class TrajectoryRetimer(LeafSystem):
    """The task plan under the transition schedule's time map (`eq:vel_prof`), with α of
    `eq:ctrl_interp` and the transition-phase stiffness of the window in force; a drop-in
    replacement for `TaskPlanSource`.

    Memory: no state; one abstract parameter, the trial's `TransitionSchedule`
    (`set_schedule`); two cache entries, the effective schedule and holds, and the retimed
    sample the outputs share.

    .. pydrake_system::

        name: TrajectoryRetimer
        input_ports:
        - collision_times
        - contact_holds
        output_ports:
        - desired_pose
        - desired_velocity
        - desired_acceleration
        - force_target
        - force_axes
        - plan_time
        - transition_alpha
        - transition_stiffness
        - transition_kind
        - signals
        - desired_jerk
    """

    def __init__(self, plan: TaskPlan, schedule: TransitionSchedule | None = None, *,
                 collision_stiffness=np.zeros(6), impactless_stiffness=np.zeros(6)) -> None:
        """`schedule` is the parameter's default (none: the plan as it is)."""
        super().__init__()
        self.plan = plan
        self._stiffness = {"collision": np.asarray(collision_stiffness, dtype=float),
                           "impactless": np.asarray(impactless_stiffness, dtype=float)}
        # Per window kind, (transition_stiffness, transition_kind) of the sample.
        self._window_signals = {kind: (stiffness, float(CONTACT_KINDS.index(kind)))
                                for kind, stiffness in self._stiffness.items()}
        self._schedule_param = self.DeclareAbstractParameter(AbstractValue.Make(schedule or TransitionSchedule()))
        self._times_port = self.DeclareVectorInputPort("collision_times", MAX_EVENTS)
        self._holds_port = self.DeclareVectorInputPort("contact_holds", _NO_HOLDS.size)
        self._schedule_cache = self.DeclareCacheEntry("effective schedule", ValueProducer(
            allocate=lambda: AbstractValue.Make((None, b"", None, ())), calc=self.CalcSchedule),
            {self.abstract_parameter_ticket(AbstractParameterIndex(self._schedule_param)), self._times_port.ticket(),
             self._holds_port.ticket()})
        self._sample_cache = _declare_sample_cache(self, PLAN_SAMPLE.size + _EXTRA.size, self.CalcSample,
                                                  {self.time_ticket(), self._schedule_cache.ticket()})
        self.signal_slices = {**PLAN_SAMPLE.slices, **layout_slices(
            {name: shape[0] for name, shape in _EXTRA.parts.items()}, start=PLAN_SAMPLE.size)}
        _declare_plan_outputs(self, self._sample_cache, self.signal_slices)
        self.DeclareVectorOutputPort("desired_jerk", 6, self.CalcJerk, prerequisites_of_calc={
            self.time_ticket(), self._schedule_cache.ticket()})

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_collision_times_input_port(self) -> InputPort:
        return self._times_port

    def get_contact_holds_input_port(self) -> InputPort:
        return self._holds_port

    def set_schedule(self, context: Context, schedule: TransitionSchedule) -> None:
        """The schedule of the trial of this (new) context."""
        context.get_mutable_abstract_parameter(self._schedule_param).set_value(schedule)

    def schedule(self, context: Context) -> TransitionSchedule:
        """The effective schedule: the parameter's, each window ended where a collision was felt."""
        return self._schedule_cache.Eval(context)[2]

    def holds(self, context: Context) -> tuple[ContactHold, ...]:
        """The holds at the collisions felt so far."""
        return self._schedule_cache.Eval(context)[3]

    def CalcSchedule(self, context, value) -> None:
        base = context.get_abstract_parameter(self._schedule_param).get_value()
        times = self._times_port.Eval(context) if self._times_port.HasValue(context) else _NO_TIMES
        rows = self._holds_port.Eval(context) if self._holds_port.HasValue(context) else _NO_HOLDS
        held_base, held_key, _, _ = value.get_value()
        key = times.tobytes() + rows.tobytes()          # NaN-padded: compared as bytes
        if held_base is base and held_key == key:
            return                          # the same inputs: the value held is this one
        schedule = base
        for t in times[~np.isnan(times)]:
            schedule = schedule.after_contact(float(t))
        holds = holds_from_rows(rows, functools.partial(retimed_reference, self.plan, schedule.time_map),
                                self.plan.motion_at, self.plan.duration_s, self.plan.force_axes_at)
        value.set_value((base, key, schedule, tuple(holds)))

    def CalcSample(self, context, out: np.ndarray) -> None:
        _, _, schedule, holds = self._schedule_cache.Eval(context)
        t = context.get_time()
        tau, p, v, a, values = retimed_values(self.plan, schedule.time_map, t)
        alpha, active = schedule.blend_at(t)
        for hold in holds:
            p, v, a = hold.apply(t, tau, p, v, a)
        write_sample_values(out, p, v, a, values[3], values[4])
        out[_PLAN_TIME], out[_ALPHA] = tau, alpha
        out[_STIFFNESS], out[_KIND] = self._window_signals[active.window.kind] if active else (0.0, -1.0)

    def CalcJerk(self, context, output: BasicVector) -> None:
        """The jerk of the re-timed plan, without the holds (on demand: it costs two more plan
        samples, and the controller does not use it)."""
        r = retime_sample(self.plan.sample, self.schedule(context).time_map, context.get_time())
        output.SetFromVector(np.concatenate([r.jerk, np.zeros(3)]))
