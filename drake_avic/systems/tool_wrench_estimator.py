"""ToolWrenchEstimator: the wrench on the tool of a real arm, with the simulated sensor's conventions.

The same signal as `WrenchSensor`'s: [force; torque] the environment exerts on the tool,
world frame, torque about the sensor origin on the tool's top face. Two sources:

- `external_torque` (default): the driver's external joint torques τ_ext (lcmt_iiwa_status
  `joint_torque_external`, which has Drake's sign). τ_ext = J_Sᵀ F_S with J_S the spatial
  Jacobian of the sensor frame's origin, so F_S is the least-squares solution of that
  7 × 6 system (the arm is redundant; away from singularities the solution is exact).
- `ft_sensor`: a force–torque sensor's wrench, the environment's on the tool expressed in
  the sensor frame S, rotated into the world with R_WS(q).

Tare: over the first `tare_s` of the run the output is zero and the raw estimate is
averaged; from then on that bias is subtracted (it holds the payload's model error and the
sensor's offset at the start pose; the arm is at rest there, as every plan starts at rest).
Then the same first-order low-pass filter as the simulated sensor (`low_pass_alpha`).
Discrete state [wrench (6) | bias sum (6) | samples (1)], updated every `period_s`;
the `wrench` output is its first slice (a zero-order hold).
"""
from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, EventStatus, InputPort, LeafSystem, OutputPort

from drake_avic.core.low_pass import low_pass_alpha, low_pass_into
from drake_avic.systems.scratch import declare_scratch, scratch
from drake_avic.systems.state_outputs import SUCCEEDED

SOURCES = ("external_torque", "ft_sensor")
_WRENCH, _BIAS, _COUNT = slice(0, 6), slice(6, 12), 12


class ToolWrenchEstimator(LeafSystem):
    """The wrench on the tool of the real arm, with the simulated sensor's conventions: from the
    external joint torques (`source="external_torque"`) or a force-torque sensor's wrench
    (`source="ft_sensor"`), tared, low-passed, at `period_s`.

    Memory: one discrete state group [wrench (6) | bias sum (6) | samples (1)]; no parameters; a
    scratch plant Context per Context (a cache entry, `systems.scratch`). The measurement input
    is the source's:

    .. pydrake_system::

        name: ToolWrenchEstimator
        input_ports:
        - robot_state
        - torque_external (source external_torque)
        - sensor_wrench (source ft_sensor)
        output_ports:
        - wrench
    """

    def __init__(self, plant: MultibodyPlant, source: str = "external_torque", period_s: float = 1e-3,
                 cutoff_hz: float = 0.0, tare_s: float = 0.1, sensor_frame_name: str = "ft_sensor") -> None:
        super().__init__()
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
        self._plant = plant
        self._plant_context_entry = declare_scratch(self, "scratch plant context", plant.CreateDefaultContext)
        self._frame = plant.GetFrameByName(sensor_frame_name)
        self._source = source
        self._alpha = low_pass_alpha(cutoff_hz, period_s)
        self._tare_s = tare_s
        n = plant.num_positions()
        self._robot_state_port = self.DeclareVectorInputPort("robot_state", 2 * n)
        if source == "external_torque":
            self._measurement_port = self.DeclareVectorInputPort("torque_external", n)
        else:
            self._measurement_port = self.DeclareVectorInputPort("sensor_wrench", 6)
        self._state_index = self.DeclareDiscreteState(13)
        self._wrench_port = self.DeclareVectorOutputPort("wrench", 6, self.CalcWrench,
                                     prerequisites_of_calc={self.discrete_state_ticket(self._state_index)})
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self.CalcSample)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_robot_state_input_port(self) -> InputPort:
        return self._robot_state_port

    def get_measurement_input_port(self) -> InputPort:
        """The source's measurement: `torque_external` or `sensor_wrench`."""
        return self._measurement_port

    def get_wrench_output_port(self) -> OutputPort:
        return self._wrench_port

    def raw_wrench(self, context) -> np.ndarray:
        """The untared, unfiltered [force; torque] on the tool (world frame, about the sensor origin)."""
        plant, S, W = self._plant, self._frame, self._plant.world_frame()
        ctx = scratch(self._plant_context_entry, context)               # this Context's own
        x = self._robot_state_port.Eval(context)
        plant.SetPositions(ctx, x[:plant.num_positions()])
        measured = self._measurement_port.Eval(context)
        if self._source == "ft_sensor":
            R_WS = S.CalcPoseInWorld(ctx).rotation().matrix()
            return np.concatenate([R_WS @ measured[:3], R_WS @ measured[3:]])
        J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, S, np.zeros(3), W, W)
        F = np.linalg.lstsq(J.T, measured, rcond=None)[0]           # [torque; force], Drake's order
        return np.concatenate([F[3:], F[:3]])

    def CalcSample(self, context, discrete_state) -> EventStatus:
        raw = self.raw_wrench(context)
        x = context.get_discrete_state(self._state_index).value().copy()
        if context.get_time() < self._tare_s - 1e-9:
            x[_BIAS] += raw
            x[_COUNT] += 1.0
        else:
            bias = x[_BIAS] / x[_COUNT] if x[_COUNT] > 0 else np.zeros(6)
            low_pass_into(x[_WRENCH], raw - bias, self._alpha)
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)
        return SUCCEEDED

    def CalcWrench(self, context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._state_index).value()[_WRENCH])
