"""Drake semantics of the whole diagram (issue 11, "Done when"): outputs are pure functions of
the Context, a cloned Context re-runs bit for bit, and Monte-Carlo runs draw the sensor noise
through pydrake's RandomGenerator.

"""
from __future__ import annotations

import dataclasses
import pickle
import re
import sys
import threading

import drake
import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import FramePoseVector, GeometryConfigurationVector, QueryObject
from pydrake.multibody.plant import ContactResults, ExternallyAppliedSpatialForce
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import InitializeParams, MonteCarloSimulation, Simulator
from pydrake.multibody.tree import BodyIndex, Frame, FrameIndex, JointIndex, MultibodyForces
from pydrake.systems.framework import (
    AbstractParameterIndex, AbstractStateIndex, CacheEntry, CacheIndex, Context, Diagram, DiagramBuilder,
    DiscreteStateIndex, InputPort, InputPortIndex, LeafSystem, NumericParameterIndex, OutputPort, OutputPortIndex,
    System)
from pydrake.systems.lcm import _Serializer_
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


def _value_of(value: AbstractValue):
    """The Python value an AbstractValue holds. A C++ LCM message (a subscriber's or a sender's
    with the C++ serializer) has no Python value: its bytes, from that serializer. Another type
    pydrake binds no Python value for: its name."""
    try:
        return value.get_value()
    except RuntimeError as exc:                           # "... is not known to Python ..."
        if "not known to Python" not in str(exc):
            raise
        cpp_type = str(exc).split("`")[1]
        message = re.fullmatch(r"drake::Value<drake::(lcmt_\w+)>", cpp_type)
        if message is None:
            return ("unbound in pydrake", cpp_type)
        return ("lcm", message[1], _Serializer_[getattr(drake, message[1])]().Serialize(value))


def _context_snapshot(context: Context, memo: dict):
    """A Context by everything it holds: time, accuracy, the states (continuous, each discrete
    group, each abstract) and the parameters (numeric groups, abstract). Its cache is a function
    of these and is left out. A MultibodyPlant's two abstract parameters of constraint status
    (`ConstraintActiveStatusMap`) have no Python type: they are recorded by type (`_value_of`);
    only `plant.SetConstraintActiveStatus` writes them, which no code of ours calls. Fixed input
    values are not readable from Python either (none is fixed on a scratch Context)."""
    abstract_states = [_value_of(context.get_abstract_state(i)) for i in range(context.num_abstract_states())]
    abstract_parameters = [_value_of(context.get_abstract_parameter(i))
                           for i in range(context.num_abstract_parameters())]
    return ("Context", context.get_time(), context.get_accuracy(),
            _snapshot(context.get_continuous_state_vector().CopyToVector(), memo),
            tuple(_snapshot(context.get_discrete_state(i).value(), memo)
                  for i in range(context.num_discrete_state_groups())),
            _snapshot(abstract_states, memo),
            tuple(_snapshot(context.get_numeric_parameter(i).get_value(), memo)
                  for i in range(context.num_numeric_parameter_groups())),
            _snapshot(abstract_parameters, memo))


def _drake_snapshot(obj, memo: dict):
    """A Drake object by its state, or by what identifies it when its state lives elsewhere;
    TypeError for a kind not listed here (add it, with its reason, rather than skip it)."""
    if isinstance(obj, Context):
        return _context_snapshot(obj, memo)
    if isinstance(obj, System):
        # By identity: a System keeps its state in its Contexts, and its structure is fixed once
        # it is built (a MultibodyPlant once finalized).
        return ("System", type(obj).__name__, id(obj))
    if isinstance(obj, Frame):
        # A finalized plant's frame: its pose in its body is a parameter, in the plant's Contexts.
        return ("Frame", obj.name(), int(obj.index()), int(obj.body().index()))
    if isinstance(obj, (InputPort, OutputPort)):
        # Fixed when declared; the values are the Context's.
        return ("Port", type(obj).__name__, obj.get_name(), int(obj.get_index()), id(obj.get_system()))
    if isinstance(obj, CacheEntry):
        # Fixed when declared; the values are the Context's.
        return ("CacheEntry", obj.description(), int(obj.cache_index()))
    if isinstance(obj, MultibodyForces):
        # pydrake reads the generalized forces only; the body forces have no accessor.
        return ("MultibodyForces", obj.num_bodies(), _snapshot(obj.generalized_forces(), memo))
    if isinstance(obj, _INDICES):
        return ("index", type(obj).__name__, int(obj))
    # Output values of Drake's systems:
    if isinstance(obj, (FramePoseVector, GeometryConfigurationVector)):
        return (type(obj).__name__, tuple((i.get_value(), _snapshot(obj.value(i), memo))
                                          for i in sorted(obj.ids(), key=lambda i: i.get_value())))
    if isinstance(obj, QueryObject):
        # Holds no value of its own: it answers from the SceneGraph's Context and its pose input
        # (the plant's `geometry_pose`, compared as the plant's output).
        return ("QueryObject",)
    if isinstance(obj, ContactResults):
        # The hydroelastic surfaces by their bodies' geometries, size, area and centroid, not mesh
        # by mesh; the deformable contacts (none: no deformable body) by their count.
        return ("ContactResults", id(obj.plant()), tuple(
            (int(c.bodyA_index()), int(c.bodyB_index()), _snapshot(c.contact_force(), memo),
             _snapshot(c.contact_point(), memo), c.separation_speed(), c.slip_speed())
            for c in map(obj.point_pair_contact_info, range(obj.num_point_pair_contacts()))), tuple(
            (_snapshot(c.F_Ac_W(), memo), c.contact_surface().id_M().get_value(),
             c.contact_surface().id_N().get_value(), c.contact_surface().num_faces(),
             c.contact_surface().num_vertices(), c.contact_surface().total_area(),
             _snapshot(c.contact_surface().centroid(), memo))
            for c in map(obj.hydroelastic_contact_info, range(obj.num_hydroelastic_contacts()))),
            obj.num_deformable_contacts())
    if isinstance(obj, ExternallyAppliedSpatialForce):
        return ("ExternallyAppliedSpatialForce", int(obj.body_index), _snapshot(obj.p_BoBq_B, memo),
                _snapshot(obj.F_Bq_W, memo))
    try:
        return ("pickled", type(obj).__name__, pickle.dumps(obj))
    except Exception:
        raise TypeError(f"_snapshot: no faithful picture of a {type(obj).__module__}.{type(obj).__qualname__} "
                        "(add one to _drake_snapshot)") from None


_INDICES = (BodyIndex, FrameIndex, JointIndex, DiscreteStateIndex, AbstractStateIndex, NumericParameterIndex,
            AbstractParameterIndex, InputPortIndex, OutputPortIndex, CacheIndex)


def _snapshot(obj, memo: dict | None = None):
    """A picklable, bit-exact picture of a Python value, Drake's objects included (`_drake_snapshot`)."""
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
        return _drake_snapshot(obj, memo)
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
        values.append(_snapshot(vector.CopyToVector() if vector is not None else _value_of(output.get_data(i))))
    return values


def _started(station: ClosedLoop, trial: int = 1) -> Simulator:
    simulator = Simulator(station.diagram)
    station.begin_trial(simulator.get_mutable_context(), trial)
    simulator.Initialize()
    return simulator


def _simulate(station: ClosedLoop, end_s: float, trial: int = 1) -> Simulator:
    simulator = _started(station, trial)
    simulator.AdvanceTo(end_s)
    return simulator


def _builtin(name: str, overrides=()):
    return load_scenario(builtin_diagrams()[name], overrides)


# ------------------------------------------------------------------ (a) pure outputs and updates
PURE_DIAGRAMS = {"multi_collision": (), "porridge": ("sensor.force_noise_std=0.5",)}
# The real arm's path (hardware.py) against the simulated arm, with the wrench from a force-torque
# sensor over LCM and the status stream cut long after the run: every system of that path.
LCM_OVERRIDES = ("sensor.lcm_channel=FT_SENSOR",)
LCM_STATUS_CUT_S = 10.0
LCM_AT_S = 0.1              # the LCM loop is slow to simulate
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
    ("lcm", "controller", None),
    ("lcm", "torque_safety", None),
    ("lcm", "tool_wrench_estimator", None),
    ("lcm", "ft_receiver", None),
    ("lcm", "ft_sender", None),
    ("lcm", "status_freeze", None),
    ("lcm", "wrench_sensor", None),
    ("lcm", "Drake's systems", None),
]


def _lcm_loop():
    """The sliding_surfaces scenario over LCM against the simulated arm (one process, memq://)."""
    from pydrake.lcm import DrakeLcm

    from drake_avic.hardware import build_lcm_closed_loop
    from drake_avic.io.resources import resolve_scenario_path

    path = resolve_scenario_path("sliding_surfaces")
    scenario = parse_scenario(path.read_text(), str(path), list(LCM_OVERRIDES))
    return build_lcm_closed_loop(scenario, DrakeLcm("memq://"), sim_robot=True, status_cut_s=LCM_STATUS_CUT_S)


def _advanced_twice(simulator: Simulator, end_s: float):
    """(the root Context at end_s, a clone of it at end_s / 2)."""
    simulator.AdvanceTo(0.5 * end_s)
    earlier = simulator.get_context().Clone()
    simulator.AdvanceTo(end_s)
    return simulator.get_context(), earlier


@pytest.fixture(scope="module")
def advanced():
    """name -> (diagram, root context, an earlier root context, its ClosedLoop) of each PURE_DIAGRAMS
    scenario simulated PURE_AT_S, and "lcm" -> the same of the LCM path (its LcmLoop), LCM_AT_S."""
    out = {}
    for name, overrides in PURE_DIAGRAMS.items():
        station = build_closed_loop(_builtin(name, overrides))
        out[name] = (station.diagram, *_advanced_twice(_started(station), PURE_AT_S), station)
    loop = _lcm_loop()
    simulator = Simulator(loop.diagram)
    loop.set_initial_state(simulator.get_mutable_context())
    simulator.Initialize()
    out["lcm"] = (loop.diagram, *_advanced_twice(simulator, LCM_AT_S), loop)
    return out


def _systems(diagram: Diagram, name: str) -> list[LeafSystem]:
    systems = [s for s in _leaf_systems(diagram)
               if (_is_drakes(s) if name == "Drake's systems" else s.get_name() == name)]
    assert systems
    return systems


def test_every_leaf_system_is_covered_by_the_pure_output_cases(advanced):
    for name, (diagram, *_) in advanced.items():
        ours = {s.get_name() for s in _leaf_systems(diagram) if not _is_drakes(s)}
        assert ours == {system for d, system, _ in PURE_CASES if d == name and system != "Drake's systems"}


@pytest.mark.parametrize("diagram, name", [
    pytest.param(d, n, marks=m or (), id=f"{d}-{n}") for d, n, m in PURE_CASES])
def test_outputs_are_pure_functions_of_the_context(advanced, diagram, name):
    """Each output twice on the same Context, with an evaluation on an earlier one between: the
    same values, and no attribute written (a memo cache would be, or a scratch Context kept on
    the system: the earlier Context has other positions)."""
    system_diagram, root, earlier_root, _ = advanced[diagram]
    for system in _systems(system_diagram, name):
        context = system.GetMyContextFromRoot(root)
        before = pickle.dumps(_snapshot(vars(system)))
        values = []
        for on in (context, system.GetMyContextFromRoot(earlier_root), context):
            values.append(pickle.dumps(_output_values(system, on)))
            assert pickle.dumps(_snapshot(vars(system))) == before, \
                f"{system.get_name()}: evaluating its outputs changed its attributes"
        assert values[0] == values[2], f"{system.get_name()}: outputs differ"
        assert values[0] != values[1] or name != "controller", "the earlier Context is not another one"


def _periodic_update(system: LeafSystem, context) -> list[bytes]:
    """The system's periodic discrete update of `context`, computed afresh (its cache marked out of
    date first), as the bytes of each group."""
    context.SetAllCacheEntriesOutOfDate()
    update = system.EvalUniquePeriodicDiscreteUpdate(context)
    return [update.get_vector(i).CopyToVector().tobytes() for i in range(update.num_groups())]


@pytest.mark.parametrize("diagram", [*PURE_DIAGRAMS, "lcm"])
def test_updates_are_pure_and_write_no_attribute(advanced, diagram):
    """Each of our systems' periodic update (every one has a single periodic timing) computed on
    its Context, on an earlier one, and on its Context again: the same update, and no attribute
    written (as a scratch plant Context kept on the system was, `systems.scratch`)."""
    system_diagram, root, earlier_root, _ = advanced[diagram]
    updated = []
    for system in _leaf_systems(system_diagram):
        if _is_drakes(system) or system.GetUniquePeriodicDiscreteUpdateAttribute() is None:
            continue
        context = system.GetMyContextFromRoot(root)
        before = pickle.dumps(_snapshot(vars(system)))
        updates = []
        for on in (context, system.GetMyContextFromRoot(earlier_root), context):
            updates.append(_periodic_update(system, on))
            assert pickle.dumps(_snapshot(vars(system))) == before, \
                f"{system.get_name()}: its update changed its attributes"
        assert updates[0] == updates[2], f"{system.get_name()}: updates differ"
        updated.append(system.get_name())
    assert {"controller", "wrench_sensor"} <= set(updated)


# Two Contexts of one system, ticked by hand (each tick: its inputs, its outputs, its update):
# the systems that compute kinematics on a scratch plant Context of their own, each Context's.
INTERLEAVED_CASES = [("multi_collision", "controller"), ("lcm", "controller"), ("lcm", "torque_safety"),
                     ("lcm", "ft_sender"), ("lcm", "tool_wrench_estimator"),
                     ("lcm", "tool_wrench_estimator from external torques")]
INTERLEAVED_TICKS = 200


def _interleaved_subject(advanced, diagram: str, name: str):
    """(system, {input port: its value in the advanced Context}) for a case of INTERLEAVED_CASES;
    the vector inputs that have a value there."""
    from drake_avic.systems.tool_wrench_estimator import ToolWrenchEstimator

    system_diagram, root, _, loop = advanced[diagram]
    if name == "tool_wrench_estimator from external torques":   # the same plant, the other source
        (measured,), (safety,) = _systems(system_diagram, "tool_wrench_estimator"), _systems(system_diagram,
                                                                                            "torque_safety")
        system = ToolWrenchEstimator(loop.controller_plant, "external_torque")
        sources = {"robot_state": measured, "torque_external": safety}
        return system, {system.GetInputPort(port): source.GetInputPort(port).Eval(source.GetMyContextFromRoot(root))
                        for port, source in sources.items()}
    (system,) = _systems(system_diagram, name)
    context = system.GetMyContextFromRoot(root)
    ports = [system.get_input_port(i) for i in range(system.num_input_ports())]
    return system, {port: port.Eval(context) for port in ports
                    if port.get_data_type().name == "kVectorValued" and port.HasValue(context)}


def _ticks(system: LeafSystem, base: dict, which: int):
    """Tick after tick of `system` on a new Context of its own: at tick k the base inputs moved by
    k and `which`, every output computed afresh (yielded, pickled), then the periodic update applied."""
    context = system.CreateDefaultContext()
    timing = system.GetUniquePeriodicDiscreteUpdateAttribute()
    period = timing.period_sec() if timing is not None else 1e-3
    for k in range(INTERLEAVED_TICKS):
        context.SetTime(k * period)
        for port, value in base.items():
            port.FixValue(context, value + 1e-3 * np.sin(0.05 * k + 1.7 * which + np.arange(value.size)))
        yield pickle.dumps(_output_values(system, context))
        if timing is not None:
            context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))


@pytest.mark.parametrize("diagram, name", INTERLEAVED_CASES, ids=[f"{d}-{n}" for d, n in INTERLEAVED_CASES])
def test_two_contexts_advanced_interleaved_or_concurrently_match_each_advanced_alone(advanced, diagram, name):
    """Two Contexts of one system, each with its own inputs: advanced one after the other, tick by
    tick in turn, and in two threads switching as often as Python lets them, the same outputs."""
    system, base = _interleaved_subject(advanced, diagram, name)
    alone = [list(_ticks(system, base, which)) for which in (0, 1)]
    assert alone[0] != alone[1]
    interleaved = [[], []]
    for outputs in zip(_ticks(system, base, 0), _ticks(system, base, 1)):
        for which in (0, 1):
            interleaved[which].append(outputs[which])
    assert interleaved == alone
    concurrent = [None, None]

    def advance(which: int) -> None:
        concurrent[which] = list(_ticks(system, base, which))

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=advance, args=(which,)) for which in (0, 1)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(interval)
    assert concurrent == alone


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
