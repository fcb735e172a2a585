"""TaskPlanSource's table of the controller's ticks: the same bits as sampling the plan, read at
the times Drake's events really fall."""
from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_avic.closed_loop import build_closed_loop
from drake_avic.config import load_scenario
from drake_avic.core.motion.plan import TaskPlan
from drake_avic.io.resources import builtin_diagrams
from drake_avic.systems.state_outputs import SIGNALS_PORT
from drake_avic.systems.task_plan_source import TaskPlanSource
from drake_avic.systems.task_space_controller import control_tick_times

STACK = ["controller.kind=impedance", "mode_detection.enabled=false", "contact_handling.enabled=false"]


def _counting(source: TaskPlanSource) -> list[int]:
    """Counts the plan's samples `source` computes from now on."""
    calls, sample = [0], source.plan.sample_values

    def counted(t):
        calls[0] += 1
        return sample(t)
    source.plan.sample_values = counted
    return calls


def test_a_tick_reads_its_row_any_other_time_is_sampled_and_both_are_the_plans_own_bits():
    spec = load_scenario(builtin_diagrams()["multi_collision"]).plan
    plan = TaskPlan.from_scenario(spec)
    tabled, plain = TaskPlanSource(plan, control_period_s=1e-3), TaskPlanSource(TaskPlan.from_scenario(spec))
    ticks = control_tick_times(1e-3, plan.duration_s)
    off_grid = np.concatenate([ticks[1:200] + 1e-4, ticks[1:50] * (1 + 1e-15), [plan.duration_s + 2.0]])
    calls = _counting(tabled)
    contexts = [s.CreateDefaultContext() for s in (tabled, plain)]
    for times, computed in ((ticks, 0), (off_grid, off_grid.size)):
        before = calls[0]
        for t in times:
            values = []
            for source, context in zip((tabled, plain), contexts):
                context.SetTime(float(t))
                values.append(source.GetOutputPort(SIGNALS_PORT).Eval(context))
            np.testing.assert_array_equal(values[0], values[1])
        assert calls[0] - before == computed


def test_in_the_closed_loop_the_controllers_ticks_hit_the_table():
    """Drake's periodic events fall at offset + k·period exactly as `control_tick_times` has them:
    over 1 s of multi_collision (1001 ticks) the plan is sampled only for the few evaluations
    off the grid (measured 26: the loggers at the plant's steps that fall a rounding error from a
    tick), against once per tick without the table."""
    loop = build_closed_loop(load_scenario(builtin_diagrams()["multi_collision"], STACK))
    calls = _counting(loop.controls.plan_source)
    simulator = Simulator(loop.diagram)
    loop.set_initial_state(simulator.get_mutable_context())
    simulator.AdvanceTo(1.0)
    assert calls[0] < 100
