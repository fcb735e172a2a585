"""ForceConditioner: the measured force as the event detectors see it (low-passed) and its noise floor.

A thin Drake wrapper around `core.events.force_conditioning.ForceConditioner`, sampled at
the control rate; it undoes the sensor's own low-pass filter when given its cutoff. Input
`measured_force` (3, the external force on the tool). Discrete state: `memory` (the
conditioner's `layout`: the filter, the last samples, the mean absolute difference) and the
outputs (a zero-order hold): `filtered_force` (3) and `force_noise_std` (1, σ of the filtered
force's noise per axis, N), which the CollisionDetector reads, and `raw_noise_std` (1, the
samples' own noise per axis), which the ModeDetector reads beside the measured force.
"""
from __future__ import annotations

from pydrake.systems.framework import EventStatus, InputPort, LeafSystem

from drake_avic.core.events.force_conditioning import ForceConditioner as _Conditioner
from drake_avic.core.low_pass import low_pass_alpha
from drake_avic.systems.state_outputs import SUCCEEDED, declare_state_outputs


class ForceConditioner(LeafSystem):
    """The measured force as the event detectors see it (low-passed, the sensor's own filter
    undone) and its noise floor: the core conditioner (`core.events.force_conditioning`) at
    `period_s`.

    Memory: two discrete state groups, the conditioner's `memory` (filter, last samples, mean
    absolute difference) and the outputs (the `signals`); no parameters.

    .. pydrake_system::

        name: ForceConditioner
        input_ports:
        - measured_force
        output_ports:
        - filtered_force
        - force_noise_std
        - raw_noise_std
        - signals
    """

    def __init__(self, period_s: float = 1e-3, sensor_cutoff_hz: float = 0.0) -> None:
        """`sensor_cutoff_hz`: the sensor's own first-order low-pass (0: none), undone first."""
        super().__init__()
        self.conditioner = _Conditioner(period_s, sensor_gain=low_pass_alpha(sensor_cutoff_hz, period_s))
        self._force_port = self.DeclareVectorInputPort("measured_force", 3)
        self._memory = self.DeclareDiscreteState(self.conditioner.initial_memory())
        self._outputs, self.signal_slices = declare_state_outputs(
            self, {"filtered_force": 3, "force_noise_std": 1, "raw_noise_std": 1})
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcConditioning)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_measured_force_input_port(self) -> InputPort:
        return self._force_port

    def CalcConditioning(self, context, discrete_state) -> EventStatus:
        """One tick, in place (`discrete_state` starts as the current state)."""
        c = self.conditioner
        memory = discrete_state.get_mutable_value(self._memory)
        c.update_in_place(memory, self._force_port.Eval(context))
        out = discrete_state.get_mutable_value(self._outputs)
        out[:3] = c.filtered(memory)
        out[3] = c.noise_std(memory)
        out[4] = c.raw_noise_std(memory)
        return SUCCEEDED
