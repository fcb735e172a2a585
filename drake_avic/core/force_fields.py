"""The H1 environments as a force on the tool (the paper's Box2D fields, on the arm; no Drake import).

`viscous`: F = −b(t)·v with b rising linearly from `damping_start_N_s_m` at t = 0
to `damping_end_N_s_m` at the end of the plan ("porridge" of growing viscosity),
plus an optional step of `damping_jump_N_s_m` at `damping_jump_at_s`.
`springs`: F = Σ −k_i (‖p − a_i‖ − L_i) (p − a_i)/‖p − a_i‖, springs anchored at a_i.
`ForceFieldSpec` is a scenario's `force_field` section; `systems.ForceField` applies the force.
"""
# No `from __future__ import annotations`: the scenario loader (yaml_load_typed) reads the
# dataclass fields' types, which must be types, not strings.
from dataclasses import dataclass, field

import numpy as np

__all__ = ["FORCE_FIELD_KINDS", "ForceFieldSpec", "Spring", "field_force", "viscous_coefficient"]

FORCE_FIELD_KINDS: tuple[str, ...] = ("viscous", "springs")

# Marks a field a scenario must give (the loader reports it as "missing required field").
_REQUIRED = {"required": True}


@dataclass
class Spring:
    anchor: list[float] = field(default_factory=list, metadata=_REQUIRED)  # 3, world frame
    stiffness_N_m: float = field(default=0.0, metadata=_REQUIRED)
    rest_length_m: float = 0.0


@dataclass
class ForceFieldSpec:
    kind: str = "viscous"  # "viscous" | "springs"
    damping_start_N_s_m: float = 0.0
    damping_end_N_s_m: float = 0.0
    # A step of the viscosity: b jumps by damping_jump_N_s_m at damping_jump_at_s (< 0: never).
    damping_jump_at_s: float = -1.0
    damping_jump_N_s_m: float = 0.0
    springs: list[Spring] = field(default_factory=list)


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
