"""Blending the base controller with a transition-phase controller (`eq:ctrl_interp`).

    u = (1 − α)·u1 + α·u2

u1 is the base law's wrench (AVIC, or any other kind); u2 is the
transition-phase controller of `eq:transition_ctrl_law`,
u2 = Kp*·Δx + Kd*·Δẋ + u_ff (+ H, which the host adds to both), with
critically damped Kd* and the same force control on force-controlled axes.
α, Kp* and the kind of transition arrive each tick on the inputs
`transition_alpha` (1), `transition_stiffness` (6) and `transition_kind` (1:
0 collision, 1 impact-less) from the TrajectoryRetimer's transition schedule
(sec:transition-ctrlr): an impact-less transition gets Kmax and the base law's
u_ff; an expected collision a lowered Kp* and the base's u_ff averaged over the
blend-in, held from when α reached 1 (at p_c). AVIC's u_ff pushes along the motion
with the predicted contact-force magnitude: before the contact that
compensates friction, but at an impact it would "compensate" the obstacle's
reaction and push the tool into it (a 0.03 m/s table contact rose to 93 N).
The logged stiffness is the blend (1 − α)·K1 + α·K*.

Memory: the base law's (`base`), the transition controller's (`transition`),
the held feed-forward `held_ff` (6) and `holding` (0/1), the blend-in's sum of the base's
feed-forward `blend_ff_sum` (6) and its `blend_ticks`; learned: the base's.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from drake_avic.core.layout import Layout
from drake_avic.core.laws.hybrid import HybridForceImpedanceLaw, LawOutput, TaskSpaceState

_OFF = 1e-9      # below this α the transition controller is not evaluated
_IMPACTLESS = 1.0


@njit(cache=True)
def _blend(alpha: float, w1: np.ndarray, w2: np.ndarray, k1: np.ndarray, k2: np.ndarray) -> tuple:
    """(1 − α) w1 + α w2 and (1 − α) k1 + α k2 (`eq:ctrl_interp`), in numpy's order."""
    wrench, stiffness = np.empty(6), np.empty(6)
    for i in range(6):
        wrench[i] = (1.0 - alpha) * w1[i] + alpha * w2[i]
        stiffness[i] = (1.0 - alpha) * k1[i] + alpha * k2[i]
    return wrench, stiffness


class _TransitionPhaseLaw(HybridForceImpedanceLaw):
    """u2 of `eq:transition_ctrl_law`: the hybrid law with Kp* from the `transition_stiffness` input."""

    def stiffness(self, s: TaskSpaceState, memory: np.ndarray) -> np.ndarray:
        return np.asarray(s.inputs["transition_stiffness"], dtype=float)


class TransitionBlendLaw:
    """Wraps a base law; the host sees its ports plus `transition_alpha` / `transition_stiffness`."""

    def __init__(self, base: HybridForceImpedanceLaw) -> None:
        self.base = base
        self.transition = _TransitionPhaseLaw(
            np.zeros(6), damping_ratio=base.damping_ratio, force_p_gain=base.force_p_gain,
            force_i_gain=base.force_i_gain, force_integral_limit_N=base.force_integral_limit_N,
            force_damping_N_s_m=base.force_damping_N_s_m)
        self.INPUTS = {**base.INPUTS, "transition_alpha": (1, 0.0), "transition_stiffness": (6, 0.0),
                       "transition_kind": (1, -1.0)}
        self.OUTPUTS = dict(base.OUTPUTS)
        self.MEMORY = Layout({"base": base.MEMORY, "transition": self.transition.MEMORY, "held_ff": 6,
                              "holding": 1, "blend_ff_sum": 6, "blend_ticks": 1})
        self.LEARNED = base.LEARNED
        self._transition_start = self.transition.initial_memory()
        self._tick_slices = tuple(self.MEMORY.slices[name] for name in
                                  ("base", "held_ff", "holding", "blend_ff_sum", "blend_ticks", "transition"))

    def initial_memory(self) -> np.ndarray:
        memory = np.zeros(self.MEMORY.size)
        self.MEMORY.view(memory, "base")[:] = self.base.initial_memory()
        self.MEMORY.view(memory, "transition")[:] = self.transition.initial_memory()
        return memory

    def initial_learned(self) -> np.ndarray:
        return self.base.initial_learned()

    def export_learned_state(self, learned: np.ndarray) -> dict:
        return self.base.export_learned_state(learned)

    def import_learned_state(self, state: dict) -> np.ndarray:
        return self.base.import_learned_state(state)

    def compute(self, s: TaskSpaceState, memory: np.ndarray,
                learned: np.ndarray) -> tuple[LawOutput, np.ndarray, np.ndarray]:
        """`eq:ctrl_interp` for one tick; updates `memory` and `learned` in place."""
        base, held, holding, ff_sum, ticks, transition = (memory[sl] for sl in self._tick_slices)
        u1, _, _ = self.base.compute(s, base, learned)
        alpha = min(max(float(s.inputs["transition_alpha"][0]), 0.0), 1.0)
        if alpha < _OFF:
            ff_sum[:], ticks[0] = 0.0, 0.0
        elif not holding[0]:
            ff_sum += u1.feed_forward
            ticks[0] += 1.0
        if alpha < 1.0:
            holding[0] = 0.0
        elif not holding[0]:
            # The base's feed-forward while blending in, averaged: at a mode switch just before α
            # reaches 1 AVIC's is momentarily zero (its new mode's model has no prediction yet).
            held[:], holding[0] = ff_sum / ticks[0], 1.0
            ff_sum[:], ticks[0] = 0.0, 0.0
        if alpha < _OFF:
            # its force integrator starts afresh next time
            transition[:] = self._transition_start
            return u1, memory, learned
        u2, _, _ = self.transition.compute(s, transition, learned[:0])
        collision = s.inputs["transition_kind"][0] != _IMPACTLESS
        u_ff = held if collision and holding[0] else u1.feed_forward
        wrench, stiffness = _blend(alpha, u1.wrench, u2.wrench + u_ff, u1.stiffness, u2.stiffness)
        return LawOutput(wrench=wrench, stiffness=stiffness, force_error=u1.force_error, extras=u1.extras,
                         feed_forward=u1.feed_forward), memory, learned
