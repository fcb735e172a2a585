"""ModeDetector: learn and recognise contact modes online (Algorithm 1; docs/architecture.md).

A thin Drake wrapper around `core.events.mode_detection.TransitionDetector` and its
`core.estimators.modes.ModeLibrary` (BIRCH on the friction feature ‖F_t‖/R). Sampled at
the control rate; the outputs are its discrete state (zero-order hold).

Inputs: `measured_force` (3, the external force on the tool), `tool_velocity` (6),
`tool_pose` (6), `prediction_error` (1, the AVIC forward model's), `force_axes`
(3, the plan's; optional), `force_noise_std` (1, the ForceConditioner's, whose
low-passed force is then `measured_force`; optional: 0). The normal force R is the measured force along
`contact_normal` (the table's +z), the tangential force the rest less the force
the plan commands on its force-controlled axes (a press into a wall is not friction). Outputs: `mode`, `confidence`,
`runner_up_confidence`, `in_detection` (1 each; mode −1 before the first decision, all 0
before the first tick).

Everything it remembers is discrete state, in four groups: the outputs, the
detector's memory (`TransitionDetector.MEMORY`), the trial's decisions
(`decision_buffer`, `DetectorParams.max_decisions` rows) and the mode library
(`ModeLibrary.state_`, named by `state_layout`). A new Context is a new trial
with the library the system was built with; carry a library from trial to
trial with `library_state` / `set_library_state`.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, EventStatus, InputPort, LeafSystem

from drake_avic.core.estimators.modes import ModeLibrary
from drake_avic.core.events.mode_detection import (DetectorParams, TransitionDetector, decision_buffer,
                                                   decisions_from_buffer, record_decision)
from drake_avic.systems.state_outputs import SUCCEEDED, declare_state_outputs

_NOT_PRESSED = np.zeros(3)
_OUTPUTS = ("mode", "confidence", "runner_up_confidence", "in_detection")


class ModeDetector(LeafSystem):
    """Contact modes learned and recognised online (Algorithm 1, `alg:control`; the friction
    feature ‖F_t‖/R of `eq:mu_f_R`, `sec:probform-moderecog`), at `period_s`.

    Memory: four discrete state groups, the outputs (the `signals`), the detector's `memory`
    (`TransitionDetector.MEMORY`), the trial's `decisions` and the mode `library` (learned,
    carried from trial to trial); no parameters.

    .. pydrake_system::

        name: ModeDetector
        input_ports:
        - measured_force
        - tool_velocity
        - tool_pose
        - prediction_error
        - force_axes
        - force_noise_std
        output_ports:
        - mode
        - confidence
        - runner_up_confidence
        - in_detection
        - signals
    """

    def __init__(self, library: ModeLibrary, params: DetectorParams | None = None, period_s: float = 1e-3,
                 contact_normal=(0.0, 0.0, 1.0)) -> None:
        """`library`: the library's parameters, and its learned state (if any) as the default."""
        super().__init__()
        self.library = library
        self._detector = TransitionDetector(library, params, period_s)
        self._normal = np.asarray(contact_normal, dtype=float) / np.linalg.norm(contact_normal)
        self._output_rows = np.array([self._detector.MEMORY[name].start      # the outputs' rows of the memory
                                      for name in ("mode", "confidence", "runner_up", "in_detection")])
        self._force_port = self.DeclareVectorInputPort("measured_force", 3)
        self._velocity_port = self.DeclareVectorInputPort("tool_velocity", 6)
        self._position_port = self.DeclareVectorInputPort("tool_pose", 6)
        self._error_port = self.DeclareVectorInputPort("prediction_error", 1)
        self._axes_port = self.DeclareVectorInputPort("force_axes", 3)
        self._noise_port = self.DeclareVectorInputPort("force_noise_std", 1)
        self._outputs, self.signal_slices = declare_state_outputs(self, {name: 1 for name in _OUTPUTS})
        self._memory = self.DeclareDiscreteState(self._detector.initial_memory())
        self._decisions = self.DeclareDiscreteState(decision_buffer(self._detector.params.max_decisions))
        self._library = self.DeclareDiscreteState(
            library.state_ if hasattr(library, "state_") else library.empty_state())
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcDetection)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_measured_force_input_port(self) -> InputPort:
        return self._force_port

    def get_tool_velocity_input_port(self) -> InputPort:
        return self._velocity_port

    def get_tool_pose_input_port(self) -> InputPort:
        return self._position_port

    def get_prediction_error_input_port(self) -> InputPort:
        return self._error_port

    def get_force_axes_input_port(self) -> InputPort:
        return self._axes_port

    def get_force_noise_std_input_port(self) -> InputPort:
        return self._noise_port

    def CalcDetection(self, context: Context, discrete_state) -> EventStatus:
        """One tick of the detector on the state groups, in place (they start as the current state)."""
        memory = discrete_state.get_mutable_value(self._memory)
        library = discrete_state.get_mutable_value(self._library)
        error = self._error_port.Eval(context)[0] if self._error_port.HasValue(context) else 0.0
        pressed = self._axes_port.Eval(context) if self._axes_port.HasValue(context) else _NOT_PRESSED
        noise = self._noise_port.Eval(context)[0] if self._noise_port.HasValue(context) else 0.0
        decision = self._detector.step(
            memory, library, context.get_time(), self._position_port.Eval(context)[:3],
            self._velocity_port.Eval(context)[:3], self._force_port.Eval(context), self._normal, float(error),
            pressed, noise)
        if decision is not None:
            record_decision(discrete_state.get_mutable_value(self._decisions), decision)
        discrete_state.get_mutable_value(self._outputs)[:] = memory[self._output_rows]
        return SUCCEEDED

    @property
    def params(self) -> DetectorParams:
        """The detector's thresholds."""
        return self._detector.params

    # ------------------------------------------------------------------ accessors (this system's context)
    def decisions(self, context: Context) -> list[dict]:
        """The trial's decisions so far, as summary.json `modes` lists them."""
        return decisions_from_buffer(context.get_discrete_state(self._decisions).value())

    def mode_count(self, context: Context) -> int:
        return self.library_from_state(self.library_state(context)).mode_count

    def library_state(self, context: Context) -> np.ndarray:
        """A copy of the mode library's state array (what a next trial starts from)."""
        return context.get_discrete_state(self._library).value().copy()

    def set_library_state(self, context: Context, state: np.ndarray) -> None:
        self.library_from_state(state)             # checks the size
        context.SetDiscreteState(self._library, np.asarray(state, dtype=float))

    def library_from_state(self, state: np.ndarray) -> ModeLibrary:
        """A ModeLibrary with this system's parameters over a copy of `state`."""
        return ModeLibrary(**self.library.get_params()).set_state(state)

    def library_state_from_dict(self, data: dict) -> np.ndarray:
        """The state array of a learned_state.json `mode_library` (ModeLibrary.to_dict, version 1 or 2)."""
        return self.library.state_from_dict(data)

    # --- learned.LearningSystem: the mode library, from trial to trial -------------------
    learned_part = "mode_library"

    def learned_groups(self) -> dict[str, int]:
        return {"library": self._library}

    def dump_learned(self, groups) -> dict:
        return self.library_from_state(groups["library"]).to_dict()

    def load_learned(self, part) -> dict[str, np.ndarray]:
        return {"library": self.library_state_from_dict(part)}
