"""Model-reference adaptive control (MRAC), the first H1 baseline (sec:ctrl-compare-mrac).

The paper compares its adaptive variable impedance controller with "an
established MRAC method" whose reference model is a second-order
spring-damper per task dimension i with natural frequency ω_i and damping
ratio ζ_i. We implement the classical decentralised, Lyapunov-based MRAC of
robot manipulators (Dubowsky & DesForges 1979, "The application of
model-referenced adaptive control to robotic manipulators", J. Dyn. Syst.
Meas. Control 101(3); in the PI-adaptation form of Seraji 1989,
"Decentralized adaptive control of manipulators: theory, simulation, and
experimentation", IEEE T-RA 5(2)), per translational task axis instead of
per joint:

reference model (integrated every tick from x_m = x_d(0), ẋ_m = ẋ_d(0))
    ẍ_m = ω² (x_d − x_m) − 2 ζ ω ẋ_m

model-following error e = x_m − x, ė = ẋ_m − ẋ, weighted error q = w_p e + w_v ė,
and the PI adaptation laws (the Lyapunov design: the ∫ terms, plus a
proportional "σ" part)

    f(t)   = δ₁ ∫ q dt     + δ₂ q
    k_p(t) = k_p(0) + α₁ ∫ q e dt + α₂ q e          (clipped to [k_p,min, k_p,max])
    Δk_v(t)=          β₁ ∫ q ė dt + β₂ q ė          (clipped to [Δk_v,min, Δk_v,max])

with the law (the host adds Λ(ẍ_d − J̇q̇), Coriolis and gravity)

    u = f + k_p e + (K_d(Λ, k_p) + Δk_v) ė + Λ (ẍ_m − ẍ_d)

K_d(Λ, k_p) is the operational-space critical damping of the current k_p
(`critical_damping`), so the adapted velocity gain rides on a damping that
scales with the adapted stiffness (with k_v adapted from a fixed value alone,
k_p reaching k_p,max leaves the heavy iiwa under-damped). The model's
acceleration is fed forward through Λ so that, with the host's
inertia/Coriolis/gravity compensation, the tool is asked to move like the
reference model rather than like the plan: MRAC makes the plant follow the
model, not the target. The three rotational axes keep the base-class
constant impedance (the paper's task is planar; its reference model is on
the motion dimensions). Force-controlled axes use the base-class PI force
loop and freeze adaptation there.

Why it lags (fig:exp-ctrl-compare-mrac-natfreq): the model is the low-pass
ω²/(s + ω)² for ζ = 1. On porridge the circle (r = 0.1 m, 12 s) has
Ω = 0.52 rad/s, so |1 − ω²/(jΩ + ω)²|·r = 6.3 cm for ω = 1.5 rad/s and
8.5 cm for ω = 1 rad/s before any adaptation error: the model itself lags
the target. A higher ω tracks better but demands large accelerations and
drives the adapted k_p into its bound (a stiff controller).

Parameters and tuning (the shared protocol is in the module docstring of
`drake_avic.core.laws.bac`): the paper studies ω = 1.5 and 1 rad/s with
ζ = 1; ω = 1.5 is the default so that its figure is reproduced. The
adaptation was tuned on the porridge training run (damping 0 -> 80 N s/m,
12 s, one trial) with w_p = 10 /s, w_v = 1, β = α/10, α₂ = α₁/10, δ₂ = δ₁/5,
on the grid α₁ ∈ {1e5, 1e6, 1e7}, δ₁ ∈ {10, 50, 200} at ω = 20 rad/s, then
ω ∈ {1.5, 5, 10, 20, 40, 80}. RMS tracking errors (mm): ω = 1.5: 64,
5: 23, 10: 12.6, 20: 7.3 (δ₁ = 10: 8.7, δ₁ = 200: 5.8; α₁ = 1e5: 7.4, 1e7:
6.8 with k_p → 644 N/m), ω = 40 & δ₁ = 200: 3.1, ω = 80 & δ₁ = 200: 1.8
(constant impedance on the same run: 1.25 mm at 2000 N/m, 7.3 mm at
300 N/m). Defaults: α₁ = 1e6, δ₁ = 200; the best
tuned setting is ω = 80 rad/s (the same gains). With ω ≤ 1.5 rad/s the
error is the model's own lag whatever the adaptation gains; a fast model
turns MRAC into model-following computed-torque control with an adaptive
integral feed-forward (δ₁∫q), which tracks well on this smooth task.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from drake_avic.core.layout import Layout
from drake_avic.core.laws.hybrid import (
    STIFFNESS_FREE, STIFFNESS_MAX, ForceGains, HybridForceImpedanceLaw, LawOutput, ParamsCheck, SharedGains,
    TaskSpaceState, critical_damping, force_gains)

#: Kmax of the comparison (N/m): the bound of the adapted translational stiffness.
KMAX_N_M = STIFFNESS_MAX[0]


@dataclass
class MRACParams:
    """The `mrac` law's section and its defaults (the module docstring's choices)."""

    omega: float = 1.5          # ω of the reference model, rad/s (the paper's 1.5 and 1)
    zeta: float = 1.0           # ζ of the reference model
    kp_min_N_m: float = 50.0    # the adapted k_p's lower bound (its upper bound: stiffness_max[0])

    def check(self, check: ParamsCheck) -> None:
        """The values a scenario may give."""
        check.positive("omega", self.omega)
        check.nonnegative("zeta", self.zeta)
        check.nonnegative("kp_min_N_m", self.kp_min_N_m)


#: Memory parts of the plan's position relative to where it started (`advance_target`).
TARGET_PARTS = {"target_t": 1, "target_started": 1, "x_d": 6, "v_d": 6, "a_d": 6}


def advance_target(s: TaskSpaceState, layout: Layout, memory: np.ndarray) -> float:
    """Advance x_d of `memory` (parts `TARGET_PARTS`) to s.t; returns the step h (0 on the first tick).

    `TaskSpaceState` carries errors, not absolute positions; laws that need
    x_d and x themselves (a reference model, beliefs) integrate V_d by the
    trapezoidal rule from 0 at the trial start and take x = x_d − Δx.
    """
    t, started = layout.view(memory, "target_t"), layout.view(memory, "target_started")
    x_d, v_prev, a_d = layout.view(memory, "x_d"), layout.view(memory, "v_d"), layout.view(memory, "a_d")
    v_d = np.asarray(s.desired_velocity, dtype=float)
    h = float(s.t) - t[0] if started[0] else 0.0
    if h > 0.0:
        x_d[:] = x_d + 0.5 * h * (v_d + v_prev)
        a_d[:] = (v_d - v_prev) / h
    t[0], started[0] = float(s.t), 1.0
    v_prev[:] = v_d
    return h


def target_position(s: TaskSpaceState, layout: Layout, memory: np.ndarray) -> np.ndarray:
    """x (6), in the same relative frame as x_d."""
    return layout.view(memory, "x_d") - np.asarray(s.pose_error, dtype=float)


class MRACLaw(HybridForceImpedanceLaw):
    """Decentralised Lyapunov MRAC per translational task axis (Dubowsky & DesForges 1979; Seraji 1989).

    Reference model ẍ_m = ω²(x_d − x_m) − 2ζω ẋ_m; adaptive feed-forward f and
    gains k_p, Δk_v from the weighted model-following error q = w_p e + w_v ė
    (PI adaptation, see the module docstring); u = f + k_p e + (K_d + Δk_v) ė
    + Λ(ẍ_m − ẍ_d) on the translational axes, base impedance on rotation.

    Parameters
    ----------
    stiffness : base stiffness (6); its first three entries are k_p(0), the last three
        the constant rotational stiffness.
    omega : natural frequency ω of the reference model (rad/s), scalar or per axis (3).
    zeta : its damping ratio ζ.
    position_weight, velocity_weight : w_p (1/s), w_v (-) of q = w_p e + w_v ė.
    kp_integral_gain, kp_proportional_gain : α₁, α₂ (N/m per m², per m²/s).
    kv_integral_gain, kv_proportional_gain : β₁, β₂.
    ff_integral_gain, ff_proportional_gain : δ₁ (N/m), δ₂ (N·s/m).
    kp_bounds : (min, max) of the adapted k_p (N/m); max = Kmax.
    kv_bounds : (min, max) of Δk_v (N·s/m).
    ff_limit_N : |f| bound (N).
    model_feedforward : feed Λ(ẍ_m − ẍ_d) forward (the tool is asked to move like the model).
    damping_ratio, force_* : as `HybridForceImpedanceLaw`.
    """

    def __init__(self, stiffness: Sequence[float] = STIFFNESS_FREE, omega: float | Sequence[float] = MRACParams.omega,
                 zeta: float | Sequence[float] = MRACParams.zeta, position_weight: float = 10.0,
                 velocity_weight: float = 1.0, kp_integral_gain: float = 1e6,
                 kp_proportional_gain: float = 1e5, kv_integral_gain: float = 1e5,
                 kv_proportional_gain: float = 1e4, ff_integral_gain: float = 200.0,
                 ff_proportional_gain: float = 40.0,
                 kp_bounds: tuple[float, float] = (MRACParams.kp_min_N_m, KMAX_N_M),
                 kv_bounds: tuple[float, float] = (0.0, 200.0), ff_limit_N: float = 50.0,
                 model_feedforward: bool = True,
                 damping_ratio: float = ForceGains.damping_ratio, force_p_gain: float = ForceGains.force_p_gain,
                 force_i_gain: float = ForceGains.force_i_gain,
                 force_integral_limit_N: float = ForceGains.force_integral_limit_N,
                 force_damping_N_s_m: float = ForceGains.force_damping_N_s_m) -> None:
        self.omega = np.broadcast_to(np.asarray(omega, dtype=float), (3,)).copy()
        self.zeta = np.broadcast_to(np.asarray(zeta, dtype=float), (3,)).copy()
        if np.any(self.omega <= 0) or np.any(self.zeta < 0):
            raise ValueError("MRACLaw: omega must be > 0 and zeta >= 0")
        self.position_weight, self.velocity_weight = position_weight, velocity_weight
        self.alpha = (kp_integral_gain, kp_proportional_gain)
        self.beta = (kv_integral_gain, kv_proportional_gain)
        self.delta = (ff_integral_gain, ff_proportional_gain)
        self.kp_bounds, self.kv_bounds = tuple(kp_bounds), tuple(kv_bounds)
        self.ff_limit_N = ff_limit_N
        self.model_feedforward = model_feedforward
        super().__init__(stiffness, damping_ratio, force_p_gain, force_i_gain, force_integral_limit_N,
                         force_damping_N_s_m)

    @classmethod
    def from_params(cls, params: MRACParams, gains: SharedGains) -> MRACLaw:
        """The `mrac` law of its section and the shared gains: k_p(0) = Kfree, k_p within
        [kp_min_N_m, Kmax]."""
        return cls(gains.stiffness_free, omega=params.omega, zeta=params.zeta,
                   kp_bounds=(params.kp_min_N_m, gains.stiffness_max[0]), **force_gains(gains))

    def _memory_parts(self) -> dict:
        """The target integrator, the reference model (x_m relative to x_d(0); v_m set to ẋ_d(0) on
        the first tick), the adaptation integrals and the adapted k_p, Δk_v, f."""
        return {**super()._memory_parts(), **TARGET_PARTS, "x_m": 3, "v_m": 3, "v_m_set": 1, "a_m": 3,
                "int_q": 3, "int_qe": 3, "int_qde": 3, "kp": 3, "dkv": 3, "f": 3}

    def initial_memory(self) -> np.ndarray:
        """New trial: the reference model restarts at the target, adaptation at its initial gains."""
        memory = super().initial_memory()
        self.MEMORY.view(memory, "kp")[:] = np.clip(self.stiffness_[:3], *self.kp_bounds)
        return memory

    def step_reference_model(self, memory: np.ndarray, x_d: np.ndarray, h: float) -> None:
        """One semi-implicit Euler step of ẍ_m = ω²(x_d − x_m) − 2ζω ẋ_m (in `memory`)."""
        m, w, z = self.MEMORY, self.omega, self.zeta
        x_m, v_m, a_m = m.view(memory, "x_m"), m.view(memory, "v_m"), m.view(memory, "a_m")
        a_m[:] = w * w * (x_d - x_m) - 2.0 * z * w * v_m
        v_m[:] = v_m + h * a_m
        x_m[:] = x_m + h * v_m

    def stiffness(self, s: TaskSpaceState, memory: np.ndarray) -> np.ndarray:
        return np.concatenate([self.MEMORY.view(memory, "kp"), self.stiffness_[3:]])

    def compute(self, s: TaskSpaceState, memory: np.ndarray,
                learned: np.ndarray) -> tuple[LawOutput, np.ndarray, np.ndarray]:
        """Reference model, PI adaptation and the law for one tick; updates `memory` in place."""
        m = self.MEMORY
        h = advance_target(s, m, memory)
        x_d = m.view(memory, "x_d")[:3]
        if not m.view(memory, "v_m_set")[0]:
            m.view(memory, "v_m")[:] = np.asarray(s.desired_velocity[:3], dtype=float)
            m.view(memory, "v_m_set")[0] = 1.0
        self.step_reference_model(memory, x_d, h)
        x = target_position(s, m, memory)[:3]
        v = np.asarray(s.tool_velocity[:3], dtype=float)
        e, de = m.view(memory, "x_m") - x, m.view(memory, "v_m") - v
        selection = np.concatenate([s.force_axes, np.zeros(3)])
        motion = 1.0 - selection[:3]

        # PI adaptation (frozen on force-controlled axes)
        q = self.position_weight * e + self.velocity_weight * de
        int_q, int_qe, int_qde = m.view(memory, "int_q"), m.view(memory, "int_qe"), m.view(memory, "int_qde")
        int_q += h * motion * q
        int_qe += h * motion * q * e
        int_qde += h * motion * q * de
        a1, a2 = self.alpha
        b1, b2 = self.beta
        d1, d2 = self.delta
        kp0 = self.stiffness_[:3]
        m.view(memory, "kp")[:] = np.clip(kp0 + a1 * int_qe + a2 * q * e, *self.kp_bounds)
        dkv = m.view(memory, "dkv")
        dkv[:] = np.clip(b1 * int_qde + b2 * q * de, *self.kv_bounds)
        f = m.view(memory, "f")
        f[:] = np.clip(d1 * int_q + d2 * q, -self.ff_limit_N, self.ff_limit_N)

        kp = self.stiffness(s, memory)
        kd = self.with_force_damping(critical_damping(s.inertia, kp, self.damping_ratio), s.force_axes)
        u_fc, force_error = self.force_control(s, memory)
        # error vector: translational vs the model, rotational vs the plan
        err = np.concatenate([e, s.pose_error[3:]])
        derr = np.concatenate([de, s.velocity_error[3:]])
        wrench = (1.0 - selection) * kp * err + kd @ derr
        wrench[:3] += motion * (dkv * de + f)
        if self.model_feedforward and h > 0.0:
            a_extra = np.concatenate([m.view(memory, "a_m") - m.view(memory, "a_d")[:3], np.zeros(3)])
            wrench += (1.0 - selection) * (s.inertia @ a_extra)
        wrench += selection * np.concatenate([u_fc, np.zeros(3)])
        return LawOutput(wrench=wrench, stiffness=kp, force_error=force_error), memory, learned
