"""ContactAnticipator: where the next contact change is expected along the motion.

A thin Drake wrapper around `learning.contact_beliefs.ContactBeliefs` (one Kalman
belief per contact location; the region of anticipated transition is the
belief's covariance ellipsoid at `region_n_std` standard deviations). Inputs
`tool_pose` (6), `tool_velocity` (6) and `collision_count` (1, optional: the
CollisionDetector's; when it grows, the contact anticipated at that moment is
felt and no longer anticipated in this trial). Outputs, sampled at `period_s` (its
discrete state): `next_contact_position` (3, the belief's mean; NaN when none),
`next_contact_kind` (0 collision, 1 impact-less, −1 none), `distance_to_region`
(m along the motion to the region boundary p_c; 0 inside; −1 when none) and
`in_region` (0/1). The beliefs are the system's attribute and are updated
between trials (measurement updates, discovery, widening) by
`learning.contact_learning.ContactLearner`.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_avic.core.estimators.contact_beliefs import CONTACT_KINDS, ContactBeliefs
from drake_avic.core.motion.transition_schedule import REGION_N_STD
from drake_avic.systems.state_outputs import declare_state_outputs

_MIN_SPEED = 1e-3     # m/s: slower than this, the last direction of motion is kept
_OUTPUTS = {"next_contact_position": 3, "next_contact_kind": 1, "distance_to_region": 1, "in_region": 1}
_NOTHING_AHEAD = np.concatenate([np.full(3, np.nan), [-1.0, -1.0, 0.0]])


class ContactAnticipator(LeafSystem):
    def __init__(self, beliefs: ContactBeliefs, period_s: float = 1e-3, region_n_std: float = REGION_N_STD) -> None:
        super().__init__()
        self.beliefs = beliefs
        self.region_n_std = region_n_std
        self._direction = np.zeros(3)
        self._felt: set[str] = set()
        self._count = 0.0
        self._pose_port = self.DeclareVectorInputPort("tool_pose", 6)
        self._velocity_port = self.DeclareVectorInputPort("tool_velocity", 6)
        self._count_port = self.DeclareVectorInputPort("collision_count", 1)
        self._state, _ = declare_state_outputs(self, _OUTPUTS, _NOTHING_AHEAD)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcAnticipation)

    def reset(self) -> None:
        """A new trial: forget the direction of motion and what was felt (the beliefs are kept)."""
        self._direction = np.zeros(3)
        self._felt = set()
        self._count = 0.0

    def anticipate(self, p: np.ndarray, v: np.ndarray, collision_count: float = 0.0) -> np.ndarray:
        """The output vector for a tool at p moving with v."""
        speed = math.sqrt(v @ v)
        if speed > _MIN_SPEED:
            self._direction = v / speed
        if collision_count > self._count:           # felt: the contact we were in (or nearest) is done
            self._count = collision_count
            hits = self.beliefs.ahead(p, self._direction, self.region_n_std, exclude=self._felt,
                                      kinds="collision") if self._direction.any() else []
            if hits:
                self._felt.add(hits[0][1].name)
        hits = self.beliefs.ahead(p, self._direction, self.region_n_std,
                                  exclude=self._felt) if self._direction.any() else []
        if not hits:
            return _NOTHING_AHEAD.copy()
        distance, belief = hits[0]
        return np.concatenate([belief.mean, [float(CONTACT_KINDS.index(belief.kind)), distance,
                                             1.0 if distance == 0.0 else 0.0]])

    def CalcAnticipation(self, context, discrete_state) -> EventStatus:
        p = self._pose_port.Eval(context)[:3]
        v = self._velocity_port.Eval(context)[:3]
        count = self._count_port.Eval(context)[0] if self._count_port.HasValue(context) else 0.0
        discrete_state.get_mutable_vector(self._state).SetFromVector(self.anticipate(p, v, count))
        return EventStatus.Succeeded()
