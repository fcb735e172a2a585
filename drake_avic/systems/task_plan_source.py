"""TaskPlanSource: the task plan P as output ports (time -> desired motion and force)."""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, CacheEntry, LeafSystem, ValueProducer

from drake_avic.core.layout import Layout
from drake_avic.core.motion.plan import FACING_DOWN_RPY, PlanSample, TaskPlan

#: The plan sample the output ports share (one cache entry per tick, not one sample per port).
SAMPLE = Layout(position=3, velocity=3, acceleration=3, force=3, force_axes=3)


def declare_sample_cache(system: LeafSystem, size: int, calc, prerequisites: set) -> CacheEntry:
    """A BasicVector cache entry of `size`, computed by calc(context, out: BasicVector)."""
    def producer(context, value) -> None:
        calc(context, value.get_mutable_value())
    return system.DeclareCacheEntry("plan sample", ValueProducer(
        allocate=lambda: AbstractValue.Make(BasicVector(size)), calc=producer), prerequisites)


def declare_plan_outputs(system: LeafSystem, sample_cache: CacheEntry) -> None:
    """The five plan outputs of `TaskPlanSource`, read from the SAMPLE-shaped head of the cache."""
    def port(name: str, size: int, pick) -> None:
        def calc(context, output: BasicVector) -> None:
            output.SetFromVector(pick(sample_cache.Eval(context).value()))
        system.DeclareVectorOutputPort(name, size, calc, prerequisites_of_calc={sample_cache.ticket()})

    zeros3 = np.zeros(3)
    get = SAMPLE.view
    port("desired_pose", 6, lambda s: np.concatenate([get(s, "position"), FACING_DOWN_RPY]))
    port("desired_velocity", 6, lambda s: np.concatenate([get(s, "velocity"), zeros3]))
    port("desired_acceleration", 6, lambda s: np.concatenate([get(s, "acceleration"), zeros3]))
    port("force_target", 3, lambda s: get(s, "force"))
    port("force_axes", 3, lambda s: get(s, "force_axes"))


def write_sample(out: np.ndarray, s: PlanSample) -> None:
    """A PlanSample into the SAMPLE-shaped head of out."""
    out[: SAMPLE.size] = np.concatenate([s.position, s.velocity, s.acceleration, s.force, s.force_axes])


class TaskPlanSource(LeafSystem):
    """Outputs, world frame: `desired_pose` [x y z roll pitch yaw], `desired_velocity`
    and `desired_acceleration` [linear; angular], `force_target` (N, applied by the
    tool), `force_axes` (per axis 0 = motion, 1 = force control; blends in between).

    The orientation is held facing down. `TrajectoryRetimer` re-times this plan
    by sampling `plan.sample(s(t))`. The five ports read one plan sample per
    time, a cache entry.
    """

    def __init__(self, plan: TaskPlan) -> None:
        super().__init__()
        self.plan = plan
        self._sample_cache = declare_sample_cache(self, SAMPLE.size, self.CalcSample, {self.time_ticket()})
        declare_plan_outputs(self, self._sample_cache)

    def CalcSample(self, context, out: BasicVector) -> None:
        s = np.empty(SAMPLE.size)
        write_sample(s, self.plan.sample(context.get_time()))
        out.SetFromVector(s)
