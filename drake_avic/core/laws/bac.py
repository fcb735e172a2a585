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

Within a trial the law records ε(k), e(k), ė(k) (motion axes only; a tick
repeated at the same time overwrites its index); `reset()` at the start of
the next trial applies the update. `export_learned_state()` returns the
arrays with the pending update applied (JSON lists), so a resumed run picks
up exactly where the in-process one would.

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

from typing import Sequence

import numpy as np

from drake_avic.core.laws.hybrid import (
    STIFFNESS_FREE, STIFFNESS_MAX, ForceGains, HybridForceImpedanceLaw, LawOutput, TaskSpaceState, critical_damping)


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
    damping_ratio, force_* : as `HybridForceImpedanceLaw`.
    """

    def __init__(self, stiffness: Sequence[float] = STIFFNESS_FREE, kappa: float = 10.0,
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
                 force_damping_N_s_m: float = ForceGains.force_damping_N_s_m) -> None:
        if kappa <= 0:
            raise ValueError("BACLaw: kappa must be > 0")
        self.kappa = kappa
        self.q_force, self.q_stiffness, self.q_damping = _vec6(q_force), _vec6(q_stiffness), _vec6(q_damping)
        self.a_force, self.a_stiffness, self.a_damping = forgetting_force, forgetting_stiffness, forgetting_damping
        self.b = forgetting_shape
        self.stiffness_max = _vec6(stiffness_max)
        self.damping_max, self.force_max = damping_max, force_max
        self.F = np.zeros((0, 6))       # learned per index k
        self.K = np.zeros((0, 6))       # learned stiffness on top of the base
        self.D = np.zeros((0, 6))       # learned damping on top of critical damping
        self.trials_learned = 0
        self._records: dict[int, np.ndarray] | None = None
        super().__init__(stiffness, damping_ratio, force_p_gain, force_i_gain, force_integral_limit_N,
                         force_damping_N_s_m)

    # --- trial bookkeeping -----------------------------------------------------------------
    def _updated(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """F, K, D after applying this trial's records (not stored); whether there were any."""
        if not self._records:
            return self.F, self.K, self.D, False
        n = max(len(self.F), max(self._records) + 1)
        F, K, D = (np.vstack([X, np.zeros((n - len(X), 6))]) for X in (self.F, self.K, self.D))
        idx = np.fromiter(self._records.keys(), dtype=int)
        rec = np.array([self._records[i] for i in idx])            # (m, 4, 6): ε, e, ė, motion mask
        eps, e, de, mask = rec[:, 0], rec[:, 1], rec[:, 2], rec[:, 3]
        gamma = 1.0 / (1.0 + self.b * np.sum(eps[:, :3] ** 2, axis=1, keepdims=True))
        f, k, d = F[idx], K[idx], D[idx]
        f = f + mask * self.q_force * (eps - self.a_force * gamma * f)
        k = k + mask * self.q_stiffness * (eps * e - self.a_stiffness * gamma * k)
        d = d + mask * self.q_damping * (eps * de - self.a_damping * gamma * d)
        F[idx] = np.clip(f, -self.force_max, self.force_max)
        K[idx] = np.clip(k, -self.stiffness_, self.stiffness_max - self.stiffness_)
        D[idx] = np.clip(d, 0.0, self.damping_max)
        return F, K, D, True

    def reset(self) -> None:
        """Start of a trial: apply the last trial's update, then record afresh."""
        super().reset()
        if self._records is not None:
            self.F, self.K, self.D, learned = self._updated()
            self.trials_learned += int(learned)
        self._records = {}
        self._t0: float | None = None

    def export_learned_state(self) -> dict:
        F, K, D, learned = self._updated()
        return {"kind": "bac", "trials_learned": self.trials_learned + int(learned),
                "F": F.tolist(), "K": K.tolist(), "D": D.tolist()}

    def import_learned_state(self, state: dict) -> None:
        if not state:
            return
        self.F, self.K, self.D = (np.asarray(state.get(k, []), dtype=float).reshape(-1, 6) for k in "FKD")
        self.trials_learned = int(state.get("trials_learned", 0))
        self._records = {}

    # --- the law ---------------------------------------------------------------------------
    def index(self, s: TaskSpaceState) -> int:
        """Ticks since the trial start."""
        if self._t0 is None:
            self._t0 = float(s.t)
        return int(round((float(s.t) - self._t0) / s.dt))

    def _learned(self, X: np.ndarray, k: int) -> np.ndarray:
        return X[k] if k < len(X) else np.zeros(6)

    def stiffness(self, s: TaskSpaceState) -> np.ndarray:
        k = self.index(s)
        return np.clip(self.stiffness_ + self._learned(self.K, k), 0.0, self.stiffness_max)

    def feed_forward(self, s: TaskSpaceState) -> np.ndarray:
        return -self._learned(self.F, self.index(s))

    def compute(self, s: TaskSpaceState) -> LawOutput:
        k = self.index(s)
        e = -np.asarray(s.pose_error, dtype=float)            # x − x_d
        de = -np.asarray(s.velocity_error, dtype=float)       # ẋ − ẋ_d
        eps = de + self.kappa * e
        selection = np.concatenate([s.force_axes, np.zeros(3)])
        mask = 1.0 - selection
        if self._records is None:
            self._records = {}
        self._records[k] = np.stack([eps, e, de, mask])

        kp = self.stiffness(s)
        kd = critical_damping(s.inertia, kp, self.damping_ratio) + np.diag(self._learned(self.D, k))
        kd = self.with_force_damping(kd, s.force_axes)
        u_fc, force_error = self.force_control(s)
        wrench = (mask * kp * s.pose_error + kd @ s.velocity_error
                  + selection * np.concatenate([u_fc, np.zeros(3)]) + mask * self.feed_forward(s))
        return LawOutput(wrench=wrench, stiffness=kp, force_error=force_error)
