"""ForceField: the force of a scenario's `force_field` (`core.force_fields`) on the tool.

The force acts at the tool frame's origin; its output feeds the plant's
applied-spatial-force input, so the wrench sensor feels it like a contact.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import RigidBody
from pydrake.systems.framework import InputPort, LeafSystem

from drake_avic.core.force_fields import ForceFieldSpec, field_force


class ForceField(LeafSystem):
    """The force of a scenario's `force_field` on the tool, at the tool frame's origin, for the
    plant's applied-spatial-force input; its inputs are the plant's body poses and velocities.

    Memory: none (no state, no parameters); the output is a pure function of time and inputs.

    .. pydrake_system::

        name: ForceField
        input_ports:
        - body_poses
        - body_spatial_velocities
        output_ports:
        - applied_spatial_force
    """

    def __init__(self, plant: MultibodyPlant, tool_body: RigidBody, spec: ForceFieldSpec,
                 duration_s: float) -> None:
        super().__init__()
        self.spec, self.duration_s = spec, duration_s
        self._body_index = tool_body.index()
        self._poses_port = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
        self._velocities_port = self.DeclareAbstractInputPort(
            "body_spatial_velocities", plant.get_body_spatial_velocities_output_port().Allocate())
        self.DeclareAbstractOutputPort(
            "applied_spatial_force", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self.CalcForce)

    # --- ports, as pydrake's systems give theirs: each name is declared once, in __init__ ----
    def get_body_poses_input_port(self) -> InputPort:
        return self._poses_port

    def get_body_spatial_velocities_input_port(self) -> InputPort:
        return self._velocities_port

    def CalcForce(self, context, output) -> None:
        i = int(self._body_index)
        p = self._poses_port.Eval(context)[i].translation()
        v = self._velocities_port.Eval(context)[i].translational()
        applied = ExternallyAppliedSpatialForce()
        applied.body_index = self._body_index
        applied.p_BoBq_B = np.zeros(3)
        applied.F_Bq_W = SpatialForce(np.zeros(3), field_force(self.spec, context.get_time(),
                                                               self.duration_s, p, v))
        output.set_value([applied])
