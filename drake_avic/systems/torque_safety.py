"""TorqueSafety: between the controller stack and the iiwa's torque command on the real arm.

Every tick it checks, in this order (`core.safety.STOP_REASONS`): the watchdog (the status
timestamp has not changed for `watchdog_s`), the joint limits, the workspace box (the tool
frame's origin) and the external joint torques. The first that fails stops the controller
for good: from then on the command is the damped hold τ = −D v (the torque-only driver adds
gravity compensation), and `stop_reason` holds the guard's code for the run to end on.
Every command, the hold included, is rate limited (`torque_rate_N_m_per_tick`). With
`dry_run` the command is zero throughout while everything else runs.

Discrete state [torque (7) | status time (1) | last fresh status at (1) | stop reason (1) |
stopped at (1)], updated every `period_s`. The `torque` output is the command of this tick,
a pure function of the state and the inputs (fed through, so the safety layer adds no tick
of delay); the update stores it as the next tick's previous command.
"""
from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, EventStatus, InputPort, LeafSystem, OutputPort

from drake_avic.core.safety import WATCHDOG, SafetyLimits, guard, rate_limited
from drake_avic.systems.scratch import declare_scratch, scratch
from drake_avic.systems.state_outputs import SUCCEEDED

_TORQUE, _STATUS_T, _FRESH_T, _REASON, _STOP_T = slice(0, 7), 7, 8, 9, 10


class TorqueSafety(LeafSystem):
    """The guards between the controller stack and the iiwa's torque command on the real arm
    (watchdog, joint limits, workspace box, external torques; then the damped hold), rate
    limited, at `period_s`.

    Memory: one discrete state group [torque (7) | status time | last fresh status at | stop
    reason | stopped at]; no parameters; a scratch plant Context per Context (a cache entry,
    `systems.scratch`).

    .. pydrake_system::

        name: TorqueSafety
        input_ports:
        - torque_desired
        - robot_state
        - torque_external
        - status_time
        output_ports:
        - torque
        - stop_reason
    """

    def __init__(self, plant: MultibodyPlant, limits: SafetyLimits, workspace: tuple[np.ndarray, np.ndarray],
                 period_s: float = 1e-3, dry_run: bool = False, tool_frame_name: str = "tool_body") -> None:
        super().__init__()
        self._plant = plant
        self._plant_context_entry = declare_scratch(self, "scratch plant context", plant.CreateDefaultContext)
        self._frame = plant.GetFrameByName(tool_frame_name)
        self._limits = limits
        self._lower, self._upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        self._box = (np.asarray(workspace[0], float), np.asarray(workspace[1], float))
        self._tau_ext_limit = np.asarray(limits.external_torque_limit_N_m, float)
        self._dry_run = dry_run
        n = plant.num_positions()
        self._n = n
        self._torque_desired_port = self.DeclareVectorInputPort("torque_desired", n)
        self._robot_state_port = self.DeclareVectorInputPort("robot_state", 2 * n)
        self._torque_external_port = self.DeclareVectorInputPort("torque_external", n)
        self._status_time_port = self.DeclareVectorInputPort("status_time", 1)
        initial = np.zeros(n + 4)
        initial[_STATUS_T] = -1.0                                # any first status is fresh
        self._state_index = self.DeclareDiscreteState(initial)
        ticket = {self.discrete_state_ticket(self._state_index)}
        self._torque_port = self.DeclareVectorOutputPort("torque", n, self.CalcTorque)
        self._stop_reason_port = self.DeclareVectorOutputPort("stop_reason", 1, self.CalcStopReason,
                                                              prerequisites_of_calc=ticket)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcUpdate)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_torque_desired_input_port(self) -> InputPort:
        return self._torque_desired_port

    def get_robot_state_input_port(self) -> InputPort:
        return self._robot_state_port

    def get_torque_external_input_port(self) -> InputPort:
        return self._torque_external_port

    def get_status_time_input_port(self) -> InputPort:
        return self._status_time_port

    def get_torque_output_port(self) -> OutputPort:
        return self._torque_port

    def get_stop_reason_output_port(self) -> OutputPort:
        return self._stop_reason_port

    def _decide(self, context) -> np.ndarray:
        """This tick's new state; its first slice is the command."""
        x = context.get_discrete_state(self._state_index).value().copy()
        t, n, lim = context.get_time(), self._n, self._limits
        status_t = float(self._status_time_port.Eval(context)[0])
        if status_t != x[_STATUS_T]:
            x[_STATUS_T], x[_FRESH_T] = status_t, t
        state = self._robot_state_port.Eval(context)
        q, v = state[:n], state[n:]
        if x[_REASON] == 0:
            if t - x[_FRESH_T] >= lim.watchdog_s - 1e-9:
                reason = WATCHDOG
            else:
                plant_context = scratch(self._plant_context_entry, context)     # this Context's own
                self._plant.SetPositions(plant_context, q)
                p_tool = self._frame.CalcPoseInWorld(plant_context).translation()
                reason = guard(q, self._lower, self._upper, lim.joint_limit_margin_rad, p_tool, *self._box,
                               self._torque_external_port.Eval(context), self._tau_ext_limit)
            if reason:
                x[_REASON], x[_STOP_T] = reason, t
        if self._dry_run:
            desired = np.zeros(n)
        elif x[_REASON]:
            desired = -lim.hold_damping_N_m_s * v
        else:
            desired = self._torque_desired_port.Eval(context)
        x[_TORQUE] = rate_limited(x[_TORQUE], desired, lim.torque_rate_N_m_per_tick)
        return x

    def CalcTorque(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._decide(context)[_TORQUE])

    def CalcStopReason(self, context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._state_index).value()[_REASON:_REASON + 1])

    def CalcUpdate(self, context, discrete_state) -> EventStatus:
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(self._decide(context))
        return SUCCEEDED

    def stopped(self, context) -> tuple[int, float]:
        """(stop reason code, when it stopped) from this system's Context; (0, nan) while running."""
        x = context.get_discrete_state(self._state_index).value()
        return int(x[_REASON]), float(x[_STOP_T]) if x[_REASON] else float("nan")
