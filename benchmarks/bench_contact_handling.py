"""Benchmark contact handling (H4): what it adds per control tick, per trial and per contact.

1. Per tick, medians of `--calls` calls on the multi_collision plan with trial 2's schedule
   (learned from a simulated trial 1): the TrajectoryRetimer's sample cache entry (time map,
   chain rule, alpha, Kp*), the CollisionDetector's step on a replayed log (its memory copied in
   and out, as in the Context), and the ContactAnticipator's `anticipate`.
2. Per trial: building the schedule (`ContactLearner.start_trial`: windows + time map) and
   `after_contact` (the rebuild when a collision is felt).
3. The real-time factor of trials 1 and 2 of multi_collision with the whole framework
   (AVIC, modes, contact handling) against the same plan with contact handling off.

Timings are printed, never asserted on.
"""
from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from drake_avic.core.events.collision_detection import CollisionDetector
from drake_avic.io.resources import builtin_diagrams
from drake_avic.io.results import read_log
from drake_avic.runner import RunOptions, run_trials
from drake_avic.config import load_scenario
from drake_avic.closed_loop import build_closed_loop


def _us(fn, n: int) -> float:
    samples = []
    for k in range(n):
        t0 = time.perf_counter_ns()
        fn(k)
        samples.append((time.perf_counter_ns() - t0) / 1e3)
    return statistics.median(samples)


def main(calls: int = 2000) -> None:
    scenario = load_scenario(builtin_diagrams()["multi_collision"])
    out = Path(tempfile.mkdtemp())
    summary = run_trials(scenario, out, RunOptions(trials=2, progress=False))
    base = run_trials(load_scenario(builtin_diagrams()["multi_collision"], ["contact_handling.enabled=false"]),
                      out / "off", RunOptions(trials=1, progress=False))
    for t in summary["trials"]:
        print(f"multi_collision trial {t['trial']}: {t['duration_s']:.2f} s simulated task, "
              f"real-time factor {t['real_time_factor']:.2f}")
    print(f"contact handling off (nominal plan): real-time factor {base['trials'][0]['real_time_factor']:.2f}")

    station = build_closed_loop(scenario)
    learner = station.controls.anticipator.learner
    learner.import_state(json.loads((out / "learned_state.json").read_text())["contact_handling"])
    build = _us(lambda k: learner.start_trial(station.controls.plan), 20)
    schedule = learner.start_trial(station.controls.plan)
    retimer = station.controls.plan_source
    retimer_ctx = retimer.CreateDefaultContext()
    retimer.set_schedule(retimer_ctx, schedule)
    t_end = float(schedule.time_map.t_of_tau(station.controls.plan.duration_s))
    ts = np.linspace(0.0, t_end, calls)

    def sample(k: int) -> None:             # one retimed sample: the plan, alpha and the window
        retimer_ctx.SetTime(ts[k])
        retimer.GetOutputPort("transition_alpha").Eval(retimer_ctx)
    sample = _us(sample, calls)
    t_mid = 0.5 * (schedule.scheduled[0].t2 + schedule.scheduled[0].t3)
    rebuild = _us(lambda k: schedule.after_contact(t_mid), 50)
    log = read_log(out / "trial_2" / "log.npz")
    det = CollisionDetector()
    rows = list(zip(log["t"], log["tool_pose"][:, :3], log["tool_velocity"][:, :3], log["measured_force"]))
    detect = _us(lambda k: det.step(*rows[k % len(rows)]), min(calls, len(rows)))
    anticipator = station.controls.anticipator
    beliefs, memory = learner.belief_array(), anticipator.memory(anticipator.CreateDefaultContext())
    anticipate = _us(lambda k: anticipator.anticipate(beliefs, memory, log["tool_pose"][k, :3],
                                                      log["tool_velocity"][k, :3], 0.0, log["t"][k]),
                     min(calls, len(rows)))
    print(f"per tick: retimer sample + alpha + window {sample:.1f} µs, collision detector {detect:.1f} µs, "
          f"anticipator {anticipate:.1f} µs (medians of {calls})")
    print(f"per trial: schedule from the beliefs {build / 1e3:.1f} ms; per collision: after_contact "
          f"{rebuild / 1e3:.1f} ms")


if __name__ == "__main__":
    main()
