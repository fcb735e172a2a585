"""ModeDetector: learn and recognise contact modes online (Algorithm 1; docs/architecture.md).

A thin Drake wrapper around `learning.mode_detection.TransitionDetector` and its
`learning.modes.ModeLibrary` (BIRCH on the friction feature ‖F_t‖/R). Sampled at
the control rate; the outputs are its discrete state (zero-order hold).

Inputs: `measured_force` (3, the external force on the tool), `tool_velocity` (6),
`tool_pose` (6), `prediction_error` (1, the AVIC forward model's). The normal
force R is the measured force along `contact_normal` (the table's +z), the
tangential force the rest. Outputs: `mode`, `confidence`,
`runner_up_confidence`, `in_detection` (1 each). The library and the decisions are
the system's attributes (`library`, `detector.decisions`), kept across trials.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_avic.core.events.mode_detection import DetectorParams, TransitionDetector
from drake_avic.core.estimators.modes import ModeLibrary
from drake_avic.systems.state_outputs import declare_state_outputs

_OUTPUTS = ("mode", "confidence", "runner_up_confidence", "in_detection")


class ModeDetector(LeafSystem):
    def __init__(self, library: ModeLibrary, params: DetectorParams | None = None, period_s: float = 1e-3,
                 contact_normal=(0.0, 0.0, 1.0)) -> None:
        super().__init__()
        self.library = library
        self.detector = TransitionDetector(library, params, period_s)
        self._normal = np.asarray(contact_normal, dtype=float) / np.linalg.norm(contact_normal)
        self._force_port = self.DeclareVectorInputPort("measured_force", 3)
        self._velocity_port = self.DeclareVectorInputPort("tool_velocity", 6)
        self._position_port = self.DeclareVectorInputPort("tool_pose", 6)
        self._error_port = self.DeclareVectorInputPort("prediction_error", 1)
        self._state, _ = declare_state_outputs(self, {name: 1 for name in _OUTPUTS})
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcDetection)

    def reset(self) -> None:
        """A new trial: the library (what was learned) is kept."""
        self.detector.reset()

    def CalcDetection(self, context, discrete_state) -> EventStatus:
        error = self._error_port.Eval(context)[0] if self._error_port.HasValue(context) else 0.0
        d = self.detector
        d.step(context.get_time(), self._position_port.Eval(context)[:3], self._velocity_port.Eval(context)[:3],
               self._force_port.Eval(context), self._normal, float(error))
        mode = -1.0 if d.mode is None else float(d.mode)
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            [mode, d.confidence, d.runner_up, 1.0 if d.in_detection else 0.0])
        return EventStatus.Succeeded()
