"""benchmarks/bench_station.py measures against the plant alone replaying the loop's torques: the
replay, and the replay through a chain of minimal Python systems, must be the loop's motion."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from drake_avic.config import load_scenario
from drake_avic.io.resources import builtin_diagrams

_spec = importlib.util.spec_from_file_location(
    "bench_station", Path(__file__).parents[2] / "benchmarks" / "bench_station.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def test_the_plant_alone_and_through_a_chain_replay_the_loop_to_the_bit():
    scenario = load_scenario(builtin_diagrams()["multi_collision"])
    _, log, _ = bench.simulate_loop(scenario, 0.6)
    _, alone = bench.simulate_plant(scenario, log, 0.6)
    _, chained = bench.simulate_plant(scenario, log, 0.6, python_systems=3)
    np.testing.assert_array_equal(alone[:7], log["joint_positions"][-1])
    np.testing.assert_array_equal(chained, alone)
    assert np.abs(log["joint_positions"][-1] - log["joint_positions"][0]).max() > 1e-3   # it moved
