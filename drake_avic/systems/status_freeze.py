"""StatusFreeze: a vector passed through until `cut_s`, then frozen, with the time it stopped at.

For tests of the real arm's watchdog: between the simulated arm and its status message it
makes the status stream stop at `cut_s` as the controller sees it (the subscriber's newest
message and its timestamp stay those of the last status before the cut). Output
`[u; t]` before `cut_s`, afterwards the last sample of it; discrete state: that sample.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem
from drake_avic.systems.state_outputs import SUCCEEDED


class StatusFreeze(LeafSystem):
    """`[u; t]` passed through until `cut_s`, then frozen at its last sample (for the tests of
    the real arm's watchdog).

    Memory: one discrete state group, the last sample `[u; t]`; no parameters.

    .. pydrake_system::

        name: StatusFreeze
        input_ports:
        - u
        output_ports:
        - y
    """

    def __init__(self, size: int, cut_s: float, period_s: float = 1e-3) -> None:
        super().__init__()
        self._cut_s = cut_s
        self._input_port = self.DeclareVectorInputPort("u", size)
        self._state_index = self.DeclareDiscreteState(size + 1)
        self.DeclareVectorOutputPort("y", size + 1, self.CalcY)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcSample)

    def _live(self, context) -> np.ndarray:
        return np.concatenate([self._input_port.Eval(context), [context.get_time()]])

    def CalcY(self, context, output: BasicVector) -> None:
        if context.get_time() < self._cut_s:
            output.SetFromVector(self._live(context))
        else:
            output.SetFromVector(context.get_discrete_state(self._state_index).value())

    def CalcSample(self, context, discrete_state) -> EventStatus:
        if context.get_time() < self._cut_s:
            discrete_state.get_mutable_vector(self._state_index).SetFromVector(self._live(context))
        return SUCCEEDED
