"""Benchmark the closed loop against the plant alone, per built-in diagram and controller stack.

For each diagram, these variants are simulated for `--duration` seconds, interleaved
(A, B, C, … then again, `--repeats` rounds; medians reported), in one process:

* `plant`: the plant and scene graph alone (`build_station(..., sensing=False)`, no Python
  system), driven open loop by the joint torques the default stack logged on the same scene,
  through Drake's C++ `TrajectorySource` (zero-order hold): the same motion and contacts;
* `plant+1 python`, `plant+7 python`: the same with a chain of 1 or 7 minimal Python systems
  (`_PassThrough`: a periodic update that reads two ports and keeps the torque, a state
  output, so a tick of delay each: the source runs that many ticks ahead, and the final arm
  state printed beside shows the motion is the plant alone's to the bit) between the source
  and the plant; their wall time over the plant's, per tick and system, is what a Python
  LeafSystem costs the loop before it computes anything (the full stack has 7);
* `impedance`, `avic`: that controller, no mode detection, no contact handling;
* `avic+modes`: AVIC with mode detection;
* `full`: AVIC, mode detection and contact handling (diagrams with contacts to handle);
* `default`: the diagram as written, when it is none of the above.

Printed per variant: the real-time factor (simulated / wall time in `AdvanceTo`), the wall time
per simulated second relative to `plant`, and the cost per control tick of each Python
system: its update and output calculations, exclusive of the systems it evaluates (a
profile attributed to each LeafSystem class, from wrapping its `Calc*` methods; median and
p99 over ticks), and of all of them together. Then the resident memory of the process.
`--json FILE` writes the same numbers for `benchmarks/compare.py`. Timings are reported,
never asserted on.
"""
from __future__ import annotations

import argparse
import collections
import functools
import importlib.metadata
import inspect
import os
import platform
import resource
import statistics
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

import drake_avic.systems as systems_package
from drake_avic.closed_loop import build_closed_loop
from drake_avic.config import load_scenario
from drake_avic.io.resources import builtin_diagrams
from drake_avic.io.results import write_json
from drake_avic.resolved import resolve
from drake_avic.station import build_station

VARIANTS = {
    "impedance": ["controller.kind=impedance", "mode_detection.enabled=false", "contact_handling.enabled=false"],
    "avic": ["controller.kind=avic", "mode_detection.enabled=false", "contact_handling.enabled=false"],
    "avic+modes": ["controller.kind=avic", "mode_detection.enabled=true", "contact_handling.enabled=false"],
    "full": ["controller.kind=avic", "mode_detection.enabled=true", "contact_handling.enabled=true"],
}


#: Chains of minimal Python systems between the torque source and the plant (`_PassThrough`):
#: what any stack of that many Python systems costs before it computes anything.
FLOOR_CHAINS = (1, 7)


class SystemProfile:
    """Exclusive wall time of every `Calc*` method of the package's LeafSystem classes, per tick."""

    def __init__(self) -> None:
        self.ticks: dict[str, dict[float, float]] = {}
        self.enabled = False
        self._stack: list[float] = []       # time spent in callees of the frames below
        self.install()

    def start(self) -> None:
        self.ticks = collections.defaultdict(lambda: collections.defaultdict(float))
        self.enabled = True

    def stop(self) -> dict[str, dict[str, float]]:
        self.enabled = False
        return self.summary()

    def install(self) -> None:
        for module in _system_modules():
            for cls in vars(module).values():
                if inspect.isclass(cls) and cls.__module__ == module.__name__:
                    for name, fn in list(vars(cls).items()):
                        if name.startswith("Calc") and callable(fn):
                            setattr(cls, name, self._wrap(cls.__name__, fn))

    def _wrap(self, label: str, fn):
        @functools.wraps(fn)
        def timed(system, context, *args):
            if not self.enabled:
                return fn(system, context, *args)
            self._stack.append(0.0)
            start = time.perf_counter_ns()
            try:
                return fn(system, context, *args)
            finally:
                elapsed = time.perf_counter_ns() - start
                callees = self._stack.pop()
                if self._stack:
                    self._stack[-1] += elapsed
                self.ticks[label][round(context.get_time(), 6)] += (elapsed - callees) / 1e3
        return timed

    def summary(self) -> dict[str, dict[str, float]]:
        """Per system and for all together: median and p99 µs per tick."""
        out, total = {}, collections.defaultdict(float)
        for label, per_tick in self.ticks.items():
            values = np.array(list(per_tick.values()))
            out[label] = {"median_us": float(np.median(values)), "p99_us": float(np.percentile(values, 99))}
            for t, v in per_tick.items():
                total[t] += v
        if total:
            values = np.array(list(total.values()))
            out["all systems"] = {"median_us": float(np.median(values)), "p99_us": float(np.percentile(values, 99))}
        return out


def _system_modules():
    import importlib
    import pkgutil
    return [importlib.import_module(f"{systems_package.__name__}.{m.name}")
            for m in pkgutil.iter_modules(systems_package.__path__)]


def simulate_loop(scenario, duration: float, profile: SystemProfile | None = None):
    """(wall s in AdvanceTo, the loop's logs, the profile's summary or {}) of one closed-loop run."""
    loop = build_closed_loop(scenario)
    simulator = Simulator(loop.diagram)
    loop.begin_trial(simulator.get_mutable_context())
    simulator.Initialize()
    if profile is not None:
        profile.start()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    summary = profile.stop() if profile is not None else {}
    return wall, loop.logs(simulator.get_context()), summary


class _PassThrough(LeafSystem):
    """The least a Python control system does: at each tick read the robot state and a 7-vector,
    keep the vector as discrete state (starting at `initial`), publish it through a state output
    port (a delay of one tick, as every system of the stack)."""

    def __init__(self, period_s: float, initial: np.ndarray) -> None:
        super().__init__()
        self._state = self.DeclareVectorInputPort("robot_state", 14)
        self._torque = self.DeclareVectorInputPort("torque", 7)
        index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._tick)
        self.DeclareStateOutputPort("torque", index)

    def _tick(self, context, discrete_state) -> None:
        self._state.Eval(context)
        discrete_state.get_mutable_vector().SetFromVector(self._torque.Eval(context))


def simulate_plant(scenario, log: dict, duration: float, python_systems: int = 0) -> tuple[float, np.ndarray]:
    """(wall s in AdvanceTo, the arm's final state) of the plant alone replaying the logged joint
    torques, through a chain of `python_systems` minimal Python systems (`_PassThrough`) when > 0:
    the source then runs that many ticks ahead and the chain starts holding the first torques, so
    that the plant receives the same torque at the same step (the same motion, to the bit)."""
    period = 1.0 / scenario.controller.control_rate_hz
    k = python_systems
    # Breakpoints half a period before the ticks: a tick never falls on one (rounding would pick
    # either side), and the replay is the closed loop's motion to the bit.
    torques = PiecewisePolynomial.ZeroOrderHold(log["t"] - (k + 0.5) * period, log["joint_torques"].T)
    builder = DiagramBuilder()
    world = build_station(resolve(scenario), sensing=False)
    station = builder.AddSystem(world.diagram)
    torque = builder.AddSystem(TrajectorySource(torques)).get_output_port()
    for j in range(k):        # the j-th from the source delivers the logged torque of tick k - 1 - j first
        link = builder.AddSystem(_PassThrough(period, log["joint_torques"][k - 1 - j]))
        builder.Connect(station.GetOutputPort("iiwa.state_estimated"), link.GetInputPort("robot_state"))
        builder.Connect(torque, link.GetInputPort("torque"))
        torque = link.get_output_port()
    builder.Connect(torque, station.GetInputPort("iiwa.torque"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    world.set_initial_state(simulator.get_mutable_context())
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    station_context = station.GetMyContextFromRoot(simulator.get_context())
    return wall, station.GetOutputPort("iiwa.state_estimated").Eval(station_context)


def variants_of(path) -> dict[str, object]:
    """The scenario variants of one diagram (see the module docstring)."""
    default = load_scenario(path)
    out = {name: load_scenario(path, sets) for name, sets in VARIANTS.items()}
    if not default.contact_handling.enabled:
        del out["full"]
    as_written = {name: s for name, s in out.items() if s == default}
    if not as_written:
        out["default"] = default
    return out


def bench_diagram(path, duration: float, repeats: int, profile: SystemProfile) -> dict:
    variants = variants_of(path)
    default = load_scenario(path)
    duration = min(duration, default.nominal_duration_s)
    _, log, _ = simulate_loop(default, duration)
    walls: dict[str, list[float]] = collections.defaultdict(list)
    drift: dict[int, float] = {}        # a chain's final arm state against the plant alone's
    costs = {}
    for _ in range(repeats):
        wall, reference = simulate_plant(default, log, duration)
        walls["plant"].append(wall)
        for k in FLOOR_CHAINS:
            wall, final = simulate_plant(default, log, duration, k)
            walls[f"plant+{k} python"].append(wall)
            drift[k] = max(drift.get(k, 0.0), float(np.abs(final - reference).max()))
        for variant, scenario in variants.items():
            walls[variant].append(simulate_loop(scenario, duration)[0])
    for variant, scenario in variants.items():      # profiled apart: the wrappers' cost stays out of the RTFs
        costs[variant] = simulate_loop(scenario, duration, profile)[2]
    plant = statistics.median(walls["plant"])
    rows = {}
    ticks = duration * default.controller.control_rate_hz
    for variant, values in walls.items():
        wall = statistics.median(values)
        rows[variant] = {"real_time_factor": duration / wall, "ratio_to_plant": wall / plant,
                         "wall_s": wall, "systems": costs.get(variant, {})}
    for k in FLOOR_CHAINS:
        extra_us = (rows[f"plant+{k} python"]["wall_s"] - plant) / ticks / k * 1e6
        rows[f"plant+{k} python"]["systems"] = {"one minimal system": {"median_us": extra_us}}   # a wall-time share
        rows[f"plant+{k} python"]["final_state_difference"] = drift[k]
    return {"duration_s": duration, "variants": rows}


def print_diagram(name: str, result: dict) -> None:
    print(f"\n{name} ({result['duration_s']:.1f} s simulated)")
    print(f"  {'variant':<12} {'RTF':>6} {'÷ plant':>8}   µs per tick, median / p99")
    for variant, row in result["variants"].items():
        systems = row["systems"]
        if variant.startswith("plant+"):
            cells = (f"{systems['one minimal system']['median_us']:.1f} per system (wall time over the plant's; "
                     f"final state {row['final_state_difference']:.1g} from the plant alone's)")
        else:
            cells = ", ".join(f"{label} {v['median_us']:.0f}/{v['p99_us']:.0f}" for label, v in systems.items())
        print(f"  {variant:<12} {row['real_time_factor']:6.2f} {row['ratio_to_plant']:8.2f}   {cells}")


def cpu_model() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo; else what `platform` knows), for compare.py to
    note two runs on different models."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--diagrams", nargs="*", default=None, help="built-in diagram names (default: all)")
    parser.add_argument("--duration", type=float, default=4.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved rounds (medians)")
    parser.add_argument("--json", default=None, help="write the results to this file")
    args = parser.parse_args()

    load = os.getloadavg()
    header = {"python": platform.python_version(), "drake": importlib.metadata.version("drake"),
              "cpu": cpu_model(), "cpu_count": os.cpu_count(), "load_average": load, "repeats": args.repeats}
    print(" ".join(f"{k} {v}" for k, v in header.items()))
    diagrams = builtin_diagrams()
    profile = SystemProfile()
    results = {}
    for name in args.diagrams or sorted(diagrams):
        results[name] = bench_diagram(diagrams[name], args.duration, args.repeats, profile)
        print_diagram(name, results[name])
    header["max_rss_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    header["load_average_after"] = os.getloadavg()
    print(f"\nmax resident memory {header['max_rss_MiB']:.0f} MiB; load average before {load}, "
          f"after {header['load_average_after']}")
    if args.json:
        write_json(args.json, {"machine": header, "diagrams": results})


if __name__ == "__main__":
    main()
