"""TaskPlanSource: the plan's own bits at the controller's ticks, the nearest tick's sample at any
other time, and no Python system in the loop."""
from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_avic.closed_loop import build_closed_loop
from drake_avic.config import load_scenario
from drake_avic.core.motion.plan import PLAN_SAMPLE, TaskPlan, write_sample_values
from drake_avic.io.resources import builtin_diagrams
from drake_avic.systems.state_outputs import SIGNALS_PORT
from drake_avic.systems.task_plan_source import TaskPlanSource
from drake_avic.systems.task_space_controller import control_tick_times

STACK = ["controller.kind=impedance", "mode_detection.enabled=false", "contact_handling.enabled=false"]
PLAN = TaskPlan.from_scenario(load_scenario(builtin_diagrams()["multi_collision"]).plan)


def _sample(t: float) -> np.ndarray:
    out = np.empty(PLAN_SAMPLE.size)
    write_sample_values(out, *PLAN.sample_values(t))
    return out


def _nearest_ticks(times: np.ndarray) -> np.ndarray:
    ticks = control_tick_times(1e-3, PLAN.duration_s)
    return ticks[np.abs(times[:, None] - ticks[None]).argmin(axis=1)]


def test_ticks_read_the_plans_bits_and_other_times_the_nearest_ticks():
    source = TaskPlanSource(PLAN, control_period_s=1e-3)
    context, port = source.CreateDefaultContext(), source.GetOutputPort(SIGNALS_PORT)
    ticks = control_tick_times(1e-3, PLAN.duration_s)
    picked = ticks[::97]
    off_grid = np.concatenate([picked + 4e-4, picked - 4e-4, picked * (1 + 1e-15)])
    for times, rows in ((picked, picked), (off_grid, _nearest_ticks(off_grid)),
                        (np.array([-1.0, PLAN.duration_s + 5.0]), ticks[[0, -1]])):
        for t, row_time in zip(times, rows):
            context.SetTime(float(t))
            np.testing.assert_array_equal(port.Eval(context), _sample(row_time), err_msg=f"t = {t!r}")
    # past the plan's end it holds the plan's end, as the plan does
    np.testing.assert_array_equal(_sample(ticks[-1]), _sample(PLAN.duration_s + 5.0))
    # each of the five ports is its slice of the sample
    context.SetTime(float(ticks[2500]))
    for name, sl in PLAN_SAMPLE.slices.items():
        np.testing.assert_array_equal(source.GetOutputPort(name).Eval(context), _sample(ticks[2500])[sl])


def test_in_the_closed_loop_the_plan_is_drakes_systems_and_the_logs_hold_each_ticks_sample():
    loop = build_closed_loop(load_scenario(builtin_diagrams()["multi_collision"], STACK))
    plan_source = loop.controls.plan_source
    assert {type(s).__module__.split(".")[0] for s in plan_source.GetSystems()} == {"pydrake"}
    simulator = Simulator(loop.diagram)
    loop.begin_trial(simulator.get_mutable_context())
    simulator.AdvanceTo(1.0)
    log = loop.logs(simulator.get_context())
    logged = np.hstack([log[name] for name in PLAN_SAMPLE.slices])
    expected = np.array([_sample(t) for t in _nearest_ticks(log["t"])])
    assert logged.shape == (1001, PLAN_SAMPLE.size)
    np.testing.assert_array_equal(logged, expected)
