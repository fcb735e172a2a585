"""The controller systems: memory and learned state in the Context, pure outputs, one tick at t = 0."""
import numpy as np
import pytest
from pydrake.systems.analysis import InitializeParams, Simulator

from drake_avic.core.laws.transition import TransitionBlendLaw
from drake_avic.io.resources import builtin_diagrams
from drake_avic.closed_loop import build_closed_loop
from drake_avic.config import load_scenario
from drake_avic.systems import AVICController

# porridge with AVIC alone: its other systems keep no memory outside the Context either
PORRIDGE = ["plan.segments[0].duration=2.0"]


def _station(name="porridge", overrides=PORRIDGE, kind=None):
    return build_closed_loop(load_scenario(builtin_diagrams()[name], list(overrides)), controller_kind=kind,
                             log=False)


def _started(station, t):
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    station.begin_trial(context)
    simulator.Initialize()
    if t > 0:
        simulator.AdvanceTo(t)
    return simulator, context


def _snapshot(system) -> dict:
    return {k: (id(v), v.copy() if isinstance(v, np.ndarray) else None) for k, v in vars(system).items()}


def _same_snapshot(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        a[k][0] == b[k][0] and (a[k][1] is None or np.array_equal(a[k][1], b[k][1])) for k in a)


def test_the_control_runs_exactly_once_at_t0():
    station = _station()
    controller = station.controls.controller
    law = controller.law
    simulator, context = _started(station, 0.0)
    ctx = controller.GetMyContextFromRoot(context)
    memory = controller.memory(ctx)
    assert law.MEMORY.view(memory, "mode_prev")[0] == 0          # one tick happened (mode 0) ...
    model = controller.forward_models(ctx)[0]
    assert model.n_components == 0                               # ... and only one: no model update yet
    simulator.AdvanceTo(2.5e-3)                                  # ticks at 1 and 2 ms follow
    assert controller.forward_models(ctx)[0].gmm.n_samples_seen_ == 2


@pytest.mark.parametrize("kind", ["avic", "mrac", "bac"])
def test_outputs_are_pure_functions_of_the_context(kind):
    station = _station(kind=kind)
    _, context = _started(station, 0.05)
    controller = station.controls.controller
    ctx = controller.GetMyContextFromRoot(context)
    before, law_before = _snapshot(controller), _snapshot(controller.law)
    for i in range(controller.num_output_ports()):
        port = controller.get_output_port(i)
        a, b = port.Eval(ctx).copy(), port.Eval(ctx).copy()
        np.testing.assert_array_equal(a, b, err_msg=port.get_name())
    assert _same_snapshot(before, _snapshot(controller))
    assert _same_snapshot(law_before, _snapshot(controller.law))


def test_a_cloned_context_re_advances_bit_identically():
    """Mid-run clone, then both advanced to the same time: the same plant and controller state."""
    station = _station()
    simulator, context = _started(station, 0.4)
    clone = context.Clone()
    simulator.AdvanceTo(0.8)
    again = Simulator(station.diagram, clone)
    again.Initialize(InitializeParams(suppress_initialization_events=True))
    again.AdvanceTo(0.8)
    controller, plant = station.controls.controller, station.station.plant
    a, b = controller.GetMyContextFromRoot(context), controller.GetMyContextFromRoot(again.get_context())
    for k in range(a.num_discrete_state_groups()):
        np.testing.assert_array_equal(a.get_discrete_state(k).value(), b.get_discrete_state(k).value())
    assert controller.forward_models(a)[0].n_components > 0      # the models learned meanwhile
    pa, pb = plant.GetMyContextFromRoot(context), plant.GetMyContextFromRoot(again.get_context())
    np.testing.assert_array_equal(plant.GetPositionsAndVelocities(pa), plant.GetPositionsAndVelocities(pb))


def test_the_learned_state_carries_from_one_context_to_the_next():
    station = _station()
    _, context = _started(station, 0.3)
    controller = station.controls.controller
    learned = controller.learned(controller.GetMyContextFromRoot(context))
    fresh = station.diagram.CreateDefaultContext()
    ctx = controller.GetMyContextFromRoot(fresh)
    assert not np.array_equal(controller.learned(ctx), learned)
    np.testing.assert_array_equal(controller.memory(ctx), controller.law.initial_memory())
    controller.set_learned(ctx, learned)
    np.testing.assert_array_equal(controller.learned(ctx), learned)
    parts = controller.learned_state(ctx)
    assert set(parts) == {"mode_present", "models"} and parts["mode_present"][1] == 1.0   # mode 0's slot


def test_avic_is_hosted_by_an_avic_controller_also_when_blended():
    station = _station("multi_collision", [])
    assert isinstance(station.controls.controller, AVICController)
    assert isinstance(station.controls.controller.law, TransitionBlendLaw)
    for name in ("mode", "force_max_stiffness", "transition_alpha"):
        assert station.controls.controller.HasInputPort(name)
    assert station.controls.controller.HasOutputPort("lambda")
