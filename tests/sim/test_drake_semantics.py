"""Drake semantics of the whole diagram (issue 11, "Done when"): outputs are pure functions of
the Context, a cloned Context re-runs bit for bit, and Monte-Carlo runs draw the sensor noise
through pydrake's RandomGenerator.

"""
from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import InitializeParams, MonteCarloSimulation, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_avic.closed_loop import ClosedLoop, build_closed_loop
from drake_avic.io.resources import builtin_diagrams
from drake_avic.config import load_scenario, parse_scenario
from drake_avic.core.force_fields import ForceFieldSpec
from drake_avic.resolved import resolve
from drake_avic.station import build_station

CLONE_AT_S, CLONE_END_S = 2.0, 4.0     # multi_collision: the slowed approach touches the table at 2.7 s
PURE_AT_S = 0.3


# ------------------------------------------------------------------ helpers
def _leaf_systems(diagram: Diagram) -> list[LeafSystem]:
    out = []
    for system in diagram.GetSystems():
        out.extend(_leaf_systems(system) if isinstance(system, Diagram) else [system])
    return out


def _is_drakes(obj) -> bool:
    return type(obj).__module__.startswith("pydrake")


def _snapshot(obj, memo: dict | None = None):
    """A picklable, bit-exact picture of a Python value (Drake-owned objects: by pickle or by type)."""
    memo = {} if memo is None else memo
    if obj is None or isinstance(obj, (bool, int, float, complex, str, bytes)):
        return obj
    if isinstance(obj, slice):
        return ("slice", obj.start, obj.stop, obj.step)
    if isinstance(obj, (np.ndarray, np.generic)):
        a = np.asarray(obj)
        return ("ndarray", a.dtype.str, a.shape, a.tobytes() if a.dtype != object else
                tuple(_snapshot(v, memo) for v in a.ravel()))
    if id(obj) in memo:                                   # a cycle, or an object seen before
        return ("seen", memo[id(obj)][0])
    memo[id(obj)] = len(memo), obj                        # kept alive: no id is reused
    if isinstance(obj, (list, tuple)):
        return (type(obj).__name__, tuple(_snapshot(v, memo) for v in obj))
    if isinstance(obj, dict):                             # pybind11's keep-alive bookkeeping is Drake's
        return ("dict", tuple((repr(k), _snapshot(v, memo)) for k, v in obj.items()
                              if not str(k).startswith("_pydrake_internal")))
    if isinstance(obj, (set, frozenset)):
        return ("set", tuple(sorted(repr(v) for v in obj)))
    if callable(obj) and not hasattr(obj, "__dict__") or isinstance(obj, type):
        return ("callable", getattr(obj, "__qualname__", repr(obj)))
    if hasattr(obj, "get_coeffs"):                        # Drake's spatial vectors
        return ("coeffs", _snapshot(obj.get_coeffs(), memo))
    if hasattr(obj, "GetAsMatrix4"):
        return ("transform", _snapshot(obj.GetAsMatrix4(), memo))
    if _is_drakes(obj):
        try:
            return ("drake", type(obj).__name__, pickle.dumps(obj))
        except Exception:                                 # not picklable: Drake's own, skipped
            return ("drake", type(obj).__name__)
    fields = dict(vars(obj)) if hasattr(obj, "__dict__") else {}
    for name in getattr(type(obj), "__slots__", ()):
        if hasattr(obj, name):
            fields[name] = getattr(obj, name)
    return (type(obj).__qualname__, _snapshot(fields, memo))


def _output_values(system: LeafSystem, context) -> list:
    """Every output port computed afresh (CalcOutput bypasses the output caches)."""
    output = system.AllocateOutput()
    system.CalcOutput(context, output)
    values = []
    for i in range(system.num_output_ports()):
        vector = output.get_vector_data(i) if system.get_output_port(i).get_data_type().name == "kVectorValued" \
            else None
        values.append(_snapshot(vector.CopyToVector() if vector is not None
                                else output.get_data(i).get_value()))
    return values


def _simulate(station: ClosedLoop, end_s: float, trial: int = 1) -> Simulator:
    simulator = Simulator(station.diagram)
    station.begin_trial(simulator.get_mutable_context(), trial)
    simulator.Initialize()
    simulator.AdvanceTo(end_s)
    return simulator


def _builtin(name: str, overrides=()):
    return load_scenario(builtin_diagrams()[name], overrides)


# ------------------------------------------------------------------ (a) pure outputs
PURE_DIAGRAMS = {"multi_collision": (), "porridge": ("sensor.force_noise_std=0.5",)}
PURE_CASES = [
    ("multi_collision", "plan", None),
    ("multi_collision", "wrench_sensor", None),
    ("multi_collision", "controller", None),
    ("multi_collision", "mode_detector", None),
    ("multi_collision", "collision_detector", None),
    ("multi_collision", "contact_anticipator", None),
    ("multi_collision", "force_conditioner", None),
    ("multi_collision", "Drake's systems", None),
    ("porridge", "force_field", None),
    ("porridge", "wrench_sensor", None),
    ("porridge", "controller", None),
    ("porridge", "Drake's systems", None),
]


@pytest.fixture(scope="module")
def advanced():
    """name -> (station, context) of each PURE_DIAGRAMS scenario, simulated PURE_AT_S."""
    out = {}
    for name, overrides in PURE_DIAGRAMS.items():
        station = build_closed_loop(_builtin(name, overrides))
        out[name] = station, _simulate(station, PURE_AT_S).get_context()
    return out


def test_every_leaf_system_is_covered_by_the_pure_output_cases(advanced):
    for name, (station, _) in advanced.items():
        ours = {s.get_name() for s in _leaf_systems(station.diagram) if not _is_drakes(s)}
        assert ours == {system for diagram, system, _ in PURE_CASES
                        if diagram == name and system != "Drake's systems"}


@pytest.mark.parametrize("diagram, name", [
    pytest.param(d, n, marks=m or (), id=f"{d}-{n}") for d, n, m in PURE_CASES])
def test_outputs_are_pure_functions_of_the_context(advanced, diagram, name):
    """Each output twice on the same Context, with an evaluation on another (earlier) one between:
    the same values, and no attribute written (a memo cache would be)."""
    station, root = advanced[diagram]
    other_root = root.Clone()
    other_root.SetTime(0.5 * root.get_time())
    systems = [s for s in _leaf_systems(station.diagram)
               if (_is_drakes(s) if name == "Drake's systems" else s.get_name() == name)]
    assert systems
    for system in systems:
        context = system.GetMyContextFromRoot(root)
        before = pickle.dumps(_snapshot(vars(system)))
        values = []
        for on in (context, system.GetMyContextFromRoot(other_root), context):
            values.append(pickle.dumps(_output_values(system, on)))
            assert pickle.dumps(_snapshot(vars(system))) == before, \
                f"{system.get_name()}: evaluating its outputs changed its attributes"
        assert values[0] == values[2], f"{system.get_name()}: outputs differ"


# ------------------------------------------------------------------ (b) clone determinism
def _after(station: ClosedLoop, context, start_s: float) -> dict[str, np.ndarray]:
    log = station.logs(context)
    keep = log["t"] > start_s
    return {k: v[keep] for k, v in log.items()}


def _rerun_from_clone(diagram: Diagram, simulator: Simulator, end_s: float):
    """(the run continued to end_s, a new Simulator on a clone of its Context advanced to end_s)."""
    clone = simulator.get_context().Clone()
    simulator.AdvanceTo(end_s)
    again = Simulator(diagram, clone)
    again.Initialize(InitializeParams(suppress_initialization_events=True))
    again.AdvanceTo(end_s)
    return simulator.get_context(), again.get_context()


def _max_difference(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> float:
    assert a.keys() == b.keys() and all(a[k].shape == b[k].shape for k in a)
    return max(float(np.abs(a[k] - b[k]).max(initial=0.0)) for k in a)


@pytest.fixture(scope="module")
def multi_collision_clone():
    """The full framework's multi_collision run to CLONE_END_S: (scenario, station, continued, re-run)."""
    scenario = _builtin("multi_collision")
    station = build_closed_loop(scenario)
    simulator = _simulate(station, CLONE_AT_S)
    continued, rerun = _rerun_from_clone(station.diagram, simulator, CLONE_END_S)
    return scenario, station, continued, rerun


def test_a_cloned_context_of_the_full_framework_reruns_bit_for_bit(multi_collision_clone):
    _, station, continued, rerun = multi_collision_clone
    plant = station.station.plant
    x = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(continued))
    x_again = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(rerun))
    assert np.abs(x - x_again).max() == 0.0
    assert _max_difference(_after(station, continued, CLONE_AT_S), _after(station, rerun, CLONE_AT_S)) == 0.0


def _world(scenario, torques: PiecewisePolynomial, with_sensor: bool):
    """The station (the world alone: plant, scene, sensor) driven open loop by `torques` on its
    `iiwa.torque` port; with_sensor: a noisy, filtered sensor (on its RandomSource) and a
    viscous force field; the arm's state and the measured wrench logged."""
    if with_sensor:
        sensor = dataclasses.replace(scenario.sensor, force_noise_std=0.5, torque_noise_std=0.05, cutoff_hz=50.0)
        field = ForceFieldSpec(damping_start_N_s_m=2.0, damping_end_N_s_m=4.0)
        scenario = dataclasses.replace(scenario, sensor=sensor, force_field=field)
    builder = DiagramBuilder()
    world = build_station(resolve(scenario))
    station = builder.AddSystem(world.diagram)
    source = builder.AddSystem(TrajectorySource(torques))
    builder.Connect(source.get_output_port(), station.GetInputPort("iiwa.torque"))
    logs = [LogVectorOutput(station.GetOutputPort(name), builder, scenario.time_step)
            for name in ("iiwa.state_estimated", "tool.wrench_measured")]
    return builder.Build(), world, logs


@pytest.mark.parametrize("with_sensor", [False, True], ids=["bare plant", "plant, noisy sensor, force field"])
def test_a_cloned_context_of_the_world_reruns_bit_for_bit(multi_collision_clone, with_sensor):
    """The plant on the station's scene, replaying the station's joint torques (zero-order hold),
    re-runs from a clone with a difference of exactly 0; so does the sensor with its noise."""
    scenario, station, continued, _ = multi_collision_clone
    log = station.logs(continued)
    torques = PiecewisePolynomial.ZeroOrderHold(log["t"], log["joint_torques"].T)
    diagram, world, loggers = _world(scenario, torques, with_sensor)
    assert (world.sensor_noise is not None) == with_sensor
    plant, iiwa = world.plant, world.iiwa
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    world.set_initial_state(context, trial=3)
    plant_context = plant.GetMyContextFromRoot(context)
    simulator.Initialize()
    simulator.AdvanceTo(CLONE_AT_S)
    if not with_sensor:                                   # the same scene and torques: the station's run
        at = np.flatnonzero(log["t"] == CLONE_AT_S)
        assert np.array_equal(plant.GetPositions(plant_context, iiwa), log["joint_positions"][at[0]])
    continued_world, rerun_world = _rerun_from_clone(diagram, simulator, CLONE_END_S)
    if not with_sensor:                                   # the replayed arm touched down on the table meanwhile
        results = plant.get_contact_results_output_port().Eval(plant.GetMyContextFromRoot(continued_world))
        assert results.num_hydroelastic_contacts() >= 1
    x = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(continued_world))
    x_again = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(rerun_world))
    assert np.abs(x - x_again).max() == 0.0
    for logger in loggers:
        a, b = logger.FindLog(continued_world), logger.FindLog(rerun_world)
        keep_a, keep_b = a.sample_times() > CLONE_AT_S, b.sample_times() > CLONE_AT_S
        assert keep_a.sum() == keep_b.sum() > 0.9 * (CLONE_END_S - CLONE_AT_S) / scenario.time_step
        assert np.array_equal(a.data()[:, keep_a], b.data()[:, keep_b])


# ------------------------------------------------------------------ (c) Monte Carlo
PRESS = """
name: press_noisy
sensor: {force_noise_std: 0.5, torque_noise_std: 0.05}
plan:
  start: [0.6, 0.0, 0.35]
  segments:
    - {to: [0.6, 0.0, 0.30], duration: 0.3}
controller: {kind: impedance}
"""
MONTE_CARLO_S = 0.1


def _monte_carlo(seed: int, samples: int = 2) -> list[float]:
    """Measured force summed over a short noisy run, per sample; a new station per sample, as a sweep would."""
    stations = []

    def make_simulator(generator: RandomGenerator) -> Simulator:
        stations.append(build_closed_loop(parse_scenario(PRESS, "<test>")))
        return Simulator(stations[-1].diagram)

    def output(system, context) -> float:
        station = next(s for s in stations if s.diagram is system)
        return float(station.logs(context)["measured_force"].sum())

    results = MonteCarloSimulation(make_simulator, output, MONTE_CARLO_S, samples, RandomGenerator(seed))
    return [r.output for r in results]


def test_monte_carlo_draws_the_sensor_noise_through_its_random_generator():
    first, again, other = _monte_carlo(1), _monte_carlo(1), _monte_carlo(2)
    assert first == again                                 # the same generator seed, the same runs
    assert first[0] != first[1]                           # each sample its own noise stream
    assert set(first).isdisjoint(other)                   # another seed, other streams


def _measured_force(text: str, trial: int) -> np.ndarray:
    station = build_closed_loop(parse_scenario(text, "<test>"))      # new, as a trial's controller memory is
    context = _simulate(station, MONTE_CARLO_S, trial).get_context()
    return station.logs(context)["measured_force"]


def test_each_trial_has_its_own_noise_stream_set_in_its_context():
    trial_1 = _measured_force(PRESS, 1)
    assert np.array_equal(trial_1, _measured_force(PRESS, 1))
    assert not np.array_equal(trial_1, _measured_force(PRESS, 2))
    quiet = PRESS.replace("force_noise_std: 0.5, torque_noise_std: 0.05", "force_noise_std: 0.0")
    assert build_station(resolve(parse_scenario(quiet, "<test>"))).sensor_noise is None
    assert np.array_equal(_measured_force(quiet, 1), _measured_force(quiet, 2))   # the noise is what differs
