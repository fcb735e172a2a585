"""What makes a learned state unusable (`learned.problem`): a poisoned state is named by its part."""
import copy
import json
import math

import numpy as np
import pytest

from drake_avic import learned
from drake_avic.config import Controller
from drake_avic.core.estimators.contact_beliefs import ContactBeliefs
from drake_avic.core.learning.contact_learning import ContactLearner
from drake_avic.core.estimators.igmm import IGMMParams, state_layout
from drake_avic.law_factory import make_control_law


@pytest.fixture(scope="module")
def law():
    return make_control_law(Controller(), "avic")


@pytest.fixture(scope="module")
def state(law):
    """A learned state as a run dumps it: an AVIC forward model of mode 0 with a few components,
    and contact beliefs with approach models (NaN marks what is not learned yet)."""
    vector = law.initial_learned()
    model = law.model(0, vector)
    rng = np.random.default_rng(0)
    for force in (0.0, 10.0):           # free space, then pressing: one component each at least
        for _ in range(100):
            model.update(np.abs(rng.normal([0.05, 0.0, force, 0.0], [0.002, 0.001, 0.1, 0.01])),
                         np.abs(rng.normal([force, 0.0], [0.1, 0.01])))
    assert model.n_components >= 2
    learner = ContactLearner(ContactBeliefs.from_expected(
        [{"name": "table", "kind": "collision", "position": [0.55, 0.0, 0.22], "std": [0.05, 0.05, 0.05]}]))
    learner.approach_model("table", 0.05)
    handling = json.loads(json.dumps(learner.to_dict()))
    assert any(math.isnan(r) for r in handling["approach"]["command_ratio"])
    return {"format": learned.FORMAT, "controller_state": law.export_learned_state(vector),
            "mode_library": None, "contact_handling": handling}


_IGMM = state_layout(6, 4, IGMMParams.max_components)
_MODE_0 = 1                       # its slot in controller_state.models (slot 0 is mode −1)


def _part_index(name: str, offset: int = 0) -> int:
    return _IGMM.slices[name].start + offset


def test_a_state_as_a_run_dumps_it_is_usable(state, law):
    assert learned.problem(state, law) is None
    unset = copy.deepcopy(state)        # NaN written as null where nothing is learned yet
    ratio = unset["contact_handling"]["approach"]["command_ratio"]
    unset["contact_handling"]["approach"]["command_ratio"] = [None if math.isnan(r) else r for r in ratio]
    assert learned.problem(unset, law) is None


def _spoil_model(state, name, offset, value):
    state["controller_state"]["models"][_MODE_0][_part_index(name, offset)] = value


def _spoil_weights(state, weights):
    for j, w in enumerate(weights):
        _spoil_model(state, "weights", j, w)


@pytest.mark.parametrize("spoil, problem", [
    (lambda s: _spoil_model(s, "means", 0, math.nan), f"controller_state.models[1][{_part_index('means')}] is NaN"),
    (lambda s: _spoil_model(s, "covariances", 0, math.inf),
     f"controller_state.models[1][{_part_index('covariances')}] is inf"),
    (lambda s: s["contact_handling"]["beliefs"]["mean"][0].__setitem__(2, math.nan),
     "contact_handling.beliefs.mean[0][2] is NaN"),
    (lambda s: s["contact_handling"]["beliefs"]["mean"][0].__setitem__(2, None),
     "contact_handling.beliefs.mean[0][2] is null"),
    (lambda s: s["contact_handling"]["beliefs"]["covariance"][0][1].__setitem__(1, -1e-4),
     "contact_handling.beliefs.covariance[0] is not symmetric positive definite"),
    (lambda s: s["contact_handling"]["beliefs"]["covariance"][0][0].__setitem__(1, 1e-3),
     "contact_handling.beliefs.covariance[0] is not symmetric positive definite"),
    (lambda s: s["contact_handling"]["beliefs"].__setitem__("mean", [[0.5, 0.0]]),
     "contact_handling.beliefs.mean is not an array of shape (8, 3)"),
    (lambda s: s["contact_handling"]["approach"].pop("models"), "contact_handling.approach: no 'models'"),
    (lambda s: s["contact_handling"]["approach"]["command_ratio"].__setitem__(0, math.inf),
     "contact_handling.approach.command_ratio[0] is inf"),
    (lambda s: _spoil_weights(s, [-0.2, 1.2]), "controller_state: mode 0's forward model: mixture weights"),
    (lambda s: _spoil_weights(s, [0.6, 0.6]), "controller_state: mode 0's forward model: mixture weights"),
    (lambda s: _spoil_model(s, "covariances", 1, 5.0),
     "controller_state: mode 0's forward model: the covariance of component 0 is not symmetric positive definite"),
    (lambda s: s["controller_state"].__setitem__("models", [[0.0]]), "controller_state: learned state: 'models' has"),
])
def test_a_poisoned_state_is_named_by_its_part(state, law, spoil, problem):
    bad = copy.deepcopy(state)
    spoil(bad)
    assert learned.problem(bad, law).startswith(problem)


def test_weights_of_a_two_component_model_are_what_the_spoiling_replaces(state, law):
    # The index arithmetic above is the model's: its first weights are where _spoil_weights writes.
    model = law.models(law.import_learned_state(state["controller_state"]))[0]
    row = state["controller_state"]["models"][_MODE_0]
    k = model.n_components
    assert row[_part_index("weights"):_part_index("weights", k)] == pytest.approx(model.gmm.weights_.tolist())
