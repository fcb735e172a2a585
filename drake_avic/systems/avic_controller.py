"""AVICController: the task-space controller hosting the AVIC law (`eq:final_control_eq`).

The machinery is `TaskSpaceController`'s; the law is `core.laws.avic.AVICLaw` (or the
`fixed_gmm` baseline's `FixedGMMLaw`), possibly blended with the transition-phase
controller (`core.laws.transition.TransitionBlendLaw`, `eq:ctrl_interp`) when contact
handling is on. On top of the common ports it has the inputs `mode` (the active
contact mode; unconnected: mode 0) and `force_max_stiffness` (> 0.5 holds Kmax),
and the outputs `lambda`, `predicted_wrench` (6) and `prediction_error`. The
forward models are its `learned` discrete state (one IGMM state per mode).
"""
from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from drake_avic.core.laws.avic import AVICLaw
from drake_avic.core.laws.transition import TransitionBlendLaw
from drake_avic.core.task_space import NullSpaceGains
from drake_avic.systems.task_space_controller import TaskSpaceController


class AVICController(TaskSpaceController):
    def __init__(self, plant: MultibodyPlant, law: AVICLaw | TransitionBlendLaw, period_s: float = 1e-3,
                 nominal_posture: np.ndarray | None = None,
                 nullspace_stiffness: float = NullSpaceGains.nullspace_stiffness,
                 nullspace_damping: float = NullSpaceGains.nullspace_damping, compensate_gravity: bool = True) -> None:
        base = law.base if isinstance(law, TransitionBlendLaw) else law
        if not isinstance(base, AVICLaw):
            raise TypeError(f"AVICController hosts an AVICLaw (possibly blended), got {type(base).__name__}")
        super().__init__(plant, law, period_s, nominal_posture, nullspace_stiffness, nullspace_damping,
                         compensate_gravity=compensate_gravity)
        self.avic_law = base

    def forward_models(self, context) -> dict:
        """The forward models by mode, as learned in `context` (copies: reading does not change it)."""
        return self.avic_law.models(self.learned(context))
