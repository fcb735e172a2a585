"""CollisionDetector: collisions felt by the wrench sensor, online (sec:probform-kf-pred).

A thin Drake wrapper around `core.events.collision_detection.CollisionDetector`,
sampled at the control rate. Inputs `tool_pose` (6), `tool_velocity` (6),
`measured_force` (3, the external force on the tool; the ForceConditioner's
low-passed one in the controller stack) and `force_noise_std` (1, its noise
floor; optional: 0). Its discrete state:
`memory` (the detector's fixed-size memory, `detector.layout`: reference
window, candidate, timers, the measured events) and the outputs (a zero-order
hold) `collision_count` (1, collisions confirmed so far in this trial; the
ContactAnticipator records when it grows) and `collision_state` (1: 0 idle,
1 onset seen, 2 measuring the impact). The output `contact_holds`
(MAX_EVENTS × `contact_hold.HOLD_ROW`, NaN after the last; a discrete state
group of its own, rewritten when a collision is confirmed): every confirmed
collision's confirmation time and direction of motion, for the
TrajectoryRetimer's holds. `events(context)`
decodes the measured events (read by the runner after the trial).
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, EventStatus, InputPort, LeafSystem, OutputPort

from drake_avic.core.events.collision_detection import (
    MAX_EVENTS, MEASURING, CollisionDetector as _Detector, CollisionEvent, CollisionParams)
from drake_avic.core.motion.contact_hold import HOLD_ROW
from drake_avic.systems.state_outputs import SUCCEEDED, declare_state_outputs

class CollisionDetector(LeafSystem):
    """Collisions felt by the wrench sensor, online (`sec:probform-kf-pred`): the core detector
    (`core.events.collision_detection`) sampled at `period_s`.

    Memory: three discrete state groups, the detector's `memory` (its layout: reference window,
    candidate, timers, the measured events), the outputs `collision_count` and `collision_state`
    (the `signals`), and the holds (`contact_holds`, rewritten when a collision is confirmed);
    no parameters.

    .. pydrake_system::

        name: CollisionDetector
        input_ports:
        - tool_pose
        - tool_velocity
        - measured_force
        - force_noise_std
        output_ports:
        - collision_count
        - collision_state
        - signals
        - contact_holds
    """

    def __init__(self, params: CollisionParams | None = None, period_s: float = 1e-3,
                 max_events: int = MAX_EVENTS) -> None:
        super().__init__()
        self.detector = _Detector(params, period_s, max_events)
        self._pose_port = self.DeclareVectorInputPort("tool_pose", 6)
        self._velocity_port = self.DeclareVectorInputPort("tool_velocity", 6)
        self._force_port = self.DeclareVectorInputPort("measured_force", 3)
        self._noise_port = self.DeclareVectorInputPort("force_noise_std", 1)
        self._memory = self.DeclareDiscreteState(self.detector.initial_memory())
        self._outputs, self.signal_slices = declare_state_outputs(self, {"collision_count": 1, "collision_state": 1})
        self._holds = self.DeclareDiscreteState(np.full(self.detector.max_events * HOLD_ROW.size, np.nan))
        self._contact_holds_port = self.DeclareStateOutputPort("contact_holds", self._holds)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcDetection)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_tool_pose_input_port(self) -> InputPort:
        return self._pose_port

    def get_tool_velocity_input_port(self) -> InputPort:
        return self._velocity_port

    def get_measured_force_input_port(self) -> InputPort:
        return self._force_port

    def get_force_noise_std_input_port(self) -> InputPort:
        return self._noise_port

    def get_contact_holds_output_port(self) -> OutputPort:
        return self._contact_holds_port

    def events(self, context: Context) -> list[CollisionEvent]:
        """The collisions measured so far in the trial of this system's context."""
        return self.detector.events_of(context.get_discrete_state(self._memory).value())

    def CalcDetection(self, context, discrete_state) -> EventStatus:
        """One tick, in place (`discrete_state` starts as the current state)."""
        d = self.detector
        memory = discrete_state.get_mutable_value(self._memory)
        noise = self._noise_port.Eval(context)[0] if self._noise_port.HasValue(context) else 0.0
        d.update_in_place(memory, context.get_time(), self._pose_port.Eval(context)[:3],
                          self._velocity_port.Eval(context)[:3], self._force_port.Eval(context), noise)
        phase = d.phase(memory)
        confirmed = d.n_events(memory) + (1 if phase == MEASURING else 0)
        outputs = discrete_state.get_mutable_value(self._outputs)
        if confirmed != outputs[0]:         # a collision confirmed: its hold (rare, so not every tick)
            discrete_state.get_mutable_value(self._holds)[:] = d.holds_of(memory).ravel()
        outputs[:] = confirmed, phase
        return SUCCEEDED
