"""ForceTorqueReceiver: an `lcmt_force_torque` message (from an LcmSubscriberSystem) as a vector.

Output `sensor_wrench` = [fx, fy, fz, tx, ty, tz] of the newest message: the wrench the
environment exerts on the tool, in the sensor frame (`ToolWrenchEstimator` rotates it into
the world, tares and filters it). A pure function of its input.
"""
from __future__ import annotations

import numpy as np
from drake import lcmt_force_torque
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem


class ForceTorqueReceiver(LeafSystem):
    """The newest `lcmt_force_torque` message as the vector [fx, fy, fz, tx, ty, tz] (sensor frame).

    Memory: none (no state, no parameters).

    .. pydrake_system::

        name: ForceTorqueReceiver
        input_ports:
        - lcmt_force_torque
        output_ports:
        - sensor_wrench
    """

    def __init__(self) -> None:
        super().__init__()
        self._message_port = self.DeclareAbstractInputPort(
            "lcmt_force_torque", AbstractValue.Make(lcmt_force_torque()))
        self.DeclareVectorOutputPort("sensor_wrench", 6, self.CalcSensorWrench)

    def CalcSensorWrench(self, context, output: BasicVector) -> None:
        m = self._message_port.Eval(context)
        output.SetFromVector(np.array([m.fx, m.fy, m.fz, m.tx, m.ty, m.tz]))
