"""The learned state: what the controller stack learns, carried from trial to trial.

Each part is a fixed-size vector of named discrete state in one system's Context (its layout
is the system's): the learned state of a run is the Context's state at the end of a trial, and
the next trial's Context starts from it. By name:

    controller       the law's LEARNED (AVIC: one IGMM forward model per mode; BAC: its gains)
    mode_library     the ModeDetector's library (subcluster centroids and counts per mode)
    contact_beliefs  the ContactAnticipator's Kalman beliefs (means, covariances, kinds, ...)
    approach_models  its approach-velocity models and commanded/measured speed ratios

The transition schedule is not learned: it follows from the beliefs and approach models at the
start of each trial and enters the Context as the retimer's parameter (`write`).
`learned_state.json` holds the named dumps of these vectors (`dump`, `load`); `problem` says
what makes one unusable (a non-finite number, a wrong shape, a mixture that is not one), so that
such a state is neither resumed from nor written.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from pydrake.systems.framework import Context

from drake_avic.controllers import ControllerStack
from drake_avic.core.estimators.contact_beliefs import MAX_CONTACTS, belief_layout
from drake_avic.core.learning.contact_learning import approach_state_layout

FORMAT = 2
READABLE_FORMATS = (1, 2)     # format 1: the objects' own dumps, before the learned state was arrays
PARTS = ("controller_state", "mode_library", "contact_handling")
# Where NaN marks a value not learned yet, written as null: an approach model's regression before
# its second impact, a contact's speed ratio before it is trusted (format 1: the models' dumps).
UNSET_PARTS = ("contact_handling.approach.command_ratio", "contact_handling.approach.models",
               "contact_handling.approach_models")
_WEIGHT_SUM_TOLERANCE = 1e-6


def read(controls: ControllerStack, root_context: Context) -> dict[str, np.ndarray]:
    """The learned state in (a finished trial's) `root_context`, by name (copies)."""
    c = controls.controller
    out = {"controller": c.learned(c.GetMyContextFromRoot(root_context))}
    md = controls.mode_detector
    if md is not None:
        out["mode_library"] = md.library_state(md.GetMyContextFromRoot(root_context))
    a = controls.anticipator
    if a is not None:
        out["contact_beliefs"], out["approach_models"] = a.learned_state(a.GetMyContextFromRoot(root_context))
    return out


def write(controls: ControllerStack, root_context: Context, learned: Mapping[str, np.ndarray]) -> None:
    """Start `root_context` from `learned` (parts it lacks keep the Context's defaults: nothing
    learned yet) and, with contact handling, set the trial's transition schedule from it."""
    c = controls.controller
    if "controller" in learned:
        c.set_learned(c.GetMyMutableContextFromRoot(root_context), learned["controller"])
    md = controls.mode_detector
    if md is not None and "mode_library" in learned:
        md.set_library_state(md.GetMyMutableContextFromRoot(root_context), learned["mode_library"])
    learner, a = controls.contact_learner, controls.anticipator
    if learner is not None:
        if "contact_beliefs" in learned:
            learner.load_arrays(learned["contact_beliefs"], learned["approach_models"])
        schedule = learner.start_trial(controls.plan)     # makes the approach models of new collisions
        retimer = controls.plan_source
        retimer.set_schedule(retimer.GetMyMutableContextFromRoot(root_context), schedule)
        a.set_learned_state(a.GetMyMutableContextFromRoot(root_context), learner.belief_array(),
                            learner.approach_array())


def dump(controls: ControllerStack, learned: Mapping[str, np.ndarray]) -> dict:
    """The JSON-able named dumps of `learned` (`learned_state.json`'s parts)."""
    c, md, learner = controls.controller, controls.mode_detector, controls.contact_learner
    out = {"controller_state": c.law.export_learned_state(learned.get("controller", c.law.initial_learned())),
           "mode_library": None, "contact_handling": None}
    if md is not None and "mode_library" in learned:
        out["mode_library"] = md.library_from_state(learned["mode_library"]).to_dict()
    if learner is not None:
        if "contact_beliefs" in learned:
            learner.load_arrays(learned["contact_beliefs"], learned["approach_models"])
        handling = out["contact_handling"] = learner.to_dict()
        for key in ("command_ratio", "models"):         # NaN: not learned yet (UNSET_PARTS)
            handling["approach"][key] = _nan_as_none(handling["approach"][key])
    return out


def _nan_as_none(value: Any) -> Any:
    """Lists with NaN as None (an infinity stays, for `problem` to refuse)."""
    if isinstance(value, list):
        return [_nan_as_none(v) for v in value]
    return None if isinstance(value, float) and math.isnan(value) else value


def load(controls: ControllerStack, state: Mapping) -> dict[str, np.ndarray]:
    """The learned vectors of a `learned_state.json`'s content (format 1 or 2). Raises
    ValueError (naming the format) for another format, and the parts' own errors
    (KeyError, ValueError, TypeError...) when a dump does not fit this controller stack."""
    version = state.get("format", 1)
    if version not in READABLE_FORMATS:
        raise ValueError(f"format {version!r} is not one this version reads {READABLE_FORMATS}")
    out = {"controller": controls.controller.import_learned_state(state.get("controller_state") or {})}
    md, learner = controls.mode_detector, controls.contact_learner
    if md is not None and state.get("mode_library"):
        out["mode_library"] = md.library_state_from_dict(state["mode_library"])
    if learner is not None and state.get("contact_handling"):
        learner.import_state(state["contact_handling"])
        out["contact_beliefs"], out["approach_models"] = learner.belief_array(), learner.approach_array()
    return out


def problem(state: Mapping, law=None) -> str | None:
    """What makes a learned_state.json's content unusable, naming the part, or None: a number
    that is not finite (null or NaN only in UNSET_PARTS), contact beliefs of inconsistent shapes
    or with a covariance that is not symmetric positive definite, and, with the controller's
    `law`, a controller state that does not fit it or a forward model whose mixture weights are
    not positive summing to 1 or whose covariances are not symmetric positive definite."""
    for key in PARTS:          # a part that is null: this controller stack has none
        if state.get(key) is not None and (found := _non_finite(state[key], key)) is not None:
            return found
    handling = state.get("contact_handling")
    if handling and handling.get("format") == 2:
        if (found := _beliefs_problem(handling)) is not None:
            return found
    return _law_problem(state.get("controller_state") or {}, law) if law is not None else None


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
