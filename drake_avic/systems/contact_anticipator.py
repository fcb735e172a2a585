"""ContactAnticipator: where the next contact change is expected along the motion (sec:probform-kf-pred).

A thin Drake wrapper around the contact beliefs of `core.estimators.contact_beliefs`
(one Kalman belief per contact location; the region of anticipated transition is
the belief's covariance ellipsoid at `region_n_std` standard deviations).
Inputs `tool_pose` (6), `tool_velocity` (6) and `collision_count` (1, the
CollisionDetector's; optional).

Discrete state (all of it in the Context):

* `beliefs`: the learned beliefs, the fixed-size array of `belief_layout(max_contacts)`
  (names: `expected_names`, then "discovered_<k>" by index). Constant within a
  trial; set between trials (`set_learned_state`) from what `ContactLearner` learned.
* `approach`: the approach-velocity models per contact (`approach_state_layout`),
  learned state carried through the trial for the ContactLearner (not read in it).
* `memory`: `direction` (3, the last direction of motion), `felt` (max_contacts
  flags: the contacts felt in this trial, no longer anticipated), `count` (the
  collision count seen), `collision_times` (MAX_EVENTS, when the count grew; NaN
  after the last).
* the outputs, a zero-order hold: `next_contact_position` (3, the belief's mean;
  NaN when none), `next_contact_kind` (0 collision, 1 impact-less, −1 none),
  `distance_to_region` (m along the motion to the region boundary p_c; 0
  inside; −1 when none), `in_region` (0/1) and `collision_times`
  (MAX_EVENTS: the collisions felt in this trial; the TrajectoryRetimer ends the
  window in force at each).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from pydrake.systems.framework import Context, EventStatus, InputPort, LeafSystem

from drake_avic.core.events.collision_detection import MAX_EVENTS
from drake_avic.core.estimators.contact_beliefs import (
    CONTACT_KINDS, MAX_CONTACTS, ContactBeliefs, belief_layout, first_ahead)
from drake_avic.core.learning.contact_learning import ContactLearner, approach_state_layout
from drake_avic.core.layout import Layout
from drake_avic.core.motion.transition_schedule import REGION_N_STD
from drake_avic.core.vec3 import norm3
from drake_avic.systems.state_outputs import SUCCEEDED, declare_state_outputs

_MIN_SPEED = 1e-3     # m/s: slower than this, the last direction of motion is kept
_OUTPUTS = {"next_contact_position": 3, "next_contact_kind": 1, "distance_to_region": 1, "in_region": 1,
            "collision_times": MAX_EVENTS}
_NOTHING_AHEAD = np.concatenate([np.full(3, np.nan), [-1.0, -1.0, 0.0]])
_COLLISION = CONTACT_KINDS.index("collision")


class ContactAnticipator(LeafSystem):
    """Where the next contact change is expected along the motion (`sec:probform-kf-pred`): one
    Kalman belief per contact location, its region of anticipated transition the covariance
    ellipsoid at `region_n_std` standard deviations.

    Memory: four discrete state groups, the learned `beliefs` and `approach` models (constant
    within a trial, carried from trial to trial), the per-tick `memory` (direction, contacts
    felt, collision count, collision times) and the outputs (the `signals`); no parameters.

    .. pydrake_system::

        name: ContactAnticipator
        input_ports:
        - tool_pose
        - tool_velocity
        - collision_count
        output_ports:
        - next_contact_position
        - next_contact_kind
        - distance_to_region
        - in_region
        - collision_times
        - signals
    """

    def __init__(self, beliefs: ContactBeliefs, period_s: float = 1e-3, region_n_std: float = REGION_N_STD,
                 expected_names: Sequence[str] | None = None, max_contacts: int = MAX_CONTACTS, *,
                 learner: ContactLearner | None = None) -> None:
        """`beliefs` are the default (first trial's) beliefs; `expected_names` (default: their
        names) name the first entries of the belief array. `learner` (default: one over `beliefs`)
        learns between trials (`ControllerStack.end_trial`) and turns the learned groups into
        learned_state.json's part and back; it is never used in a callback, and always starts
        from the arrays it is given."""
        super().__init__()
        self.learner = learner or ContactLearner(beliefs, region_n_std=region_n_std, max_contacts=max_contacts)
        self.region_n_std = float(region_n_std)
        self.expected_names = tuple(beliefs.names if expected_names is None else expected_names)
        self.max_contacts = int(max_contacts)
        self.belief_layout = belief_layout(self.max_contacts)
        self.memory_layout = Layout(direction=3, felt=self.max_contacts, count=1, collision_times=MAX_EVENTS)
        # The memory's parts and the belief means, indexed without dict lookups per tick.
        at = self.memory_layout.slices
        self._direction_at, self._felt_at, self._times_at = at["direction"], at["felt"], at["collision_times"]
        self._count_at = at["count"].start
        self._belief_mean, self._belief_kind = (self.belief_layout.slices[name] for name in ("mean", "kind"))
        memory = self.memory_layout.zeros()
        self.memory_layout.set(memory, "collision_times", np.full(MAX_EVENTS, np.nan))
        self._pose_port = self.DeclareVectorInputPort("tool_pose", 6)
        self._velocity_port = self.DeclareVectorInputPort("tool_velocity", 6)
        self._count_port = self.DeclareVectorInputPort("collision_count", 1)
        self._beliefs = self.DeclareDiscreteState(beliefs.to_array(self.expected_names, self.max_contacts))
        self._approach = self.DeclareDiscreteState(approach_state_layout(self.max_contacts).zeros())
        self._memory = self.DeclareDiscreteState(memory)
        self._outputs, self.signal_slices = declare_state_outputs(self, _OUTPUTS, np.concatenate([_NOTHING_AHEAD,
                                                                                 np.full(MAX_EVENTS, np.nan)]))
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcAnticipation)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_tool_pose_input_port(self) -> InputPort:
        return self._pose_port

    def get_tool_velocity_input_port(self) -> InputPort:
        return self._velocity_port

    def get_collision_count_input_port(self) -> InputPort:
        return self._count_port

    def learned_state(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        """(belief array, approach array) of this system's context (copies)."""
        return tuple(context.get_discrete_state(i).value().copy() for i in (self._beliefs, self._approach))

    def memory(self, context: Context) -> np.ndarray:
        """The per-tick memory of this system's context (a copy)."""
        return context.get_discrete_state(self._memory).value().copy()

    def set_learned_state(self, context: Context, beliefs: np.ndarray, approach: np.ndarray) -> None:
        """The learned state a new trial starts from (between trials)."""
        context.SetDiscreteState(self._beliefs, np.asarray(beliefs, dtype=float))
        context.SetDiscreteState(self._approach, np.asarray(approach, dtype=float))

    # --- learned.LearningSystem: the beliefs and approach models, from trial to trial ----
    learned_part = "contact_handling"

    def learned_groups(self) -> dict[str, int]:
        return {"beliefs": self._beliefs, "approach": self._approach}

    def dump_learned(self, groups) -> dict:
        self.learner.load_arrays(groups["beliefs"], groups["approach"])
        return self.learner.to_dict()

    def load_learned(self, part) -> dict[str, np.ndarray]:
        self.learner.import_state(part)
        return {"beliefs": self.learner.belief_array(), "approach": self.learner.approach_array()}

    def anticipate(self, beliefs: np.ndarray, memory: np.ndarray, p: np.ndarray, v: np.ndarray,
                   collision_count: float, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(outputs, next memory) for a tool at p moving with v at time t (pure)."""
        memory = np.array(memory, dtype=float)
        out = np.empty(_NOTHING_AHEAD.size + MAX_EVENTS)
        self._anticipate_in_place(beliefs, memory, out, p, v, collision_count, t)
        return out, memory

    def _anticipate_in_place(self, beliefs: np.ndarray, memory: np.ndarray, out: np.ndarray, p: np.ndarray,
                             v: np.ndarray, collision_count: float, t: float) -> None:
        """`anticipate` writing the next memory over `memory` and the outputs into `out`."""
        vx, vy, vz = v.tolist()
        speed = norm3((vx, vy, vz))
        direction, felt, times = memory[self._direction_at], memory[self._felt_at], memory[self._times_at]
        if speed > _MIN_SPEED:
            direction[:] = vx / speed, vy / speed, vz / speed
        moving = any(direction.tolist())
        if collision_count > memory[self._count_at]:   # felt: the contact we were in (or nearest) is done
            memory[self._count_at] = collision_count
            k = int(np.count_nonzero(~np.isnan(times)))
            if k >= len(times):
                raise RuntimeError(f"contact anticipation: more than {len(times)} collisions in one trial "
                                   f"(at t = {t:.3f} s)")
            times[k] = t
            hit = first_ahead(beliefs, p, direction, self.region_n_std, felt > 0, _COLLISION) if moving else None
            if hit is not None:
                felt[hit[0]] = 1.0
        hit = first_ahead(beliefs, p, direction, self.region_n_std, felt > 0) if moving else None
        out[_NOTHING_AHEAD.size:] = times
        if hit is None:
            out[:_NOTHING_AHEAD.size] = _NOTHING_AHEAD
            return
        i, distance = hit
        start = self._belief_mean.start + 3 * i
        out[:3] = beliefs[start:start + 3]
        out[3:6] = beliefs[self._belief_kind][i], distance, 1.0 if distance == 0.0 else 0.0

    def CalcAnticipation(self, context, discrete_state) -> EventStatus:
        """One tick, in place (`discrete_state` starts as the current state; the beliefs are constant)."""
        count = self._count_port.Eval(context)[0] if self._count_port.HasValue(context) else 0.0
        self._anticipate_in_place(context.get_discrete_state(self._beliefs).get_value(),
                                  discrete_state.get_mutable_value(self._memory),
                                  discrete_state.get_mutable_value(self._outputs),
                                  self._pose_port.Eval(context)[:3], self._velocity_port.Eval(context)[:3],
                                  count, context.get_time())
        return SUCCEEDED
