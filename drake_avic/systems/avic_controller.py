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
    """The `TaskSpaceController` of the AVIC law: `eq:final_control_eq` with the stiffness of
    `eq:kp_update` and λ of `eq:logistic_func`, blended with the transition-phase controller
    (`eq:ctrl_interp`, `eq:transition_ctrl_law`) when contact handling is on.

    Memory: `TaskSpaceController`'s three discrete state groups; the `learned` group holds the
    forward models, one IGMM per mode (`forward_models`). No parameters. The `transition_*`
    inputs exist with contact handling (a `TransitionBlendLaw`):

    .. pydrake_system::

        name: AVICController
        input_ports:
        - robot_state
        - plan_sample
        - measured_wrench
        - mode
        - force_max_stiffness
        - transition_alpha (with contact handling)
        - transition_stiffness (with contact handling)
        - transition_kind (with contact handling)
        output_ports:
        - joint_torques
        - stiffness
        - force_error
        - commanded_wrench
        - tool_pose
        - tool_velocity
        - lambda
        - predicted_wrench
        - prediction_error
        - signals
    """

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
