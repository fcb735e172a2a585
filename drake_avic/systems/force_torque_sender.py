"""ForceTorqueSender: the simulated sensor's wrench as an `lcmt_force_torque` message, in the
sensor frame, for an LcmPublisherSystem (the simulated arm behind the messages).

Inputs `robot_state` (14) and `wrench` (6: the world-frame [force; torque] of `WrenchSensor`);
the message holds both rotated into the sensor frame S with R_WS(q), the inverse of what
`ToolWrenchEstimator` does with a real sensor's. A pure function of its inputs.
"""
from __future__ import annotations

from drake import lcmt_force_torque
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import InputPort, LeafSystem

from drake_avic.systems.scratch import declare_scratch, scratch


class ForceTorqueSender(LeafSystem):
    """The simulated sensor's world-frame wrench as an `lcmt_force_torque` message in the sensor
    frame (rotated with R_SW(q)).

    Memory: none (no state, no parameters); a scratch plant Context per Context (a cache entry,
    `systems.scratch`).

    .. pydrake_system::

        name: ForceTorqueSender
        input_ports:
        - robot_state
        - wrench
        output_ports:
        - lcmt_force_torque
    """

    def __init__(self, plant: MultibodyPlant, sensor_frame_name: str = "ft_sensor") -> None:
        super().__init__()
        self._plant = plant
        self._plant_context_entry = declare_scratch(self, "scratch plant context", plant.CreateDefaultContext)
        self._frame = plant.GetFrameByName(sensor_frame_name)
        self._robot_state_port = self.DeclareVectorInputPort("robot_state", 2 * plant.num_positions())
        self._wrench_port = self.DeclareVectorInputPort("wrench", 6)
        self.DeclareAbstractOutputPort("lcmt_force_torque", lambda: AbstractValue.Make(lcmt_force_torque()),
                                       self.CalcMessage)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_robot_state_input_port(self) -> InputPort:
        return self._robot_state_port

    def get_wrench_input_port(self) -> InputPort:
        return self._wrench_port

    def CalcMessage(self, context, output: AbstractValue) -> None:
        plant, plant_context = self._plant, scratch(self._plant_context_entry, context)   # this Context's own
        plant.SetPositions(plant_context, self._robot_state_port.Eval(context)[:plant.num_positions()])
        R_SW = self._frame.CalcPoseInWorld(plant_context).rotation().matrix().T
        w = self._wrench_port.Eval(context)
        m = lcmt_force_torque()
        m.timestamp = int(round(context.get_time() * 1e6))
        m.fx, m.fy, m.fz = R_SW @ w[:3]
        m.tx, m.ty, m.tz = R_SW @ w[3:]
        output.set_value(m)
