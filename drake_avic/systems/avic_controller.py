"""AVICController: the task-space controller hosting the AVIC law (`eq:final_control_eq`).

The machinery is `TaskSpaceController`'s; the law is `laws.avic.AVICLaw`. On top
of the common ports it has the inputs `mode` (the active contact mode; unconnected:
mode 0) and `force_max_stiffness` (> 0.5 holds Kmax), and the outputs `lambda`,
`predicted_wrench` (6) and `prediction_error`. The learned forward models are the
law's attributes: `reset()` between trials keeps them; `export_learned_state()` /
`import_learned_state()` carry them through `learned_state.json`.
"""
from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from drake_avic.core.laws.avic import AVICLaw
from drake_avic.systems.task_space_controller import TaskSpaceController


class AVICController(TaskSpaceController):
    def __init__(self, plant: MultibodyPlant, law: AVICLaw, period_s: float = 1e-3,
                 nominal_posture: np.ndarray | None = None, nullspace_stiffness: float = 20.0,
                 nullspace_damping: float = 4.0, compensate_gravity: bool = True) -> None:
        if not isinstance(law, AVICLaw):
            raise TypeError(f"AVICController hosts an AVICLaw, got {type(law).__name__}")
        super().__init__(plant, law, period_s, nominal_posture, nullspace_stiffness, nullspace_damping,
                         compensate_gravity=compensate_gravity)

    def export_learned_state(self) -> dict:
        return self.law.export_learned_state()

    def import_learned_state(self, state: dict) -> None:
        self.law.import_learned_state(state)
