"""The hybrid force–impedance law of `eq:basic_ctrl` (without H, which the host adds).

    u = Kp·Δx + Kd·Δẋ + u_fc + u_ff

Task-space vectors are [force (3), torque (3)] / [linear (3), angular (3)],
world frame. Kp acts on motion axes only; on force-controlled axes u_fc is a
PI force controller with anti-windup. Kd acts on all axes. Subclasses (AVIC,
baselines) override `stiffness` and `feed_forward`.

A law is a function of its memory: it holds only its parameters (set in
`__init__`, never written by `compute`); what it carries from one tick to the
next is a flat float vector named by `MEMORY` (reset to `initial_memory()` at
each trial), and what it carries from trial to trial one named by `LEARNED`
(`initial_learned()`). `compute(state, memory, learned)` updates both in place
(the host passes its next-state buffers, pre-filled with the current state) and
returns `(LawOutput, memory, learned)`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np
from numba import njit

from drake_avic.core.estimators.learned_fields import numbers
from drake_avic.core.layout import EMPTY, Layout

#: Task-space stiffness [x, y, z (N/m), rx, ry, rz (N·m/rad)] in free space (`controller.stiffness_free`;
#: where every adaptive law starts) ...
STIFFNESS_FREE: tuple[float, ...] = (300.0, 300.0, 300.0, 30.0, 30.0, 30.0)
#: ... and its bound Kmax (`controller.stiffness_max`; the comparison's Kmax = 2000 N/m).
STIFFNESS_MAX: tuple[float, ...] = (2000.0, 2000.0, 2000.0, 150.0, 150.0, 150.0)
#: The highest stiffness a scenario may give any law (Kfree, Kmax, the transition's Kp*): KUKA's
#: Cartesian impedance mode of the iiwa stops at 5000 N/m and 300 N·m/rad; a stiffer spring than
#: the arm renders is a typo, not a setting.
STIFFNESS_LIMIT: tuple[float, ...] = (5000.0, 5000.0, 5000.0, 300.0, 300.0, 300.0)


@dataclass
class ForceGains:
    """The hybrid law's damping and force-control gains and their defaults, shared by every law
    (`controller.damping_ratio`, `controller.force_*`)."""

    damping_ratio: float = 1.0
    force_p_gain: float = 0.5
    force_i_gain: float = 5.0  # 1/s
    force_integral_limit_N: float = 20.0
    force_damping_N_s_m: float = 0.0  # damping on force-controlled axes (0: the motion axes' Kd)


def force_gains(gains: ForceGains) -> dict[str, float]:
    """The `ForceGains` part of `gains` as keyword arguments of a law."""
    return {f.name: getattr(gains, f.name) for f in dataclasses.fields(ForceGains)}


@dataclass
class SharedGains(ForceGains):
    """What every law is built from besides its own section: Kfree, Kmax (`controller.stiffness_*`)
    and the force gains. The scenario's `controller` section is one (`config.Controller`)."""

    stiffness_free: list[float] = field(default_factory=lambda: list(STIFFNESS_FREE))
    stiffness_max: list[float] = field(default_factory=lambda: list(STIFFNESS_MAX))


class ParamsCheck(Protocol):
    """What `check(check)` of a law's params dataclass is given (by `config.validation`): each
    method fails at the named field of the section (dotted when nested: `igmm.v_min`)."""

    def positive(self, name: str, value: float) -> None: ...
    def nonnegative(self, name: str, value: float) -> None: ...
    def choice(self, name: str, value: str, allowed: Sequence[str], what: str) -> None: ...
    def file(self, name: str, value: str) -> None: ...      # a file that must exist ("": none)
    def fail(self, name: str, message: str) -> None: ...


#: `impedance.gains`: the constant stiffness is Kmax or Kfree.
IMPEDANCE_GAINS: tuple[str, ...] = ("max", "free")


@dataclass
class ImpedanceParams:
    """The `impedance` law's section: `gains` "max" (Kp = Kmax) or "free" (Kp = Kfree)."""

    gains: str = "max"

    def check(self, check: ParamsCheck) -> None:
        """The values a scenario may give."""
        check.choice("gains", self.gains, IMPEDANCE_GAINS, "impedance_gains")


@dataclass
class TaskSpaceState:
    """What a law sees at one control tick (world frame)."""

    t: float
    dt: float
    pose_error: np.ndarray           # Δx: [p_d - p, rotation still to go as axis-angle]
    velocity_error: np.ndarray       # Δẋ: V_d - V
    tool_velocity: np.ndarray        # V: [v, ω]
    inertia: np.ndarray              # Λ: task-space (operational-space) inertia, 6x6
    measured_force: np.ndarray       # external force on the tool (sensor)
    measured_torque: np.ndarray
    force_target: np.ndarray         # force the tool should apply to the environment
    force_axes: np.ndarray           # 0..1 per world axis: weight of force control
    desired_velocity: np.ndarray = field(default_factory=lambda: np.zeros(6))   # V_d
    inputs: dict = field(default_factory=dict)   # the law's own input ports (INPUTS), by name


@dataclass
class LawOutput:
    wrench: np.ndarray               # task-space wrench the law asks for (H excluded)
    stiffness: np.ndarray            # diagonal of Kp in use (6)
    force_error: np.ndarray          # F_d − F_applied on force-controlled axes (3)
    extras: dict = field(default_factory=dict)   # the law's own output ports (OUTPUTS), by name
    feed_forward: np.ndarray = field(default_factory=lambda: np.zeros(6))   # u_ff within `wrench`


def _sqrtm_spd(A: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    return (V * np.sqrt(np.maximum(w, 0.0))) @ V.T


def critical_damping(inertia: np.ndarray, stiffness: np.ndarray, damping_ratio: float = ForceGains.damping_ratio,
                     inertia_sqrt: np.ndarray | None = None) -> np.ndarray:
    """Kd = ζ(Λ^½ K^½ + K^½ Λ^½): critical damping of Λ ë + Kd ė + K e = 0 for a heavy arm.

    The factorisation design of Albu-Schäffer et al. (2003); it reduces to
    2ζ·sqrt(Λ K) when Λ is diagonal, unlike the unit-mass 2·sqrt(K).
    """
    L = _sqrtm_spd(inertia) if inertia_sqrt is None else inertia_sqrt
    return _factorised_damping(np.ascontiguousarray(L, dtype=float), np.asarray(stiffness, dtype=float),
                               float(damping_ratio))


@njit(cache=True)
def _factorised_damping(L: np.ndarray, stiffness: np.ndarray, damping_ratio: float) -> np.ndarray:
    n = L.shape[0]
    k = np.sqrt(np.maximum(stiffness, 0.0))
    kd = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            kd[i, j] = damping_ratio * (L[i, j] * k[j] + k[i] * L[i, j])
    return kd


@njit(cache=True)
def cached_damping(memory: np.ndarray, at: np.ndarray, inertia: np.ndarray, stiffness: np.ndarray,
                   damping_ratio: float) -> np.ndarray:
    """`_factorised_damping` with the Λ^½ cached in memory (`at`: where the cached Λ, its root,
    the tolerance and the cached flag start), or a (0, 0) array when that cache is stale."""
    n = inertia.shape[0]
    reference = memory[at[0]:at[0] + n * n].reshape((n, n))
    if not memory[at[3]] or _max_abs_difference(inertia, reference) > memory[at[2]]:
        return np.empty((0, 0))
    return _factorised_damping(memory[at[1]:at[1] + n * n].reshape((n, n)), stiffness, damping_ratio)


@njit(cache=True)
def _max_abs_difference(a: np.ndarray, b: np.ndarray) -> float:
    worst = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            worst = max(worst, abs(a[i, j] - b[i, j]))
    return worst


@njit(cache=True)
def pi_force_control(force_axes, measured_force, force_target, integral, dt, p_gain, i_gain, bound):
    """u_fc and F_d − F_applied on the axes with force_axes > 1e-6; the integral in place."""
    u_fc, error = np.zeros(3), np.zeros(3)
    for i in range(3):
        if force_axes[i] <= 1e-6:
            integral[i] = 0.0
            continue
        error[i] = force_target[i] + measured_force[i]           # applied = −measured
        # Integrate in proportion to the axis' force-control weight, so an axis
        # blending in from motion control does not wind up meanwhile.
        value = integral[i] + force_axes[i] * error[i] * dt
        integral[i] = min(max(value, -bound), bound) if i_gain > 0 else value
        u_fc[i] = force_target[i] + p_gain * error[i] + i_gain * integral[i]
    return u_fc, error


@njit(cache=True)
def _hybrid_wrench(kp, pose_error, kd, velocity_error, force_axes, u_fc, u_ff):
    """(1 − S) Kp Δx + Kd Δẋ + S u_fc + u_ff of `eq:basic_ctrl` without H, S the selection of
    force-controlled axes (force_axes, then 0 for the rotations); numpy's order of operations."""
    damping = kd @ velocity_error          # numba's @ is numpy's BLAS call: the same sums
    wrench = np.empty(6)
    for i in range(6):
        selection, fc = (force_axes[i], u_fc[i]) if i < 3 else (0.0, 0.0)
        wrench[i] = (1.0 - selection) * kp[i] * pose_error[i] + damping[i] + selection * fc + u_ff[i]
    return wrench


#: Λ^½ is recomputed when Λ has changed by more than this (relative, max-norm).
INERTIA_SQRT_TOLERANCE = 0.01


class HybridForceImpedanceLaw:
    """Constant-gain hybrid force–impedance law (`eq:basic_ctrl`), the `impedance` kind.

    Parameters
    ----------
    stiffness : the 6 diagonal entries of Kp (N/m, N·m/rad).
    damping_ratio : ζ of the operational-space critical damping.
    force_p_gain, force_i_gain : PI gains of the force loop (-, 1/s).
    force_integral_limit_N : bound of the integral term (anti-windup).
    force_damping_N_s_m : extra damping on force-controlled axes.

    Memory: `force_integral` (3); the Λ^½ cache `inertia` (6, 6) it was taken of,
    `inertia_sqrt` (6, 6), `inertia_tolerance`, `inertia_cached` (0/1).

    Subclasses may declare more ports of the hosting controller: `INPUTS`
    (name -> (size, value when unconnected)) arrive in `TaskSpaceState.inputs`;
    `OUTPUTS` (name -> size) are filled from `LawOutput.extras`.
    """

    INPUTS: dict[str, tuple[int, float]] = {}
    OUTPUTS: dict[str, int] = {}

    def __init__(self, stiffness, damping_ratio: float = ForceGains.damping_ratio,
                 force_p_gain: float = ForceGains.force_p_gain,
                 force_i_gain: float = ForceGains.force_i_gain,
                 force_integral_limit_N: float = ForceGains.force_integral_limit_N,
                 force_damping_N_s_m: float = ForceGains.force_damping_N_s_m) -> None:
        self.stiffness_ = np.asarray(stiffness, dtype=float)
        self.damping_ratio = damping_ratio
        self.force_p_gain = force_p_gain
        self.force_i_gain = force_i_gain
        self.force_integral_limit_N = force_integral_limit_N
        self.force_damping_N_s_m = force_damping_N_s_m
        # The integrator's bound, so that i_gain · integral stays within force_integral_limit_N.
        self._integral_bound = float(force_integral_limit_N / force_i_gain if force_i_gain > 0 else np.inf)
        self.MEMORY = Layout(self._memory_parts())
        self.LEARNED = EMPTY
        self._inertia_cache_at = np.array([self.MEMORY.slices[name].start for name in (
            "inertia", "inertia_sqrt", "inertia_tolerance", "inertia_cached")], dtype=np.int64)

    @classmethod
    def from_params(cls, params: ImpedanceParams, gains: SharedGains) -> HybridForceImpedanceLaw:
        """The `impedance` law of its section and the shared gains."""
        stiffness = gains.stiffness_max if params.gains == "max" else gains.stiffness_free
        return cls(stiffness, **force_gains(gains))

    # --- memory and learned state -----------------------------------------------------------
    def _memory_parts(self) -> dict:
        return {"force_integral": 3, "inertia": (6, 6), "inertia_sqrt": (6, 6), "inertia_tolerance": 1,
                "inertia_cached": 1}

    def initial_memory(self) -> np.ndarray:
        """The memory at the start of a trial."""
        return np.zeros(self.MEMORY.size)

    def initial_learned(self) -> np.ndarray:
        """The learned state before the first trial."""
        return np.zeros(self.LEARNED.size)

    def export_learned_state(self, learned: np.ndarray) -> dict:
        """JSON-able named dump of `learned`."""
        return {name: part.tolist() for name, part in self.LEARNED.as_dict(learned).items()}

    def import_learned_state(self, state: dict) -> np.ndarray:
        """The learned vector that `export_learned_state` dumped as `state`."""
        learned = self.initial_learned()
        if not state:                               # nothing learned yet
            return learned
        for name, shape in self.LEARNED.parts.items():
            if name not in state:
                raise ValueError(f"learned state: no {name!r} (expected {sorted(self.LEARNED.parts)})")
            value = numbers(state[name], name)          # exact: no bool, no "1.0" (FieldError)
            if value.shape != shape:
                raise ValueError(f"learned state: {name!r} has shape {value.shape}, expected {shape}")
            self.LEARNED.view(learned, name)[...] = value
        return learned

    def damping_matrix(self, inertia: np.ndarray, stiffness: np.ndarray, memory: np.ndarray) -> np.ndarray:
        """`critical_damping`, with Λ^½ reused while Λ changes by under 1 % (it moves slowly)."""
        kd = cached_damping(memory, self._inertia_cache_at, inertia, np.asarray(stiffness, dtype=float),
                             float(self.damping_ratio))
        return kd if kd.shape[0] else self.recached_damping(inertia, stiffness, memory)

    def recached_damping(self, inertia: np.ndarray, stiffness: np.ndarray, memory: np.ndarray) -> np.ndarray:
        """`critical_damping` with Λ^½ computed anew and cached in memory (the cache was stale)."""
        m = self.MEMORY
        reference, root = m.view(memory, "inertia"), m.view(memory, "inertia_sqrt")
        tolerance, cached = m.view(memory, "inertia_tolerance"), m.view(memory, "inertia_cached")
        reference[:] = inertia
        root[:] = _sqrtm_spd(inertia)
        tolerance[0] = INERTIA_SQRT_TOLERANCE * np.abs(inertia).max()
        cached[0] = 1.0
        return critical_damping(inertia, stiffness, self.damping_ratio, root)

    # --- hooks for adaptive laws -----------------------------------------------------------
    def stiffness(self, s: TaskSpaceState, memory: np.ndarray) -> np.ndarray:
        """Diagonal of Kp for this tick."""
        return self.stiffness_

    def feed_forward(self, s: TaskSpaceState, memory: np.ndarray) -> np.ndarray:
        """u_ff for this tick (task-space wrench)."""
        return np.zeros(6)

    # --- the law ---------------------------------------------------------------------------
    def force_control(self, s: TaskSpaceState, memory: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """u_fc (3) and the force error F_d − F_applied (3), PI with a clamped integrator."""
        integral = self.MEMORY.view(memory, "force_integral")
        return pi_force_control(np.asarray(s.force_axes, dtype=float), np.asarray(s.measured_force, dtype=float),
                                 np.asarray(s.force_target, dtype=float), integral, float(s.dt),
                                 float(self.force_p_gain), float(self.force_i_gain), self._integral_bound)

    def with_force_damping(self, kd: np.ndarray, force_axes: np.ndarray) -> np.ndarray:
        """Kd plus `force_damping_N_s_m` on the force-controlled axes (every law adds it)."""
        if self.force_damping_N_s_m <= 0:
            return kd
        return kd + np.diag(np.concatenate([force_axes, np.zeros(3)]) * self.force_damping_N_s_m)

    def compute(self, s: TaskSpaceState, memory: np.ndarray,
                learned: np.ndarray) -> tuple[LawOutput, np.ndarray, np.ndarray]:
        """`eq:basic_ctrl` for one tick; updates `memory` in place."""
        kp = self.stiffness(s, memory)
        kd = self.with_force_damping(self.damping_matrix(s.inertia, kp, memory), s.force_axes)
        u_fc, force_error = self.force_control(s, memory)
        u_ff = self.feed_forward(s, memory)
        wrench = _hybrid_wrench(np.asarray(kp, dtype=float), np.asarray(s.pose_error, dtype=float), kd,
                                np.asarray(s.velocity_error, dtype=float), np.asarray(s.force_axes, dtype=float),
                                u_fc, np.asarray(u_ff, dtype=float))
        return LawOutput(wrench=wrench, stiffness=kp, force_error=force_error, feed_forward=u_ff), memory, learned
