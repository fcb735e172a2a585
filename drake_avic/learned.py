"""The learned state: what the controller stack learns, carried from trial to trial.

A learning system keeps what it learns as named groups of fixed-size discrete state in its own
Context and says which they are (`LearningSystem`): the learned state of a run is those groups'
values at the end of a trial (`read`), and the next trial's Context starts from them (`write`).
Today's learning systems, by their part of `learned_state.json`:

    controller_state  TaskSpaceController: the law's LEARNED (AVIC: an IGMM per mode; BAC: its gains)
    mode_library      ModeDetector: the mode library (subcluster centroids and counts per mode)
    contact_handling  ContactAnticipator: the Kalman beliefs and the approach-velocity models

Each system turns its groups into its part of the file and back (`dump_learned`,
`load_learned`); `dump` and `load` do it for all. `problem` says what makes a file's content
unusable (a non-finite number, a wrong shape, a mixture that is not one), so that such a state
is neither resumed from nor written. The transition schedule is not learned: the controller
stack derives it from the beliefs at the start of each trial (`ControllerStack.begin_trial`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np
from pydrake.systems.framework import Context, LeafSystem

from drake_avic.core.estimators.contact_beliefs import MAX_CONTACTS, belief_layout
from drake_avic.core.estimators.learned_fields import FieldError
from drake_avic.core.estimators.modes import ModeLibrary
from drake_avic.core.learning.contact_learning import approach_state_layout, learned_arrays

FORMAT = 2
READABLE_FORMATS = (1, 2)     # format 1: the objects' own dumps, before the learned state was arrays
PARTS = ("controller_state", "mode_library", "contact_handling")
# Where NaN marks a value not learned yet, written as null: an approach model's regression before
# its second impact, a contact's speed ratio before it is trusted (format 1: the models' dumps).
UNSET_PARTS = ("contact_handling.approach.command_ratio", "contact_handling.approach.models",
               "contact_handling.approach_models")
_WEIGHT_SUM_TOLERANCE = 1e-6


@runtime_checkable
class LearningSystem(Protocol):
    """A system that learns: which of its discrete state groups carry over from trial to trial,
    and how they are written to its part of learned_state.json (one of `PARTS`)."""

    learned_part: str

    def learned_groups(self) -> Mapping[str, int]:
        """Its learned groups: name -> discrete state index."""

    def dump_learned(self, groups: Mapping[str, np.ndarray]) -> dict:
        """Its part of learned_state.json from the groups' values (JSON-able; NaN allowed in UNSET_PARTS)."""

    def load_learned(self, part: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The groups' values from its part of a learned_state.json (format 1 or 2); raises
        KeyError, ValueError, TypeError... when the part does not fit this system."""


@dataclass(frozen=True)
class Learned:
    """What a run has learned so far: by part (`LearningSystem.learned_part`), each learned group's
    value. A part it lacks has learned nothing yet (its system's defaults stand)."""

    parts: Mapping[str, Mapping[str, np.ndarray]] = field(default_factory=dict)

    def replace(self, part: str, groups: Mapping[str, np.ndarray]) -> Learned:
        """A copy with `part`'s groups replaced."""
        return Learned({**self.parts, part: dict(groups)})


def learning_systems(systems: Mapping[str, LeafSystem]) -> dict[str, LearningSystem]:
    """The learning systems among `systems`, by part."""
    return {s.learned_part: s for s in systems.values() if isinstance(s, LearningSystem)}


def read(systems: Mapping[str, LearningSystem], root_context: Context) -> Learned:
    """The learned groups' values in (a finished trial's) `root_context` (copies)."""
    parts = {}
    for part, system in systems.items():
        context = system.GetMyContextFromRoot(root_context)
        parts[part] = {name: context.get_discrete_state(index).value().copy()
                       for name, index in system.learned_groups().items()}
    return Learned(parts)


def write(systems: Mapping[str, LearningSystem], root_context: Context, learned: Learned) -> None:
    """Start `root_context` from `learned` (the parts it lacks keep the Context's defaults)."""
    for part, groups in learned.parts.items():
        system = systems[part]
        context = system.GetMyMutableContextFromRoot(root_context)
        for name, index in system.learned_groups().items():
            context.SetDiscreteState(index, np.asarray(groups[name], dtype=float))


def dump(systems: Mapping[str, LearningSystem], learned: Learned) -> dict:
    """learned_state.json's parts (None: no such system, or nothing learned yet); NaN as null
    where it means not learned yet (UNSET_PARTS)."""
    out: dict[str, Any] = dict.fromkeys(PARTS)
    for part, groups in learned.parts.items():
        out[part] = _unset_as_null(systems[part].dump_learned(groups), part)
    return out


def load(systems: Mapping[str, LearningSystem], state: Mapping) -> Learned:
    """The learned state of a `learned_state.json`'s content (format 1 or 2). Raises ValueError
    (naming the format) for another format, and the systems' own errors (KeyError, ValueError,
    TypeError...) when a part does not fit this controller stack."""
    version = state.get("format", 1)
    if type(version) is not int or version not in READABLE_FORMATS:
        raise ValueError(f"format {version!r} is not one this version reads {READABLE_FORMATS}")
    parts = {}
    for part, system in systems.items():
        given = state.get(part)
        if given or part == "controller_state":        # an empty controller part: nothing learned
            parts[part] = system.load_learned(given or {})
    return Learned(parts)


def _unset_as_null(value: Any, path: str) -> Any:
    """`value` with NaN as None under UNSET_PARTS (an infinity stays, for `problem` to refuse)."""
    if isinstance(value, Mapping):
        return {k: _unset_as_null(v, f"{path}.{k}") for k, v in value.items()}
    if isinstance(value, list):
        return [_unset_as_null(v, path) for v in value]
    unset = isinstance(value, float) and math.isnan(value) and path.startswith(UNSET_PARTS)
    return None if unset else value


def problem(state: Mapping, law=None) -> str | None:
    """What makes a learned_state.json's content unusable, naming the part, or None: a number
    that is not finite (null or NaN only in UNSET_PARTS), contact beliefs of inconsistent shapes
    or with a covariance that is not symmetric positive definite, and, with the controller's
    `law`, a controller state that does not fit it or a forward model whose mixture weights are
    not positive summing to 1 or whose covariances are not symmetric positive definite.

    Before those, the file's schema (`_schema_problem`): `format` an integer this version reads,
    `trials_completed` a non-negative integer, every number a JSON number (not a bool, not a
    string such as "NaN" or "1.0"), and the counts whole, non-negative and within their caps:
    an IGMM's `n_components` at most `max_components`, the mode library's modes and centroids,
    the contact beliefs' and approach models' counts (each part's own import checks,
    `learned_fields.FieldError`, naming the field: `controller_state.models[1].n_components:
    13 is above the cap 12`)."""
    if (found := _schema_problem(state)) is not None:
        return found
    for key in PARTS:          # a part that is null: this controller stack has none
        if state.get(key) is not None and (found := _non_finite(state[key], key)) is not None:
            return found
    handling = state.get("contact_handling")
    if handling and handling.get("format") == 2:
        if (found := _beliefs_problem(handling)) is not None:
            return found
        if (found := _field_problem("contact_handling", lambda: learned_arrays(handling))) is not None:
            return found
    if (library := state.get("mode_library")) is not None:
        if (found := _field_problem("mode_library", lambda: ModeLibrary().state_from_dict(library))) is not None:
            return found
    return _law_problem(state.get("controller_state") or {}, law) if law is not None else None


def _schema_problem(state: Mapping) -> str | None:
    """The file's own fields and the JSON types of every value under its parts (see `problem`)."""
    version = state.get("format", 1)
    if type(version) is not int:            # True == 1 and 2.0 == 2 in Python: neither is a format
        return f"format: {version!r} is not an integer"
    if version not in READABLE_FORMATS:
        return f"format: {version!r} is not one this version reads {READABLE_FORMATS}"
    if "trials_completed" in state:
        done = state["trials_completed"]
        if type(done) is not int or done < 0:
            return f"trials_completed: {done!r} is not a non-negative integer"
    for key in ("scenario", "controller"):
        if key in state and not isinstance(state[key], str):
            return f"{key}: {state[key]!r} is not a string"
    for key in PARTS:
        if state.get(key) is not None and not isinstance(state[key], Mapping):
            return f"{key}: a JSON {type(state[key]).__name__}, not an object"
        if state.get(key) is not None and (found := _type_problem(state[key], key)) is not None:
            return found
    handling = state.get("contact_handling") or {}
    if "format" in handling and (type(handling["format"]) is not int or handling["format"] not in (1, 2)):
        return f"contact_handling.format: {handling['format']!r} is not 1 or 2"
    return None


_TEXT_LISTS = ("contact_handling.expected_names",)     # the only lists of strings


def _type_problem(value: Any, path: str, in_list: bool = False) -> str | None:
    """The first value under `value` whose JSON type no run writes there, or None: a bool
    anywhere (no learned state holds one), a string in a list of numbers, a string that reads
    as a number (written as "NaN" or "1.0", where numpy would take it for one)."""
    if isinstance(value, Mapping):
        return next((found for k, v in value.items()
                     if (found := _type_problem(v, f"{path}.{k}")) is not None), None)
    if isinstance(value, list):
        return next((found for i, v in enumerate(value)
                     if (found := _type_problem(v, f"{path}[{i}]", True)) is not None), None)
    if isinstance(value, bool):
        return f"{path}: {value!r} is a boolean, not a number"
    if isinstance(value, str) and ((in_list and not path.startswith(_TEXT_LISTS)) or _reads_as_number(value)):
        return f"{path}: {value!r} is a string, not a number"
    return None


def _reads_as_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _field_problem(part: str, check) -> str | None:
    """What `check()` (a part's import) refuses, under `part`'s name, or None."""
    try:
        check()
    except FieldError as exc:
        return f"{part}.{exc}"
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        return f"{part}: {exc}"
    return None


def _non_finite(value: Any, path: str) -> str | None:
    """The first number under `value` that is not finite, as 'path is NaN', or None."""
    if isinstance(value, Mapping):
        return next((found for k, v in value.items() if (found := _non_finite(v, f"{path}.{k}")) is not None), None)
    if isinstance(value, list):
        return next((found for i, v in enumerate(value) if (found := _non_finite(v, f"{path}[{i}]")) is not None),
                    None)
    unset = path.startswith(UNSET_PARTS)
    if value is None:
        return None if unset else f"{path} is null"
    if isinstance(value, float) and not math.isfinite(value) and not (unset and math.isnan(value)):
        return f"{path} is {'NaN' if math.isnan(value) else value}"
    return None


def _beliefs_problem(handling: Mapping) -> str | None:
    """Whether the contact beliefs and approach models (format 2) have their shapes, and every
    active belief a positive std and a symmetric positive definite covariance."""
    arrays = {}
    for group, layout in (("beliefs", belief_layout(MAX_CONTACTS)), ("approach", approach_state_layout(MAX_CONTACTS))):
        x = layout.zeros()
        for name in layout.names:
            expected = layout.view(x, name).shape
            try:
                value = np.asarray((handling.get(group) or {})[name], dtype=float)
            except KeyError:
                return f"contact_handling.{group}: no {name!r}"
            except (TypeError, ValueError):
                value = None
            if value is None or value.shape != expected:
                return f"contact_handling.{group}.{name} is not an array of shape {expected}"
            arrays[f"{group}.{name}"] = value
    for i in np.flatnonzero(arrays["beliefs.active"] > 0.5):
        if not _spd(arrays["beliefs.covariance"][i]):
            return f"contact_handling.beliefs.covariance[{i}] is not symmetric positive definite"
        if not (arrays["beliefs.std"][i] > 0).all():
            return f"contact_handling.beliefs.std[{i}] is not positive"
    return None


def _law_problem(controller_state: Mapping, law) -> str | None:
    """Whether `controller_state` fits `law`, and its forward models are mixtures."""
    if not law.LEARNED.size:        # it learns nothing (fixed_gmm's model is a parameter)
        return None
    try:
        vector = law.import_learned_state(controller_state)
    except FieldError as exc:
        return f"controller_state.{exc}"
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        return f"controller_state: {exc}"
    base = getattr(law, "base", law)         # a transition blend learns what its base law learns
    models = base.models(vector) if hasattr(base, "models") else {}
    for mode, model in models.items():
        gmm = model.gmm
        if not getattr(gmm, "n_components_", 0):
            continue
        where = f"controller_state: mode {mode}'s forward model"
        weights = gmm.weights_
        if not (weights > 0).all() or abs(weights.sum() - 1.0) > _WEIGHT_SUM_TOLERANCE:
            return f"{where}: mixture weights {np.round(weights, 6).tolist()} are not positive summing to 1"
        for j, covariance in enumerate(gmm.covariances_):
            if not _spd(covariance):
                return f"{where}: the covariance of component {j} is not symmetric positive definite"
    return None


def _spd(matrix: np.ndarray) -> bool:
    if not np.allclose(matrix, matrix.T, rtol=1e-9, atol=1e-12):
        return False
    try:
        np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        return False
    return True
