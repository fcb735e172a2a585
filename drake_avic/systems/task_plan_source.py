"""TaskPlanSource: the task plan P as output ports (time -> desired motion and force)."""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, CacheEntry, LeafSystem, ValueProducer

from drake_avic.core.layout import Layout
from drake_avic.core.motion.plan import FACING_DOWN_RPY, TaskPlan
from drake_avic.systems.state_outputs import SIGNALS_PORT, declare_slice_outputs
from drake_avic.systems.task_space_controller import control_tick_times

#: The plan sample the output ports share (one cache entry per tick, not one sample per port):
#: each port's value end to end, so that a port is a slice and the loggers record the whole.
SAMPLE = Layout(desired_pose=6, desired_velocity=6, desired_acceleration=6, force_target=3, force_axes=3)


def declare_sample_cache(system: LeafSystem, size: int, calc, prerequisites: set) -> CacheEntry:
    """A BasicVector cache entry of `size`, computed in place by calc(context, out: np.ndarray)."""
    def producer(context, value) -> None:
        calc(context, value.get_mutable_value().get_mutable_value())
    return system.DeclareCacheEntry("plan sample", ValueProducer(
        allocate=lambda: AbstractValue.Make(BasicVector(size)), calc=producer), prerequisites)


def declare_plan_outputs(system: LeafSystem, sample_cache: CacheEntry, slices: dict[str, slice]) -> None:
    """An output port per name of `slices` (of the cached sample), and the whole sample as
    `SIGNALS_PORT`."""
    def read(context) -> np.ndarray:
        return sample_cache.Eval(context).value()

    prerequisites = {sample_cache.ticket()}
    declare_slice_outputs(system, slices, read, prerequisites)
    size = max(sl.stop for sl in slices.values())
    system.DeclareVectorOutputPort(SIGNALS_PORT, size, lambda context, output: output.SetFromVector(read(context)),
                                   prerequisites_of_calc=prerequisites)


def write_sample_values(out: np.ndarray, position, velocity, acceleration, force, force_axes) -> None:
    """A plan sample's fields (`TaskPlan.sample_values`) into the SAMPLE-shaped head of out
    (orientation facing down, no angular motion)."""
    out[:3], out[3:6] = position, FACING_DOWN_RPY
    out[6:9], out[9:12] = velocity, 0.0
    out[12:15], out[15:18] = acceleration, 0.0
    out[18:21], out[21:24] = force, force_axes


class TaskPlanSource(LeafSystem):
    """Outputs, world frame: `desired_pose` [x y z roll pitch yaw], `desired_velocity`
    and `desired_acceleration` [linear; angular], `force_target` (N, applied by the
    tool), `force_axes` (per axis 0 = motion, 1 = force control; blends in between).

    The orientation is held facing down. `TrajectoryRetimer` re-times this plan
    by sampling `plan.sample(s(t))`. The five ports read one plan sample per
    time, a cache entry.

    With `control_period_s`, the samples at the controller's ticks through the plan's end
    (`control_tick_times`) are computed once, at construction, and a tick reads its row:
    the same function of the same time, so the same bits, for a quarter of the cost (17-21
    -> 3-5 us a tick); any other time is sampled as it comes.
    """

    def __init__(self, plan: TaskPlan, control_period_s: float | None = None) -> None:
        super().__init__()
        self.plan = plan
        self._sample_cache = declare_sample_cache(self, SAMPLE.size, self.CalcSample, {self.time_ticket()})
        self.signal_slices = dict(SAMPLE.slices)
        declare_plan_outputs(self, self._sample_cache, self.signal_slices)
        self._period = control_period_s
        self._tick_times = (control_tick_times(control_period_s, plan.duration_s) if control_period_s
                            else np.empty(0))
        self._tick_samples = np.empty((self._tick_times.size, SAMPLE.size))
        for t, row in zip(self._tick_times, self._tick_samples):
            write_sample_values(row, *plan.sample_values(t))

    def CalcSample(self, context, out: np.ndarray) -> None:
        t = context.get_time()
        if self._tick_times.size:
            k = int(round(t / self._period))                       # a tick's row, if t is one
            if k < self._tick_times.size and self._tick_times[k] == t:
                out[:] = self._tick_samples[k]
                return
        write_sample_values(out, *self.plan.sample_values(t))
