"""ModeDetector with its Context: a synthetic slide over two frictions and back, fed by sources."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_avic.core.estimators.modes import ModeLibrary
from drake_avic.systems.mode_detector import ModeDetector

SPEED, R, DT = 0.12, 10.0, 1e-3
SURFACES = [(0.34, 0.24), (0.3, 0.57), (0.3, 0.24)]        # (length along y, friction)


def _signals():
    """Force (3), velocity (6), pose (6) at 1 kHz: the tool (8 cm) feels the blend under it."""
    rng = np.random.default_rng(0)
    edges = np.cumsum([0.0] + [length for length, _ in SURFACES])
    t = np.arange(0.0, edges[-1] / SPEED, DT)
    y = SPEED * t
    lo, hi = y - 0.04, y + 0.04
    mu = sum(m * np.clip(np.minimum(hi, b) - np.maximum(lo, a), 0, None)
             for (_, m), a, b in zip(SURFACES, edges[:-1], edges[1:])) / 0.08 + 0.002 * rng.normal(size=t.size)
    force = np.stack([np.zeros_like(t), -mu * R, np.full_like(t, R)])
    velocity = np.zeros((6, t.size))
    velocity[1] = SPEED
    pose = np.zeros((6, t.size))
    pose[0], pose[1], pose[2] = 0.5, y, 0.22
    return t, force, velocity, pose


def _diagram(library=None):
    builder = DiagramBuilder()
    detector = builder.AddNamedSystem("mode_detector", ModeDetector(library or ModeLibrary(threshold=0.02)))
    t, *signals = _signals()
    for name, values in zip(("measured_force", "tool_velocity", "tool_pose"), signals):
        source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(t, values)))
        builder.Connect(source.get_output_port(), detector.GetInputPort(name))
    error = builder.AddSystem(ConstantVectorSource([0.0]))
    builder.Connect(error.get_output_port(), detector.GetInputPort("prediction_error"))
    return builder.Build(), detector, float(t[-1])


def _run(diagram, context, t_end):
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(t_end)
    return context


def _state(context):
    return np.concatenate([context.get_discrete_state(i).value()
                           for i in range(context.num_discrete_state_groups())])


def test_two_frictions_and_back_two_modes_the_revisit_recognised():
    diagram, detector, t_end = _diagram()
    context = _run(diagram, diagram.CreateDefaultContext(), t_end)
    own = detector.GetMyContextFromRoot(context)
    decisions = detector.decisions(own)
    assert [(d["mode"], d["new"]) for d in decisions if d["transition"]] == [(0, True), (1, True), (0, False)]
    assert decisions[0]["trigger"] == "start" and decisions[0]["trigger_position"] == []
    assert detector.mode_count(own) == 2
    assert detector.GetOutputPort("mode").Eval(own)[0] == decisions[-1]["mode"] == 0
    library = detector.library_from_state(detector.library_state(own))
    assert [m.mean for m in library.modes] == pytest.approx([0.24, 0.57], abs=0.01)
    assert not hasattr(detector.library, "state_")           # the parameters were not fitted


def test_a_library_carried_into_a_new_context_recognises_both_frictions():
    diagram, detector, t_end = _diagram()
    first = detector.GetMyContextFromRoot(_run(diagram, diagram.CreateDefaultContext(), t_end))
    learned = detector.library_state(first)
    context = diagram.CreateDefaultContext()
    own = detector.GetMyMutableContextFromRoot(context)
    assert detector.decisions(own) == [] and detector.mode_count(own) == 0          # a new trial
    detector.set_library_state(own, learned)
    _run(diagram, context, t_end)
    decisions = detector.decisions(own)
    assert [d["mode"] for d in decisions if d["transition"]] == [0, 1, 0]
    assert not any(d["new"] for d in decisions) and detector.mode_count(own) == 2
    with pytest.raises(ValueError, match="values"):
        detector.set_library_state(own, learned[:-1])


def _attributes(system) -> dict:
    """vars(system) but pydrake's reference-cycle bookkeeping (which must stay unshared)."""
    return {k: v for k, v in vars(system).items() if k != "_pydrake_internal_ref_cycle_peers"}


def test_outputs_are_pure_and_a_cloned_context_re_runs_bit_for_bit():
    diagram, detector, t_end = _diagram()
    attributes = _attributes(detector)
    library_params = detector.library.get_params()
    context = _run(diagram, diagram.CreateDefaultContext(), 3.0)           # mid-run: in S2's crossing
    own = detector.GetMyContextFromRoot(context)
    for port in ("mode", "confidence", "runner_up_confidence", "in_detection"):
        a = detector.GetOutputPort(port).Eval(own).copy()
        assert np.array_equal(detector.GetOutputPort(port).Eval(own), a)
    clone = context.Clone()
    _run(diagram, context, t_end)
    _run(diagram, clone, t_end)
    assert clone.get_time() == context.get_time()
    assert np.array_equal(_state(clone), _state(context), equal_nan=True)
    assert _attributes(detector) == attributes and detector.library.get_params() == library_params
    assert len(detector.decisions(detector.GetMyContextFromRoot(clone))) >= 3


def test_a_version_1_learned_state_loads_into_the_same_state():
    diagram, detector, t_end = _diagram()
    own = detector.GetMyContextFromRoot(_run(diagram, diagram.CreateDefaultContext(), t_end))
    library = detector.library_from_state(detector.library_state(own))
    v1 = {"format": "drake_avic.ModeLibrary", "version": 1, "params": {"threshold": 0.02},
          "modes": [dict(centroids=list(m.centroids), weights=list(m.weights), sample_count=m.sample_count,
                         visits=m.visits, mean=m.mean, m2=float(library._part("m2")[m.mode]))
                    for m in library.modes]}
    assert np.array_equal(detector.library_state_from_dict(v1), detector.library_state(own))
    assert np.array_equal(detector.library_state_from_dict(library.to_dict()), detector.library_state(own))
    with pytest.raises(ValueError, match="version 3"):
        detector.library_state_from_dict({**v1, "version": 3})
