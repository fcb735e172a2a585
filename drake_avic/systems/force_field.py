"""ForceField: the H1 environments as a force on the tool (the paper's Box2D fields, on the arm).

`viscous`: F = −b(t)·v with b rising linearly from `damping_start_N_s_m` at t = 0
to `damping_end_N_s_m` at the end of the plan ("porridge" of growing viscosity),
plus an optional step of `damping_jump_N_s_m` at `damping_jump_at_s`.
`springs`: F = Σ −k_i (‖p − a_i‖ − L_i) (p − a_i)/‖p − a_i‖, springs anchored at a_i.
The force acts at the tool frame's origin; its output feeds the plant's
applied-spatial-force input, so the wrench sensor feels it like a contact.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import RigidBody
from pydrake.systems.framework import LeafSystem

from drake_avic.config import ForceField as ForceFieldSpec


def viscous_coefficient(spec: ForceFieldSpec, t: float, duration_s: float) -> float:
    """b(t) of the viscous field, N·s/m."""
    s = min(max(t / duration_s, 0.0), 1.0) if duration_s > 0 else 1.0
    jump = spec.damping_jump_N_s_m if 0.0 <= spec.damping_jump_at_s <= t else 0.0
    return spec.damping_start_N_s_m + s * (spec.damping_end_N_s_m - spec.damping_start_N_s_m) + jump


def field_force(spec: ForceFieldSpec, t: float, duration_s: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The field's force (N, world frame) on a tool at p moving with v."""
    if spec.kind == "viscous":
        return -viscous_coefficient(spec, t, duration_s) * v
    force = np.zeros(3)
    for spring in spec.springs:
        d = p - np.asarray(spring.anchor)
        length = np.linalg.norm(d)
        if length > 1e-9:
            force -= spring.stiffness_N_m * (length - spring.rest_length_m) * d / length
    return force


class ForceField(LeafSystem):
    """Inputs `body_poses`, `body_spatial_velocities` (the plant's); output `applied_spatial_force`."""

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
