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
`learned_state.json` holds the named dumps of these vectors (`dump`, `load`).
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from pydrake.systems.framework import Context

from drake_avic.controllers import ControllerStack

FORMAT = 2
READABLE_FORMATS = (1, 2)     # format 1: the objects' own dumps, before the learned state was arrays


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
        out["contact_handling"] = learner.to_dict()
    return out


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
