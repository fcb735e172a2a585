"""Benchmark the station: real-time factor, controller tick, plant step, sensor sample.

What is measured, and how:

1. Real-time factor: a fresh station (`controller.kind: impedance`, default
   loggers on) is built, initialised and simulated for `--duration` seconds;
   RTF = simulated time / wall time spent inside `Simulator.AdvanceTo`.
   Building (`build_station`) and initialisation (Simulator + initial state +
   `Initialize`) are timed separately. With `--repeats`, medians are reported.
   The run is advanced in pieces, pausing at a few snapshot times (mid-segment
   of the plan, and the end) to `Clone()` the root context; pausing on the
   1 ms grid does not change the trajectory and the cloning is not timed.

2. Controller tick: at each snapshot, `TaskSpaceController.CalcControl` is
   called `--calls` times on the snapshot's controller context with a freshly
   allocated discrete state, `perf_counter_ns` around each call. Its input
   ports stay cached between calls, so this is the controller's own cost
   (its internal plant context is rewritten, hence recomputed, every call).
   The law's force integral advances across calls; that is harmless here.

3. Plant step: the plant has sampled output ports, so its step is a periodic
   *unrestricted* update (`EvalUniquePeriodicDiscreteUpdate` raises); the same
   step is exposed as a forced event, `plant.CalcForcedUnrestrictedUpdate`,
   written into a scratch State (it reproduces the Simulator's next step).
   To defeat the cache, the arm's positions are rewritten (alternating a
   1e-9 rad offset) before every timed call, so geometry queries, contact and
   the SAP solve are redone. A cached call is timed too ("cached" column) to
   show the timed calls are real work.

4. Wrench sensor: `WrenchSensor.CalcSample` at each snapshot, like 2 (its
   plant inputs stay cached: the sensor's own Newton-Euler cost only).

Timings are reported, never asserted on.
"""
from __future__ import annotations

import argparse
import importlib.metadata
import os
import platform
import statistics
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_avic.io.resources import builtin_diagrams
from drake_avic.config import load_scenario
from drake_avic.closed_loop import build_closed_loop


def drake_version() -> str:
    import pydrake
    return getattr(pydrake, "__version__", None) or importlib.metadata.version("drake")


def time_calls(fn, n: int, before=None) -> np.ndarray:
    """Wall time (µs) of each of n calls of fn(); before(k) runs untimed ahead of call k."""
    out = np.empty(n)
    for k in range(n):
        if before is not None:
            before(k)
        t0 = time.perf_counter_ns()
        fn()
        out[k] = (time.perf_counter_ns() - t0) / 1e3
    return out


def snapshot_times(plan, duration: float) -> list[float]:
    """Mid-points of the plan's segments that fall in the run, and the run's end (1 ms grid)."""
    mids = [round(s + 0.5 * d, 3) for s, d in zip(plan.start_times, plan.durations)]
    return [t for t in mids if t < duration] + [duration]


def run_once(scenario, duration: float | None):
    """Build and simulate; returns (station, build_s, init_s, sim_s, duration, {t: root context clone})."""
    t0 = time.perf_counter()
    station = build_closed_loop(scenario, controller_kind="impedance")
    t1 = time.perf_counter()
    sim = Simulator(station.diagram)
    station.set_initial_state(sim.get_mutable_context())
    sim.Initialize()
    t2 = time.perf_counter()
    duration = station.controls.plan.duration_s if duration is None else duration
    sim_s, snaps = 0.0, {}
    for t in snapshot_times(station.controls.plan, duration):
        a = time.perf_counter()
        sim.AdvanceTo(t)
        sim_s += time.perf_counter() - a
        snaps[t] = sim.get_context().Clone()
    return station, t1 - t0, t2 - t1, sim_s, duration, snaps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(builtin_diagrams()["sliding_surfaces"]))
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: whole plan)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--calls", type=int, default=2000, help="timed calls per snapshot state")
    args = ap.parse_args()

    print(f"python {platform.python_version()}  drake {drake_version()}  cpu_count {os.cpu_count()}"
          f"  ({platform.machine()}, {platform.system()})")
    print(f"scenario {args.scenario}  repeats {args.repeats}  calls/state {args.calls}")

    scenario = load_scenario(args.scenario)
    runs = [run_once(scenario, args.duration) for _ in range(args.repeats)]
    station, _, _, _, duration, snaps = runs[-1]
    build = statistics.median(r[1] for r in runs)
    init = statistics.median(r[2] for r in runs)
    sim_s = statistics.median(r[3] for r in runs)
    print()
    print(f"{'build (s)':>10} {'init (s)':>9} {'sim time (s)':>13} {'wall (s)':>9} {'RTF':>7}")
    print(f"{build:10.2f} {init:9.2f} {duration:13.3f} {sim_s:9.2f} {duration / sim_s:7.3f}")

    plant, iiwa, ctrl, sensor = station.station.plant, station.station.iiwa, station.controls.controller, station.station.sensor
    scratch = plant.CreateDefaultContext()              # owns the State the plant step writes
    scratch_state = scratch.get_mutable_state()
    print()
    print(f"{'t (s)':>7} {'contact':>8} | {'ctrl med':>8} {'p99':>7} | {'plant med':>9} {'p99':>7}"
          f" {'cached':>6} | {'ratio':>5} | {'sensor med':>10}   (µs)")
    all_ctrl, all_plant, all_sensor = [], [], []
    for t, root in snaps.items():
        c_ctx = ctrl.GetMyContextFromRoot(root)
        xd = ctrl.AllocateDiscreteVariables()
        tc = time_calls(lambda: ctrl.CalcControl(c_ctx, xd), args.calls)

        p_ctx = plant.GetMyMutableContextFromRoot(root)
        contact = plant.get_contact_results_output_port().Eval(p_ctx).num_hydroelastic_contacts() > 0
        q = plant.GetPositions(p_ctx, iiwa).copy()
        step = lambda: plant.CalcForcedUnrestrictedUpdate(p_ctx, scratch_state)
        tp = time_calls(step, args.calls, before=lambda k: plant.SetPositions(p_ctx, iiwa, q + 1e-9 * (k % 2)))
        plant.SetPositions(p_ctx, iiwa, q)
        step()
        cached = time_calls(step, 200)

        s_ctx = sensor.GetMyContextFromRoot(root)
        sd = sensor.AllocateDiscreteVariables()
        ts = time_calls(lambda: sensor.CalcSample(s_ctx, sd), args.calls)

        all_ctrl.append(tc)
        all_plant.append(tp)
        all_sensor.append(ts)
        print(f"{t:7.3f} {'yes' if contact else 'no':>8} | {np.median(tc):8.1f} {np.percentile(tc, 99):7.1f}"
              f" | {np.median(tp):9.1f} {np.percentile(tp, 99):7.1f} {np.median(cached):6.1f}"
              f" | {np.median(tc) / np.median(tp):5.2f} | {np.median(ts):10.1f}")
    tc, tp, ts = (np.concatenate(a) for a in (all_ctrl, all_plant, all_sensor))
    print(f"{'all':>7} {'':>8} | {np.median(tc):8.1f} {np.percentile(tc, 99):7.1f}"
          f" | {np.median(tp):9.1f} {np.percentile(tp, 99):7.1f} {'':>6}"
          f" | {np.median(tc) / np.median(tp):5.2f} | {np.median(ts):10.1f}")


if __name__ == "__main__":
    main()
