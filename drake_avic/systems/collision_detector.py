"""CollisionDetector: collisions felt by the wrench sensor, online (sec:probform-kf-pred).

A thin Drake wrapper around `learning.collision_detection.CollisionDetector`,
sampled at the control rate. Inputs `tool_pose` (6), `tool_velocity` (6),
`measured_force` (3, the external force on the tool). Outputs (its discrete
state, a zero-order hold): `collision_count` (1, collisions confirmed so far
in this trial; the TrajectoryRetimer returns to the nominal speed when it
grows) and `collision_state` (1: 0 idle, 1 onset seen, 2 measuring the
impact). The measured events are the attribute `detector.events`, read by
the runner after the trial.
"""
from __future__ import annotations

from pydrake.systems.framework import EventStatus, LeafSystem

from drake_avic.core.events.collision_detection import CollisionDetector as _Detector, CollisionParams
from drake_avic.systems.state_outputs import declare_state_outputs


class CollisionDetector(LeafSystem):
    def __init__(self, params: CollisionParams | None = None, period_s: float = 1e-3) -> None:
        super().__init__()
        self.detector = _Detector(params, period_s)
        self._pose_port = self.DeclareVectorInputPort("tool_pose", 6)
        self._velocity_port = self.DeclareVectorInputPort("tool_velocity", 6)
        self._force_port = self.DeclareVectorInputPort("measured_force", 3)
        self._state, _ = declare_state_outputs(self, {"collision_count": 1, "collision_state": 1})
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcDetection)

    def reset(self) -> None:
        """A new trial: forget the history and the events."""
        self.detector.reset()

    def CalcDetection(self, context, discrete_state) -> EventStatus:
        d = self.detector
        d.step(context.get_time(), self._pose_port.Eval(context)[:3], self._velocity_port.Eval(context)[:3],
               self._force_port.Eval(context))
        confirmed = len(d.events) + (1 if d.state == 2 else 0)
        discrete_state.get_mutable_vector(self._state).SetFromVector([float(confirmed), float(d.state)])
        return EventStatus.Succeeded()
