"""TaskPlanSource: the task plan P as output ports (time -> desired motion and force), in C++.

A Diagram of Drake's own systems: a `TrajectorySource` of the plan's samples at the
controller's ticks (`control_tick_times`), each held from half a period before its tick to half
a period after, and a `Demultiplexer` of that vector into the five ports. No Python runs in the
loop; a tick reads the plan's own bits, and any other time the nearest tick's sample (what the
controller sees, a zero-order hold).
"""
from __future__ import annotations

import numpy as np
from pydrake.math import BsplineBasis
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, TrajectorySource
from pydrake.trajectories import BsplineTrajectory

from drake_avic.core.motion.plan import PLAN_SAMPLE, TaskPlan, write_sample_values
from drake_avic.systems.state_outputs import SIGNALS_PORT
from drake_avic.systems.task_space_controller import control_tick_times


def held_samples(times: np.ndarray, samples: np.ndarray) -> BsplineTrajectory:
    """samples[i] from midway after times[i − 1] to midway before times[i + 1], the first and the
    last held before and after: a B-spline of order 1, whose value is a control point's own bits
    (de Boor's recursion is empty), about 250 bytes a sample."""
    period = times[-1] - times[-2]
    knots = np.concatenate([[times[0] - period], 0.5 * (times[1:] + times[:-1]), [times[-1] + period]])
    return BsplineTrajectory(BsplineBasis(1, knots), [row[:, None] for row in samples])


class TaskPlanSource(Diagram):
    """Outputs, world frame: `desired_pose` [x y z roll pitch yaw], `desired_velocity`
    and `desired_acceleration` [linear; angular], `force_target` (N, applied by the
    tool), `force_axes` (per axis 0 = motion, 1 = force control; blends in between), and
    `signals` (the five end to end, `signal_slices`).

    The orientation is held facing down. `TrajectoryRetimer` re-times this plan
    by sampling `plan.sample(s(t))`.

    Memory: none (a Diagram of Drake's `TrajectorySource` and `Demultiplexer`; no state, no
    parameters).

    .. pydrake_system::

        name: TaskPlanSource
        output_ports:
        - desired_pose
        - desired_velocity
        - desired_acceleration
        - force_target
        - force_axes
        - signals
    """

    def __init__(self, plan: TaskPlan, control_period_s: float = 1e-3) -> None:
        super().__init__()
        self.plan = plan
        self.signal_slices = dict(PLAN_SAMPLE.slices)
        ticks = control_tick_times(control_period_s, plan.duration_s)   # through the plan's end
        samples = np.empty((ticks.size, PLAN_SAMPLE.size))
        for t, row in zip(ticks, samples):
            write_sample_values(row, *plan.sample_values(t))
        builder = DiagramBuilder()
        table = builder.AddNamedSystem("plan_samples", TrajectorySource(held_samples(ticks, samples)))
        slices = list(PLAN_SAMPLE.slices.values())                      # in their order in the sample
        split = builder.AddNamedSystem("plan_split", Demultiplexer([sl.stop - sl.start for sl in slices]))
        builder.Connect(table.get_output_port(), split.get_input_port())
        for i, name in enumerate(PLAN_SAMPLE.slices):
            builder.ExportOutput(split.get_output_port(i), name)
        builder.ExportOutput(table.get_output_port(), SIGNALS_PORT)
        builder.BuildInto(self)
