"""Biomimetic adaptive control (BAC), the gain-scheduling H1 baseline, and the tuning protocol.

Yang, Ganesh, Haddadin, Parusel, Albu-Schäffer, Burdet (2011), "Human-like
adaptation of force and impedance in stable and unstable interactions",
IEEE T-RO 27(5), 918–930. The controller adds to the (here host-provided)
inertia/Coriolis/gravity compensation the learned feed-forward and
impedance

    w(k) = −F(k) − K(k) e(k) − D(k) ė(k)

with e = x − x_d (tool minus plan, the paper's sign: Δx = −e), the tracking
error ε = ė + κ e (κ > 0) and, from trial j to trial j+1 at every time index
k (ticks since the trial start),

    F_{j+1}(k) = F_j(k) + Q_F (ε_j(k)        − γ_j(k) F_j(k))
    K_{j+1}(k) = K_j(k) + Q_K (ε_j(k) e_j(k)ᵀ − γ_j(k) K_j(k))
    D_{j+1}(k) = D_j(k) + Q_D (ε_j(k) ė_j(k)ᵀ − γ_j(k) D_j(k))
    γ_j(k) = a / (1 + b ‖ε_j(k)‖²)           (the paper's forgetting factor)

Here K, D are diagonal (per task axis: the diagonal of εeᵀ, εėᵀ) and F is a
6-vector. The paper's K, D are the *learned* impedance on top of a fixed
minimal feedback L that keeps the arm stable when they are forgotten; we
use the base impedance as that fixed part, so the stiffness in use is
K_base + K(k) (K(0) = 0, i.e. the base stiffness is the initial K, and with
zero error the forgetting factor shrinks F and K toward zero/base), and the
damping is the operational-space critical damping of that stiffness plus
D(k). The gains Q are per axis (SI units mix metres and radians), and
because one forgetting rate a cannot suit gains that differ by five orders
of magnitude (Q_K ≈ 1e6 vs Q_F ≈ 10 in SI units, while the update shrinks by
Q·γ), the rate a is given per quantity (a_F, a_K, a_D) with the same shape
γ = a/(1 + b‖ε‖²) (‖ε‖ over the translational axes, m/s). K + K_base is clipped to [0, Kmax], D to [0, D_max],
|F| to F_max.

The update of index k needs only that index's ε, e, ė and its F, K, D, and a
trial visits each index once: the law applies it at tick k itself, right after
using F_j(k), K_j(k), D_j(k) (later ticks of the trial read later indices), so
no record of the trial is kept. The learned state (LEARNED) is F, K, D as
arrays of `max_ticks` indices, `ticks_learned` (indices met so far) and
`trials_learned`; the memory, the trial's start time and whether this trial was
counted. `export_learned_state` writes the first `ticks_learned` rows.

Tuning protocol shared by the three baselines (MRAC, AIC, BAC)
--------------------------------------------------------------
Same task (the porridge *training* run: the 12 s circle with damping
0 -> 80 N s/m), same sampling (1 kHz control, the same station), comparable
effort (a grid of about a dozen settings per method, no hand-shaping of
profiles), objective = RMS motion-axis tracking error of the last trial
(trial 1 for the online laws MRAC and AIC; trial 5 for BAC, which needs
repetitions), constraint = translational stiffness in use ≤ Kmax = 2000 N/m
(every law clips or is designed below it). The defaults of each class are
the chosen settings, except where the paper prescribes a value it then
studies (MRAC's ω = 1.5 rad/s, AIC's τ = 1 s); see each module.

BAC parameters: κ = 10 /s (ε weights a 1 cm error like 10 cm/s), Q_F = 20
N·s/m per trial (the per-index iteration e_{j+1} ≈ (1 − Q_Fκ/K) e_j
converges for Q_F κ < 2 K_base; 20 gives a factor ≈ 0.33 per trial at 300
N/m), Q_K = 3e5 N/m per m²/s (a 1 cm error at κ = 10 adds ≈ 300 N/m per
trial), Q_D = 0 by default (learning D from εė on a smooth circle mostly
adds noise; the grid Q_D ∈ {0, 1e3, 1e4} did not help), a_F = 0.005,
a_K = a_D = 1e-7 (shrink ≈ 10 %/trial of F and ≈ 3 %/trial of K at small
error), b = 100 s²/m² (forgetting halves at ‖ε‖ = 0.1 m/s).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from drake_avic.core.estimators.learned_fields import FieldError, count, numbers
from drake_avic.core.layout import Layout
from drake_avic.core.laws.hybrid import (
    STIFFNESS_FREE, STIFFNESS_MAX, ForceGains, HybridForceImpedanceLaw, LawOutput, ParamsCheck, SharedGains,
    TaskSpaceState, critical_damping, force_gains)


@dataclass
class BACParams:
    """The `bac` law's section and its default (the module docstring's choice)."""

    kappa: float = 10.0     # κ of ε = ė + κ e, 1/s

    def check(self, check: ParamsCheck) -> None:
        """The values a scenario may give."""
        check.positive("kappa", self.kappa)


def _vec6(value) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=float), (6,)).copy()


class BACLaw(HybridForceImpedanceLaw):
    """Trial-to-trial learning of feed-forward and impedance per time index (Yang et al. 2011, T-RO).

    w(k) = −F(k) − (K_base + K(k)) e(k) − (K_d + D(k)) ė(k); after each trial
    F += Q_F(ε − γF), K += Q_K(ε∘e − γK), D += Q_D(ε∘ė − γD) per index k,
    ε = ė + κe, e = x − x_d, γ = a/(1 + b‖ε‖²).

    Parameters
    ----------
    stiffness : K_base (6), the fixed minimal impedance and the initial stiffness.
    kappa : κ of ε = ė + κ e (1/s).
    q_force, q_stiffness, q_damping : Q_F, Q_K, Q_D, scalar or per axis (6).
    forgetting_force, forgetting_stiffness, forgetting_damping : a_F, a_K, a_D.
    forgetting_shape : b of γ = a/(1 + b‖ε‖²) (s²/m²).
    stiffness_max : bound of K_base + K (6 or scalar; translational default Kmax).
    damping_max : bound of D (N·s/m).
    force_max : bound of |F| (N).
    max_ticks : indices k a trial may reach (a longer trial is an error).
    damping_ratio, force_* : as `HybridForceImpedanceLaw`.
    """

    def __init__(self, stiffness: Sequence[float] = STIFFNESS_FREE, kappa: float = BACParams.kappa,
                 q_force: float | Sequence[float] = (20, 20, 20, 2, 2, 2),
                 q_stiffness: float | Sequence[float] = (3e5, 3e5, 3e5, 3e3, 3e3, 3e3),
                 q_damping: float | Sequence[float] = 0.0, forgetting_force: float = 0.005,
                 forgetting_stiffness: float = 1e-7, forgetting_damping: float = 1e-7,
                 forgetting_shape: float = 100.0,
                 stiffness_max: float | Sequence[float] = STIFFNESS_MAX,
                 damping_max: float = 200.0, force_max: float = 50.0,
                 damping_ratio: float = ForceGains.damping_ratio, force_p_gain: float = ForceGains.force_p_gain,
                 force_i_gain: float = ForceGains.force_i_gain,
                 force_integral_limit_N: float = ForceGains.force_integral_limit_N,
                 force_damping_N_s_m: float = ForceGains.force_damping_N_s_m, max_ticks: int = 16_000) -> None:
        if kappa <= 0:
            raise ValueError("BACLaw: kappa must be > 0")
        self.kappa = kappa
        self.q_force, self.q_stiffness, self.q_damping = _vec6(q_force), _vec6(q_stiffness), _vec6(q_damping)
        self.a_force, self.a_stiffness, self.a_damping = forgetting_force, forgetting_stiffness, forgetting_damping
        self.b = forgetting_shape
        self.stiffness_max = _vec6(stiffness_max)
        self.damping_max, self.force_max = damping_max, force_max
        self.max_ticks = int(max_ticks)
        super().__init__(stiffness, damping_ratio, force_p_gain, force_i_gain, force_integral_limit_N,
                         force_damping_N_s_m)
        n = self.max_ticks
        self.LEARNED = Layout({"F": (n, 6), "K": (n, 6), "D": (n, 6), "ticks_learned": 1, "trials_learned": 1})

    @classmethod
    def from_params(cls, params: BACParams, gains: SharedGains) -> BACLaw:
        """The `bac` law of its section and the shared gains (K_base = Kfree, K_base + K within Kmax)."""
        return cls(gains.stiffness_free, kappa=params.kappa, stiffness_max=gains.stiffness_max, **force_gains(gains))

    def _memory_parts(self) -> dict:
        return {**super()._memory_parts(), "t0": 1, "t0_set": 1, "trial_counted": 1}

    # --- learned state ---------------------------------------------------------------------
    def export_learned_state(self, learned: np.ndarray) -> dict:
        L = self.LEARNED
        n = int(L.view(learned, "ticks_learned")[0])
        return {"kind": "bac", "trials_learned": int(L.view(learned, "trials_learned")[0]),
                **{name: L.view(learned, name)[:n].tolist() for name in "FKD"}}

    def import_learned_state(self, state: dict) -> np.ndarray:
        L, learned = self.LEARNED, self.initial_learned()
        if not state:
            return learned
        if state.get("kind", "bac") != "bac":
            raise FieldError("kind", f"{state['kind']!r} is not 'bac'")
        arrays = [numbers(state.get(k, []), k).reshape(-1, 6) for k in "FKD"]
        n = max(len(X) for X in arrays)
        if n > self.max_ticks:
            raise ValueError(f"learned state: BAC's {n} time indices exceed max_ticks = {self.max_ticks}")
        for name, X in zip("FKD", arrays):
            L.view(learned, name)[:len(X)] = X
        L.view(learned, "ticks_learned")[0] = n
        L.view(learned, "trials_learned")[0] = count(state.get("trials_learned", 0), "trials_learned")
        return learned

    # --- the law ---------------------------------------------------------------------------
    def index(self, s: TaskSpaceState, memory: np.ndarray) -> int:
        """Ticks since the trial start."""
        t0, t0_set = self.MEMORY.view(memory, "t0"), self.MEMORY.view(memory, "t0_set")
        if not t0_set[0]:
            t0[0], t0_set[0] = float(s.t), 1.0
        return int(round((float(s.t) - t0[0]) / s.dt))

    def learned_at(self, learned: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """F(k), K(k), D(k) (views of `learned`)."""
        L = self.LEARNED
        return L.view(learned, "F")[k], L.view(learned, "K")[k], L.view(learned, "D")[k]

    def compute(self, s: TaskSpaceState, memory: np.ndarray,
                learned: np.ndarray) -> tuple[LawOutput, np.ndarray, np.ndarray]:
        """The law at index k with F_j, K_j, D_j, then their update to F_{j+1}(k), ... in place."""
        k = self.index(s, memory)
        if k >= self.max_ticks:
            raise ValueError(f"BAC: the trial reached time index {k}, beyond max_ticks = {self.max_ticks}")
        F_k, K_k, D_k = self.learned_at(learned, k)
        e = -np.asarray(s.pose_error, dtype=float)            # x − x_d
        de = -np.asarray(s.velocity_error, dtype=float)       # ẋ − ẋ_d
        eps = de + self.kappa * e
        selection = np.concatenate([s.force_axes, np.zeros(3)])
        mask = 1.0 - selection

        kp = np.clip(self.stiffness_ + K_k, 0.0, self.stiffness_max)
        kd = critical_damping(s.inertia, kp, self.damping_ratio) + np.diag(D_k)
        kd = self.with_force_damping(kd, s.force_axes)
        u_fc, force_error = self.force_control(s, memory)
        wrench = (mask * kp * s.pose_error + kd @ s.velocity_error
                  + selection * np.concatenate([u_fc, np.zeros(3)]) + mask * -F_k)

        gamma = 1.0 / (1.0 + self.b * np.sum(eps[:3] ** 2))
        f = F_k + mask * self.q_force * (eps - self.a_force * gamma * F_k)
        kk = K_k + mask * self.q_stiffness * (eps * e - self.a_stiffness * gamma * K_k)
        d = D_k + mask * self.q_damping * (eps * de - self.a_damping * gamma * D_k)
        F_k[:] = np.clip(f, -self.force_max, self.force_max)
        K_k[:] = np.clip(kk, -self.stiffness_, self.stiffness_max - self.stiffness_)
        D_k[:] = np.clip(d, 0.0, self.damping_max)
        L = self.LEARNED
        ticks = L.view(learned, "ticks_learned")
        ticks[0] = max(ticks[0], k + 1)
        counted = self.MEMORY.view(memory, "trial_counted")
        if not counted[0]:
            L.view(learned, "trials_learned")[0] += 1.0
            counted[0] = 1.0
        return LawOutput(wrench=wrench, stiffness=kp, force_error=force_error), memory, learned
