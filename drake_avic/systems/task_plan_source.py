"""TaskPlanSource: the task plan P as output ports (time -> desired motion and force)."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_avic.core.motion.plan import FACING_DOWN_RPY, PlanSample, TaskPlan


class TaskPlanSource(LeafSystem):
    """Outputs, world frame: `desired_pose` [x y z roll pitch yaw], `desired_velocity`
    and `desired_acceleration` [linear; angular], `force_target` (N, applied by the
    tool), `force_axes` (per axis 0 = motion, 1 = force control; blends in between).

    The orientation is held facing down. `TrajectoryRetimer` re-times this plan
    by sampling `plan.sample(s(t))`.
    """

    def __init__(self, plan: TaskPlan) -> None:
        super().__init__()
        self.plan = plan
        self._cache_time = None
        self._cache: PlanSample | None = None
        zeros3 = np.zeros(3)
        self.DeclareVectorOutputPort("desired_pose", 6, self._output(
            lambda s: np.concatenate([s.position, FACING_DOWN_RPY])), prerequisites_of_calc={self.time_ticket()})
        self.DeclareVectorOutputPort("desired_velocity", 6, self._output(
            lambda s: np.concatenate([s.velocity, zeros3])), prerequisites_of_calc={self.time_ticket()})
        self.DeclareVectorOutputPort("desired_acceleration", 6, self._output(
            lambda s: np.concatenate([s.acceleration, zeros3])), prerequisites_of_calc={self.time_ticket()})
        self.DeclareVectorOutputPort("force_target", 3, self._output(lambda s: s.force),
                                     prerequisites_of_calc={self.time_ticket()})
        self.DeclareVectorOutputPort("force_axes", 3, self._output(lambda s: s.force_axes),
                                     prerequisites_of_calc={self.time_ticket()})

    def sample(self, t: float) -> PlanSample:
        if t != self._cache_time:           # five ports read the same sample each tick
            self._cache, self._cache_time = self.plan.sample(t), t
        return self._cache

    def _output(self, pick):
        def calc(context, output: BasicVector) -> None:
            output.SetFromVector(pick(self.sample(context.get_time())))
        return calc
