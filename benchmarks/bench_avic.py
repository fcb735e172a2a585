"""AVIC tick and real-time factor (issue: AVICController benchmark).

The AVIC tick is one call of `AVICLaw.compute`: the forward-model update
(IGMM partial_fit), the regression (GMR predict) and the control law. It is
timed two ways: around every call during a real closed-loop simulation of
`porridge` (the simulator's own work runs between the calls and evicts the
caches), and replayed back to back on the states captured in that run by a
fresh law that learns the same stream (the controller alone, as on a real arm,
where no simulator shares the core). The host's Drake machinery (Jacobians, Λ, ...) is
the same for every law and is measured by bench_station.py. Then the
real-time factor of `porridge` with `avic` and with `impedance`, one after
the other in this process. Prints numbers; asserts nothing.
"""
from __future__ import annotations

import argparse
import platform
import time
from importlib import metadata

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_avic.law_factory import make_control_law
from drake_avic.io.resources import builtin_diagrams
from drake_avic.config import load_scenario
from drake_avic.closed_loop import build_closed_loop


def simulate(kind: str, duration: float | None, tick_times: list | None = None,
             states: list | None = None) -> tuple[float, float, dict]:
    scenario = load_scenario(builtin_diagrams()["porridge"], [f"controller.kind={kind}"])
    station = build_closed_loop(scenario)
    law = station.controls.controller.law
    if tick_times is not None:
        compute = law.compute

        def timed(state, memory, learned):
            t0 = time.perf_counter_ns()
            out = compute(state, memory, learned)
            tick_times.append(time.perf_counter_ns() - t0)
            if states is not None:
                states.append(state)
            return out
        law.compute = timed               # instrumentation of this benchmark only
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    station.begin_trial(context)
    simulator.Initialize()
    end = duration or scenario.nominal_duration_s
    wall = time.perf_counter()
    simulator.AdvanceTo(end)
    wall = time.perf_counter() - wall
    controller = station.controls.controller
    models = controller.forward_models(controller.GetMyContextFromRoot(context)) if kind == "avic" else {}
    return end, wall, models


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, help="simulated seconds (default: the whole plan)")
    args = parser.parse_args()
    print(f"python {platform.python_version()}  drake {metadata.version('drake')}  "
          f"cpus {__import__('os').cpu_count()}")
    ticks: list[int] = []
    states: list = []
    sim_avic, wall_avic, models = simulate("avic", args.duration, ticks, states)
    replay = make_control_law(load_scenario(builtin_diagrams()["porridge"]).controller, "avic")
    memory, learned = replay.initial_memory(), replay.initial_learned()
    replayed = []
    for state in states:
        t0 = time.perf_counter_ns()
        _, memory, learned = replay.compute(state, memory, learned)
        replayed.append(time.perf_counter_ns() - t0)
    components = [m.n_components for m in models.values()]
    for name, ns in (("in closed-loop simulation", ticks), ("replayed, controller alone", replayed)):
        us = np.array(ns[100:]) / 1e3                    # skip the first model creations
        print(f"AVIC tick {name:27s}: median {np.median(us):6.1f} µs, p99 {np.percentile(us, 99):6.1f} µs "
              f"over {len(us)} ticks")
    print(f"components at the end: {components}")
    sim_imp, wall_imp, _ = simulate("impedance", args.duration)
    print(f"{'controller':12s} {'sim (s)':>8s} {'wall (s)':>9s} {'RTF':>6s}")
    for name, s, w in (("avic", sim_avic, wall_avic), ("impedance", sim_imp, wall_imp)):
        print(f"{name:12s} {s:8.2f} {w:9.2f} {s / w:6.2f}")
    print(f"avic / impedance wall-time ratio: {wall_avic / wall_imp:.2f}")


if __name__ == "__main__":
    main()
