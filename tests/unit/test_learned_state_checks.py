"""What makes a learned state unusable (`learned.problem`): a poisoned state is named by its part."""
import copy
import json
import math
import re

import numpy as np
import pytest

from drake_avic import learned
from drake_avic.config import Controller
from drake_avic.core.estimators.contact_beliefs import ContactBeliefs
from drake_avic.core.learning.contact_learning import ContactLearner
from drake_avic.core.estimators.igmm import IGMMParams, state_layout
from drake_avic.core.estimators.learned_fields import FieldError
from drake_avic.core.estimators.modes import ModeLibrary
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


# --- the schema (issue 36, item 3): counts within caps, types exact, the format an integer we know ---------

# A mode library as a run dumps it (ModeLibrary.to_dict, version 2): one mode, one centroid.
_LIBRARY = {"format": "drake_avic.ModeLibrary", "version": 2, "params": {"max_modes": 16, "max_subclusters": 32},
            "mode_count": 1, "centroid_count": [1.0], "sample_count": [60.0], "visits": [1.0], "mean": [-1.0],
            "m2": [0.0], "centroids": [[-1.0] + [0.0] * 31], "weights": [[60.0] + [0.0] * 31]}


@pytest.fixture(scope="module")
def full_state(state):
    """`state` with a mode library and the file's own fields, as `_learned_record` writes them."""
    return {**copy.deepcopy(state), "scenario": "s", "controller": "avic", "trials_completed": 1,
            "mode_library": copy.deepcopy(_LIBRARY)}


def _header(name, value):
    return lambda s: s["controller_state"]["models"][_MODE_0].__setitem__(_IGMM.slices[name].start, value)


def _belief(name, value, i=0):
    return lambda s: s["contact_handling"]["beliefs"][name].__setitem__(i, value)


_MEANS = f"controller_state.models[1][{_part_index('means')}]"
SCHEMA_CASES = [
    (_header("n_components", 13), "controller_state.models[1].n_components: 13 is above the cap 12"),
    (_header("n_components", 100000), "controller_state.models[1].n_components: 100000 is above the cap 12"),
    (_header("n_components", 1.5), "controller_state.models[1].n_components: 1.5 is not a whole number"),
    (_header("n_components", -1), "controller_state.models[1].n_components: -1 is negative"),
    (_header("n_samples_seen", -3.0), "controller_state.models[1].n_samples_seen: -3 is negative"),
    (_header("initialized", 2.0), "controller_state.models[1].initialized: 2 is not 0 or 1"),
    (lambda s: _spoil_model(s, "sp", 0, -4.0), "controller_state.models[1].sp[0]: -4 is negative"),
    (lambda s: _spoil_model(s, "means", 0, "NaN"), f"{_MEANS}: 'NaN' is a string, not a number"),
    (lambda s: _spoil_model(s, "means", 0, "1.0"), f"{_MEANS}: '1.0' is a string, not a number"),
    (lambda s: _spoil_model(s, "means", 0, True), f"{_MEANS}: True is a boolean, not a number"),
    (lambda s: s["controller_state"]["mode_present"].__setitem__(1, 0.5),
     "controller_state.mode_present[1]: 0.5 is not 0 or 1"),
    (lambda s: s.__setitem__("format", True), "format: True is not an integer"),
    (lambda s: s.__setitem__("format", 2.0), "format: 2.0 is not an integer"),
    (lambda s: s.__setitem__("format", "2"), "format: '2' is not an integer"),
    (lambda s: s.__setitem__("format", 3), "format: 3 is not one this version reads (1, 2)"),
    (lambda s: s.__setitem__("trials_completed", -1), "trials_completed: -1 is not a non-negative integer"),
    (lambda s: s.__setitem__("trials_completed", True), "trials_completed: True is not a non-negative integer"),
    (lambda s: s["contact_handling"].__setitem__("format", True), "contact_handling.format: True is a boolean, not a number"),
    (_belief("n_updates", -1.0), "contact_handling.beliefs.n_updates[0]: -1 is negative"),
    (_belief("n_widened", 0.5), "contact_handling.beliefs.n_widened[0]: 0.5 is not a whole number"),
    (_belief("active", 3.0), "contact_handling.beliefs.active[0]: 3 is not 0 or 1"),
    (_belief("kind", 7.0), "contact_handling.beliefs.kind[0]: 7 is above the cap 1"),
    (_belief("segment", -2.0), "contact_handling.beliefs.segment[0]: -2 is below -1"),
    (lambda s: s["contact_handling"]["beliefs"].__setitem__("n_trials", [-2.0]),
     "contact_handling.beliefs.n_trials: -2 is negative"),
    (lambda s: s["contact_handling"]["beliefs"]["std"][3].__setitem__(1, -0.05),
     "contact_handling.beliefs.std[3][1]: -0.05 is negative"),
    (lambda s: s["contact_handling"]["approach"]["models"][0].__setitem__(5, 99.0),
     "contact_handling.approach.models[0].n_records: 99 is above the cap 32"),
    (lambda s: s["mode_library"].__setitem__("mode_count", 17), "mode_library.mode_count: 17 is above the cap 16 (17 modes do not fit max_modes=16)"),
    (lambda s: s["mode_library"].__setitem__("mode_count", True),
     "mode_library.mode_count: True is a boolean, not a number"),
    (lambda s: s["mode_library"]["centroid_count"].__setitem__(0, 33),
     "mode_library.centroid_count[0]: 33 is above the cap 32"),
    (lambda s: s["mode_library"]["sample_count"].__setitem__(0, -60.0),
     "mode_library.sample_count[0]: -60 is negative"),
    (lambda s: s["mode_library"]["visits"].__setitem__(0, "1"), "mode_library.visits[0]: '1' is a string, not a number"),
    (lambda s: s["mode_library"]["weights"][0].__setitem__(0, -1.0), "mode_library.weights[0][0]: -1 is negative"),
    (lambda s: s["mode_library"].__setitem__("version", True),
     "mode_library.version: True is a boolean, not a number"),
]


def test_the_full_state_as_a_run_dumps_it_is_usable(full_state, law):
    assert learned.problem(full_state, law) is None


@pytest.mark.parametrize("spoil, problem", SCHEMA_CASES)
def test_a_state_outside_its_schema_is_named_by_its_field(full_state, law, spoil, problem):
    bad = copy.deepcopy(full_state)
    spoil(bad)
    assert learned.problem(bad, law) == problem


def test_the_std_of_an_active_belief_is_named_by_the_belief(full_state, law):
    # An active belief's negative std is the beliefs check's ("is not positive"); an inactive one's the schema's.
    bad = copy.deepcopy(full_state)
    bad["contact_handling"]["beliefs"]["std"][0][1] = -0.05
    assert learned.problem(bad, law) == "contact_handling.beliefs.std[0] is not positive"


@pytest.mark.parametrize("spoil, field, reason", [
    (_header("n_components", 13), "models[1].n_components", "13 is above the cap 12"),
    (lambda s: _spoil_model(s, "means", 0, "NaN"), f"models[1][{_part_index('means')}]", "'NaN' is a string, not a number"),
    (lambda s: _spoil_model(s, "sp", 1, -1.0), "models[1].sp[1]", "-1 is negative"),
])
def test_the_law_refuses_what_learned_load_would_take(full_state, law, spoil, field, reason):
    # The load path (TaskSpaceController.load_learned, learned.load) reads through these imports.
    bad = copy.deepcopy(full_state)
    spoil(bad)
    with pytest.raises(FieldError) as refused:
        law.import_learned_state(bad["controller_state"])
    assert (refused.value.field, refused.value.reason) == (field, reason)


@pytest.mark.parametrize("edit, message", [
    (lambda h: h.__setitem__("format", True), "format: True is not an integer"),
    (lambda h: h["beliefs"]["n_updates"].__setitem__(0, -1.0), "beliefs.n_updates[0]: -1 is negative"),
    (lambda h: h["beliefs"]["mean"][0].__setitem__(0, "0.5"), "beliefs.mean[0][0]: '0.5' is a string, not a number"),
    (lambda h: h["approach"]["modelled"].__setitem__(0, None), "approach.modelled[0]: is null, not a number"),
])
def test_the_contact_learner_refuses_what_learned_load_would_take(full_state, edit, message):
    handling = copy.deepcopy(full_state["contact_handling"])
    edit(handling)
    learner = ContactLearner(ContactBeliefs.from_expected(
        [{"name": "table", "kind": "collision", "position": [0.55, 0.0, 0.22], "std": [0.05, 0.05, 0.05]}]))
    with pytest.raises(FieldError, match=re.escape(message)):
        learner.import_state(handling)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.__setitem__("mode_count", 17), "mode_count: 17 is above the cap 16"),
    (lambda d: d["centroid_count"].__setitem__(0, 100000), "centroid_count[0]: 100000 is above the cap 32"),
    (lambda d: d["sample_count"].__setitem__(0, "60"), "sample_count[0]: '60' is a string, not a number"),
    (lambda d: d["visits"].__setitem__(0, -1.0), "visits[0]: -1 is negative"),
])
def test_the_mode_library_refuses_what_learned_load_would_take(edit, message):
    data = copy.deepcopy(_LIBRARY)
    edit(data)
    with pytest.raises(FieldError, match=re.escape(message)):
        ModeLibrary().state_from_dict(data)
    assert ModeLibrary().state_from_dict(copy.deepcopy(_LIBRARY))[0] == 1


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.__setitem__("trials_learned", True), "controller_state.trials_learned: True is a boolean, not a number"),
    (lambda s: s.__setitem__("trials_learned", -1), "controller_state.trials_learned: -1 is negative"),
    (lambda s: s["F"][0].__setitem__(2, "1.0"), "controller_state.F[0][2]: '1.0' is a string, not a number"),
    (lambda s: s.__setitem__("kind", "avic"), "controller_state.kind: 'avic' is not 'bac'"),
])
def test_bac_s_learned_gains_are_read_exactly(edit, message):
    bac = make_control_law(Controller(), "bac")
    exported = bac.export_learned_state(bac.initial_learned())
    exported.update(F=[[0.5] * 6] * 3, K=[[10.0] * 6] * 3, D=[[1.0] * 6] * 3, trials_learned=1)
    assert learned.problem({"format": learned.FORMAT, "controller_state": exported}, bac) is None
    edit(exported)
    assert learned.problem({"format": learned.FORMAT, "controller_state": exported}, bac) == message
