"""Active inference control (AIC), the self-tuning H1 baseline (sec:ctrl-compare-aic).

Pezzato, Ferrari, Hernández Corbato (2020), "A novel adaptive controller for
robot manipulators based on active inference", IEEE RA-L 5(2), 2973–2980;
their joint-space equations applied per translational task axis, where the
action is a force (the host adds Λ(ẍ_d − J̇q̇), Coriolis and gravity; there
is no other feedback on these axes).

Generative model: generalised-coordinate beliefs μ, μ′, μ″ about the tool
position, a first-order attractor to the target μ_d (the plan point) as the
belief dynamics, f(μ) = (μ_d − μ)/τ (τ = 1 s in the paper), so

    ε_y  = y − μ,        ε_y′ = y′ − μ′                      (sensory errors)
    ε_μ  = μ′ − f(μ)  = μ′ + (μ − μ_d)/τ,
    ε_μ′ = μ″ − f′(μ′) = μ″ + μ′/τ                          (model errors)
    F = ½ (ε_yᵀΣ_y⁻¹ε_y + ε_y′ᵀΣ_y′⁻¹ε_y′ + ε_μᵀΣ_μ⁻¹ε_μ + ε_μ′ᵀΣ_μ′⁻¹ε_μ′)

Belief update (gradient descent on F in a moving frame, learning rate κ_μ):

    μ̇  = μ′ − κ_μ (−Σ_y⁻¹ε_y + Σ_μ⁻¹ε_μ/τ)
    μ̇′ = μ″ − κ_μ (−Σ_y′⁻¹ε_y′ + Σ_μ⁻¹ε_μ + Σ_μ′⁻¹ε_μ′/τ)
    μ̇″ =    − κ_μ (Σ_μ′⁻¹ε_μ′)

Action (∂y/∂u approximated by the identity, as in the paper):

    u̇ = −κ_a (Σ_y⁻¹(y − μ) + Σ_y′⁻¹(y′ − μ′))

integrated by explicit Euler at the control period from u = 0 and μ = y,
μ′ = y′, μ″ = 0 at the trial start. The rotational axes keep the
base-class constant impedance; force-controlled axes use the base-class PI
force loop (belief and action are frozen there).

Parameters: the paper used unit variances and κ_μ, κ_a tuned on the
Panda's joints. In task space the action drives a heavy (Λ ≈ 3–15 kg),
frictionless, inertia-compensated point mass; with AIC's only "damping"
coming from the beliefs, unit variances give an unstable loop (Routh:
Λs³ + κ_aΣ_y′⁻¹s + κ_aΣ_y⁻¹ lacks the s² term). We therefore chose the
variances and rates from the linearised closed loop (states x, ẋ, μ, μ′, μ″,
u) on the grid Σ_y⁻¹, Σ_y′⁻¹ ∈ {0.1, 1, 10, 100}, κ_μ ∈ {5, 20, 100},
κ_a ∈ {30 … 1e4}, keeping the settings whose equivalent stiffness
(below) stays within Kmax = 2000 N/m and maximising the worst damping ratio
over Λ ∈ {3, 8, 15} kg; Σ_y = 1, Σ_y′ = 0.1, Σ_μ = Σ_μ′ = 1, κ_μ = 5,
κ_a = 1000 gives ζ_min ≈ 0.45, poles no faster than ~50 rad/s (safe at
1 kHz), and an equivalent stiffness of ≈ 1.1 kN/m. τ = 1 s is the paper's
attractor. Fair tuning on the porridge training run (protocol in
`drake_avic.core.laws.bac`), RMS tracking error (mm): defaults 58;
τ = 3 s: 90, τ = 0.3 s: worse (86 mm on the test run; f′(μ′) = −μ′/τ then also
believes the velocity decays fast); κ_a = 300: 61; κ_a = 3000 with Σ_y = 10,
Σ_y′ = 0.01: 84; Σ_μ = Σ_μ′ = 10: 84; Σ_μ = 0.1: 52; κ_μ = 20: 50;
κ_μ = 20 with Σ_μ = 0.3: 48, with Σ_μ = 0.1: 48 (k_P ≈ 1.7 kN/m, but
ζ_min ≈ 0.25). The defaults keep the better-damped design; the best tuned
setting is κ_μ = 20, Σ_μ = 0.1. Every setting lags by 5–9 cm: the
generative model's attractor assumes a fixed target.

Reported stiffness: AIC has no stiffness parameter. The linearised law is,
from the measured position y to the action u (target fixed), a PI-like
transfer C(s) ≈ −(k_P + k_I/s) at low frequency; k_P (computed once in the
constructor) is reported as the translational stiffness.

Why it lags (fig:exp-ctrl-compare-aic-lag-traj): the prior pulls the belief
toward the target only at the rate 1/τ and the action chases the belief
through an integrator; a constant target is reached smoothly, a moving one
is always trailed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from drake_avic.core.laws.mrac import TARGET_PARTS, advance_target, target_position
from drake_avic.core.laws.hybrid import (
    STIFFNESS_FREE, ForceGains, HybridForceImpedanceLaw, LawOutput, ParamsCheck, SharedGains, TaskSpaceState,
    critical_damping, force_gains)


@dataclass
class AICParams:
    """The `aic` law's section and its defaults (the module docstring's choices)."""

    belief_rate: float = 5.0        # κ_μ
    action_rate: float = 1000.0     # κ_a

    def check(self, check: ParamsCheck) -> None:
        """The values a scenario may give."""
        check.positive("belief_rate", self.belief_rate)
        check.positive("action_rate", self.action_rate)


class AICLaw(HybridForceImpedanceLaw):
    """Active inference controller per translational task axis (Pezzato et al. 2020, RA-L).

    Beliefs μ, μ′, μ″ descend the free energy F with sensory variances Σ_y, Σ_y′
    and model variances Σ_μ, Σ_μ′ around the attractor f(μ) = (μ_d − μ)/τ;
    the force u follows u̇ = −κ_a(Σ_y⁻¹(y − μ) + Σ_y′⁻¹(y′ − μ′)).

    Parameters
    ----------
    stiffness : base stiffness (6); the last three entries are the rotational stiffness
        (the first three are unused: AIC has no position gain).
    sigma_y, sigma_dy : sensory variances Σ_y (position), Σ_y′ (velocity).
    sigma_mu, sigma_dmu : model variances Σ_μ, Σ_μ′.
    belief_rate : κ_μ.
    action_rate : κ_a (N/s per unit of precision-weighted error).
    attractor_time_constant_s : τ of f(μ) = (μ_d − μ)/τ.
    action_limit_N : |u| bound (N).
    damping_ratio, force_* : as `HybridForceImpedanceLaw` (rotation, force axes).

    Memory (beyond the hybrid law's): the target integrator, the beliefs `mu`,
    `dmu`, `ddmu` (3 each; `beliefs_set` 0 until the first measurement), the action `u`.
    """

    def __init__(self, stiffness: Sequence[float] = STIFFNESS_FREE, sigma_y: float = 1.0,
                 sigma_dy: float = 0.1, sigma_mu: float = 1.0, sigma_dmu: float = 1.0,
                 belief_rate: float = AICParams.belief_rate, action_rate: float = AICParams.action_rate,
                 attractor_time_constant_s: float = 1.0, action_limit_N: float = 100.0,
                 damping_ratio: float = ForceGains.damping_ratio, force_p_gain: float = ForceGains.force_p_gain,
                 force_i_gain: float = ForceGains.force_i_gain,
                 force_integral_limit_N: float = ForceGains.force_integral_limit_N,
                 force_damping_N_s_m: float = ForceGains.force_damping_N_s_m) -> None:
        for name, value in (("sigma_y", sigma_y), ("sigma_dy", sigma_dy), ("sigma_mu", sigma_mu),
                            ("sigma_dmu", sigma_dmu), ("attractor_time_constant_s", attractor_time_constant_s)):
            if value <= 0:
                raise ValueError(f"AICLaw: {name} must be > 0")
        self.sigma_y, self.sigma_dy, self.sigma_mu, self.sigma_dmu = sigma_y, sigma_dy, sigma_mu, sigma_dmu
        self.belief_rate, self.action_rate = belief_rate, action_rate
        self.tau = attractor_time_constant_s
        self.action_limit_N = action_limit_N
        super().__init__(stiffness, damping_ratio, force_p_gain, force_i_gain, force_integral_limit_N,
                         force_damping_N_s_m)
        self.equivalent_stiffness = self.linearised_gains()[0]

    @classmethod
    def from_params(cls, params: AICParams, gains: SharedGains) -> AICLaw:
        """The `aic` law of its section and the shared gains (the rotations' stiffness: Kfree's)."""
        return cls(gains.stiffness_free, belief_rate=params.belief_rate, action_rate=params.action_rate,
                   **force_gains(gains))

    def _memory_parts(self) -> dict:
        return {**super()._memory_parts(), **TARGET_PARTS, "mu": 3, "dmu": 3, "ddmu": 3, "beliefs_set": 1,
                "u": 3}

    # --- the free energy and its gradients -----------------------------------------------
    def _errors(self, memory, y, dy, mu_d):
        tau, m = self.tau, self.MEMORY
        mu, dmu, ddmu = m.view(memory, "mu"), m.view(memory, "dmu"), m.view(memory, "ddmu")
        e_y, e_dy = y - mu, dy - dmu
        e_mu = dmu + (mu - mu_d) / tau
        e_dmu = ddmu + dmu / tau
        return e_y, e_dy, e_mu, e_dmu

    def free_energy(self, memory: np.ndarray, y: np.ndarray, dy: np.ndarray, mu_d: np.ndarray) -> float:
        e_y, e_dy, e_mu, e_dmu = self._errors(memory, y, dy, mu_d)
        return 0.5 * float(np.sum(e_y**2 / self.sigma_y + e_dy**2 / self.sigma_dy
                                  + e_mu**2 / self.sigma_mu + e_dmu**2 / self.sigma_dmu))

    def step(self, memory: np.ndarray, y: np.ndarray, dy: np.ndarray, mu_d: np.ndarray, h: float,
             active: np.ndarray | float = 1.0) -> None:
        """One Euler step of beliefs and action in `memory` (`active` 0 freezes an axis); the
        beliefs start at the first measurement."""
        m = self.MEMORY
        mu, dmu, ddmu, u = m.view(memory, "mu"), m.view(memory, "dmu"), m.view(memory, "ddmu"), m.view(memory, "u")
        if not m.view(memory, "beliefs_set")[0]:
            mu[:], dmu[:], ddmu[:] = y, dy, 0.0
            m.view(memory, "beliefs_set")[0] = 1.0
        tau, km, ka = self.tau, self.belief_rate, self.action_rate
        e_y, e_dy, e_mu, e_dmu = self._errors(memory, y, dy, mu_d)
        dF_mu = -e_y / self.sigma_y + e_mu / (self.sigma_mu * tau)
        dF_dmu = -e_dy / self.sigma_dy + e_mu / self.sigma_mu + e_dmu / (self.sigma_dmu * tau)
        dF_ddmu = e_dmu / self.sigma_dmu
        du = -ka * (e_y / self.sigma_y + e_dy / self.sigma_dy)
        mu_dot = dmu - km * dF_mu
        dmu_dot = ddmu - km * dF_dmu
        ddmu_dot = -km * dF_ddmu
        mu[:] = mu + h * active * mu_dot
        dmu[:] = dmu + h * active * dmu_dot
        ddmu[:] = ddmu + h * active * ddmu_dot
        u[:] = np.clip(u + h * active * du, -self.action_limit_N, self.action_limit_N)

    def linearised_gains(self, frequency_rad_s: float = 1e-3) -> tuple[float, float]:
        """(k_P, k_I) of the linearised law u = −(k_P + k_I/s) y (target fixed, one axis)."""
        tau, km, ka = self.tau, self.belief_rate, self.action_rate
        py, pdy, pm, pdm = 1 / self.sigma_y, 1 / self.sigma_dy, 1 / self.sigma_mu, 1 / self.sigma_dmu
        # z = [μ, μ′, μ″, u]; inputs y, y′
        ey, edy = np.array([-1.0, 0, 0, 0]), np.array([0, -1.0, 0, 0])     # ∂(y−μ)/∂z, ∂(y′−μ′)/∂z
        em, edm = np.array([1 / tau, 1.0, 0, 0]), np.array([0, 1 / tau, 1.0, 0])
        A = np.zeros((4, 4))
        B = np.zeros((4, 2))
        A[0] = np.eye(4)[1] - km * (-py * ey + pm * em / tau)
        B[0] = -km * np.array([-py, 0.0])
        A[1] = np.eye(4)[2] - km * (-pdy * edy + pm * em + pdm * edm / tau)
        B[1] = -km * np.array([0.0, -pdy])
        A[2] = -km * pdm * edm
        A[3] = -ka * (py * ey + pdy * edy)
        B[3] = -ka * np.array([py, pdy])
        s = 1j * frequency_rad_s
        c = np.linalg.solve(s * np.eye(4) - A, B @ np.array([1.0, s]))[3]
        return float(-c.real), float(c.imag * frequency_rad_s)

    # --- the law ---------------------------------------------------------------------------
    def stiffness(self, s: TaskSpaceState, memory: np.ndarray) -> np.ndarray:
        return np.concatenate([np.full(3, self.equivalent_stiffness), self.stiffness_[3:]])

    def compute(self, s: TaskSpaceState, memory: np.ndarray,
                learned: np.ndarray) -> tuple[LawOutput, np.ndarray, np.ndarray]:
        """Beliefs, action and the law for one tick; updates `memory` in place."""
        m = self.MEMORY
        h = advance_target(s, m, memory)
        y = target_position(s, m, memory)[:3]
        dy = np.asarray(s.tool_velocity[:3], dtype=float)
        mu_d = m.view(memory, "x_d")[:3].copy()
        selection = np.concatenate([s.force_axes, np.zeros(3)])
        motion = 1.0 - selection[:3]
        self.step(memory, y, dy, mu_d, h, motion)

        # rotation: base impedance; translational motion axes: the action alone (no damping);
        # force-controlled axes: the base class' damping and PI force loop
        k_rot = np.concatenate([np.zeros(3), self.stiffness_[3:]])
        kd = self.with_force_damping(critical_damping(s.inertia, k_rot + selection * self.stiffness_,
                                                      self.damping_ratio), s.force_axes)
        u_fc, force_error = self.force_control(s, memory)
        wrench = k_rot * s.pose_error + kd @ s.velocity_error
        wrench[:3] += motion * m.view(memory, "u")
        wrench += selection * np.concatenate([u_fc, np.zeros(3)])
        return LawOutput(wrench=wrench, stiffness=self.stiffness(s, memory), force_error=force_error), memory, learned
