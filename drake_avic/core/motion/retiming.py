"""Velocity-profile shaping and time maps (paper Section `sec:velocity-profile`).

Pure numpy. No Drake import, no I/O (the figure fig:velprofeg is `io.plots.plot_profiles`).

A transition-phase controller approaches the contact region boundary point
``p_c`` at a lower speed ``v2`` than the plan's nominal ``v1``. Following
`eq:vel_prof`, the speed blends from ``v1`` to ``v2`` over ``[t1, t2]`` with
``v(t) = v1 + (v2 - v1) sigma((t - t1) / T)``, ``T = t2 - t1``; it holds ``v2``
through the contact, and blends back to ``v1`` over ``[t3, t4]`` the same way.

Building blocks
---------------
`Blend`
    A unit step profile with its derivatives and exact integral: `SMOOTH`
    (the C-infinity sigma of `eq:vel_prof`) or `SEPTIC` (the seventh-order
    polynomial, C^3 as a velocity blend, i.e. a C^4 position profile).
`BlendedRate`
    r(t) = r0 + sum_k (r_k - r_{k-1}) sigma((t - a_k) / (b_k - a_k)) for
    non-overlapping transitions [a_k, b_k]: a piecewise "hold / blend" signal
    with closed-form derivatives (up to third) and closed-form integral
    (sigma saturates at 1, so the sum is exact on every piece and its integral
    is the sum of the scaled integrals of sigma), plus the inverse of the integral.
`SpeedProfile`
    A `BlendedRate` in path-speed units: arc length s(t), speed, acceleration,
    jerk and snap; `SpeedProfile.slowdown` builds the profile from `plan_slowdown`.
`TimeMap`
    A `BlendedRate` of speed scale factors scale(t) = v(t) / v_nominal,
    tau(t) = tau0 + int scale: the original plan's time. tau, its first three
    derivatives, and the inverse `t_of_tau`.
`retime`, `retime_sample`, `RetimedPlan`
    The chain rule: x(t) = p(tau(t)), x' = p' tau', x'' = p'' tau'^2 + p' tau'',
    x''' = p''' tau'^3 + 3 p'' tau' tau'' + p' tau'''.
"""
from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from drake_avic.core.motion.profiles import (
    septic_step,
    septic_step_derivatives,
    septic_step_integral,
    smooth_step_derivatives_upto3,
    smooth_step_derivatives_upto3_scalar,
    smooth_step_integral_exact,
    smooth_step_integral_exact_scalar,
)

ArrayLike = np.ndarray | float


# --------------------------------------------------------------------------- blends


@dataclass(frozen=True)
class Blend:
    """A unit step f: f = 0 for tau <= 0, 1 for tau >= 1, int_0^1 f = 1/2.

    ``derivatives(tau)`` returns (f, f', f'', f''') and ``integral(tau)`` the
    integral from 0 (continued as tau - 1/2 beyond 1). ``continuity`` is the
    highest order k such that f is C^k on the real line (math.inf for sigma).
    """

    name: str
    derivatives: Callable[[ArrayLike], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    integral: Callable[[ArrayLike], np.ndarray]
    continuity: float
    #: `derivatives` and `integral` for one float, bit for bit (None: through the array ones)
    derivatives_scalar: Callable[[float], tuple[float, float, float, float]] | None = None
    integral_scalar: Callable[[float], float] | None = None


def _septic_upto3(tau: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    d1, d2, d3, _ = septic_step_derivatives(tau)
    return septic_step(tau), d1, d2, d3


#: The C-infinity blend of `eq:vel_prof` (every derivative vanishes at 0 and 1).
SMOOTH = Blend("C-infinity (eq:vel_prof)", smooth_step_derivatives_upto3, smooth_step_integral_exact, math.inf,
               smooth_step_derivatives_upto3_scalar, smooth_step_integral_exact_scalar)
#: 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7: derivatives 1..3 vanish at the ends, the 4th does not.
SEPTIC = Blend("septic polynomial (C^3 velocity, C^4 position)", _septic_upto3, septic_step_integral, 3)


# --------------------------------------------------------------------------- generic piecewise blend


@dataclass(frozen=True)
class Transition:
    """Blend the rate to ``to`` over [start, end] (end > start)."""

    start: float
    end: float
    to: float


class BlendedRate:
    """A rate that holds its level and blends between levels over given windows.

    ``r(t) = r0 + sum_k (to_k - from_k) f((t - start_k) / T_k)`` for a `Blend` f
    and non-overlapping, sorted transitions. ``integral(t)`` is int_{t0}^t r
    in closed form.
    """

    def __init__(self, r0: float, transitions: Sequence[Transition], blend: Blend = SMOOTH,
                 t0: float = 0.0) -> None:
        self.r0, self.blend, self.t0 = float(r0), blend, float(t0)
        self.transitions = tuple(transitions)
        prev_end, prev_level = -math.inf, self.r0
        starts, durations, deltas = [], [], []
        for tr in self.transitions:
            if not tr.end > tr.start:
                raise ValueError(f"transition {tr} must have end > start")
            if tr.start < prev_end:
                raise ValueError(f"transition {tr} overlaps the previous one (ends at {prev_end})")
            starts.append(float(tr.start))
            durations.append(float(tr.end - tr.start))
            deltas.append(float(tr.to) - prev_level)
            prev_end, prev_level = tr.end, float(tr.to)
        self._a = np.asarray(starts, dtype=float)
        self._T = np.asarray(durations, dtype=float)
        self._d = np.asarray(deltas, dtype=float)
        self.levels = np.concatenate([[self.r0], [float(tr.to) for tr in self.transitions]])
        self._bp = np.array([x for tr in self.transitions for x in (tr.start, tr.end)], dtype=float)
        self._blend_integral_at_0 = self.blend.integral(-self._a / self._T)    # constant: once, not per call
        # Per transition (start, duration, change, level before, integral term at 0) as floats (`at`).
        self._pieces = list(zip(*(x.tolist() for x in (self._a, self._T, self._d, self.levels[:-1],
                                                      self._blend_integral_at_0))))
        self._integral_at_t0 = 0.0
        self._integral_at_t0 = float(self._raw_integral(np.asarray(self.t0)))

    # Each transition's local time; shape (..., K).
    def _local(self, t: np.ndarray) -> np.ndarray:
        return (t[..., None] - self._a) / self._T

    def derivatives(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """r, dr/dt, d2r/dt2, d3r/dt3 (held levels are returned exactly; only the active blend counts)."""
        t = np.asarray(t, dtype=float)
        if self._a.size == 0:
            z = np.zeros_like(t)
            return np.full_like(t, self.r0), z, z.copy(), z.copy()
        j = np.searchsorted(self._bp, t, side="right")         # even: hold piece j // 2, odd: blend (j - 1) // 2
        k = np.clip((j - 1) // 2, 0, self._a.size - 1)
        in_blend = (j % 2) == 1
        T, d = self._T[k], self._d[k]
        f, f1, f2, f3 = self.blend.derivatives(np.where(in_blend, (t - self._a[k]) / T, 0.0))
        return (np.where(in_blend, self.levels[k] + d * f, self.levels[j // 2]),
                np.where(in_blend, d * f1 / T, 0.0), np.where(in_blend, d * f2 / T**2, 0.0),
                np.where(in_blend, d * f3 / T**3, 0.0))

    def value(self, t: ArrayLike) -> np.ndarray:
        return self.derivatives(t)[0]

    def at(self, t: float, k: int) -> tuple[float, float, float, float]:
        """(integral(t), r, dr/dt, d2r/dt2) at one time t inside blend k, bit for bit as `integral`
        and `derivatives` give them, on floats (the retimer's tick in a blend)."""
        a, T, d, level, _ = self._pieces[k]
        if self.blend.derivatives_scalar is None:
            f, f1, f2, _ = (float(x) for x in self.blend.derivatives((t - a) / T))
        else:
            f, f1, f2, _ = self.blend.derivatives_scalar((t - a) / T)
        integral_at = self.blend.integral_scalar or (lambda u: float(self.blend.integral(u)))
        terms = []
        for a_i, T_i, d_i, _, at_0 in self._pieces:     # `_raw_integral`'s terms, summed by np.sum as there
            u = (t - a_i) / T_i
            I = 0.5 + (u - 1.0) if u >= 1.0 else integral_at(u) if u > 0.0 else 0.0
            terms.append(d_i * T_i * (I - at_0))
        integral = self.r0 * t + float(np.sum(np.array(terms))) - self._integral_at_t0
        return integral, level + d * f, d * f1 / T, d * f2 / T**2

    def _raw_integral(self, t: np.ndarray) -> np.ndarray:
        """int_0^t r (an antiderivative; `integral` shifts it to vanish at t0)."""
        out = self.r0 * t
        if self._a.size:
            # f's integral from start_k: T_k I((t - a_k)/T_k); from 0 subtract its value at t = 0.
            out = out + np.sum(self._d * self._T * (self.blend.integral(self._local(t))
                                                    - self._blend_integral_at_0), axis=-1)
        return out - self._integral_at_t0

    def integral(self, t: ArrayLike) -> np.ndarray:
        """int_{t0}^t r(t') dt' in closed form."""
        return self._raw_integral(np.asarray(t, dtype=float))

    def breakpoints(self) -> np.ndarray:
        """Start and end of every transition, sorted."""
        return self._bp.copy()

    def inverse_integral(self, y: ArrayLike, tol: float = 1e-13, max_iter: int = 100) -> np.ndarray:
        """t with integral(t) = y (requires r > 0 everywhere so the integral is increasing).

        Exact on hold pieces (linear); safeguarded Newton (bisection fallback) on
        blend pieces, bracketed by the piece's ends.
        """
        if np.any(self.levels <= 0.0):
            raise ValueError("inverse_integral needs a strictly positive rate")
        y = np.asarray(y, dtype=float)
        bp = self.breakpoints()
        if bp.size == 0:
            return self.t0 + y / self.r0
        Ybp = self.integral(bp)
        j = np.searchsorted(Ybp, y, side="right")            # piece index: 0 .. len(bp)
        # Hold pieces are the even ones (before first start, between end_k and start_{k+1}, after last end).
        level = self.levels[np.minimum(j // 2, self.levels.size - 1)]
        anchor = np.where(j == 0, bp[0], bp[np.clip(j - 1, 0, bp.size - 1)])
        Yanchor = np.where(j == 0, Ybp[0], Ybp[np.clip(j - 1, 0, bp.size - 1)])
        t = anchor + (y - Yanchor) / level
        blend_piece = (j % 2) == 1
        if np.any(blend_piece):
            lo = bp[np.clip(j - 1, 0, bp.size - 1)][blend_piece]
            hi = bp[np.clip(j, 0, bp.size - 1)][blend_piece]
            target = y[blend_piece] if y.ndim else y
            tb = self._newton(np.atleast_1d(target), np.atleast_1d(lo), np.atleast_1d(hi), tol, max_iter)
            if t.ndim:
                t[blend_piece] = tb
            else:
                t = tb[0]
        return np.asarray(t)

    def _newton(self, y, lo, hi, tol, max_iter):
        lo, hi = lo.copy(), hi.copy()
        Ylo = self.integral(lo)
        Yhi = self.integral(hi)
        # Start from the linear interpolation of the bracket.
        t = lo + (y - Ylo) * (hi - lo) / np.where(Yhi > Ylo, Yhi - Ylo, 1.0)
        for _ in range(max_iter):
            g = self.integral(t) - y
            lo = np.where(g < 0, t, lo)
            hi = np.where(g > 0, t, hi)
            step = g / self.value(t)
            t_new = t - step
            bad = ~((t_new > lo) & (t_new < hi))
            t_new = np.where(bad, 0.5 * (lo + hi), t_new)
            done = np.abs(t_new - t) <= tol * np.maximum(1.0, np.abs(t))
            t = t_new
            if np.all(done):
                break
        return t


# --------------------------------------------------------------------------- slow-down planning


def plan_slowdown(s_c: float, v1: float, v2: float, T: float, s0: float = 0.0, t0: float = 0.0) -> float:
    """t1 such that blending from v1 to v2 over [t1, t1 + T] ends exactly at arc length s_c.

    Moving at v1 from (t0, s0), s(t1 + T) = s0 + v1 (t1 - t0) + T (v1 + (v2 - v1) / 2)
    because int_0^1 sigma = 1/2 (for the septic blend too), so
    t1 = t0 + (s_c - s0 - T (v1 + v2) / 2) / v1.
    Raises ValueError if the blend cannot fit before s_c (t1 < t0) or v1 <= 0.
    """
    if v1 <= 0.0:
        raise ValueError("v1 must be positive")
    if T <= 0.0:
        raise ValueError("T must be positive")
    t1 = t0 + (s_c - s0 - 0.5 * T * (v1 + v2)) / v1
    if t1 < t0:
        raise ValueError(f"s_c - s0 = {s_c - s0:g} is shorter than the blend's own travel "
                         f"T (v1 + v2) / 2 = {0.5 * T * (v1 + v2):g}; shorten T or start earlier")
    return float(t1)


class SpeedProfile:
    """Path speed v(t): v1, blend to v2 over [t1, t2], hold v2, blend back to v1 over [t3, t4], v1.

    ``t3``/``t4`` may be None (hold v2 for good). Arc length is measured from
    ``s0`` at ``t0``. Methods take scalars or arrays of time.
    """

    def __init__(self, v1: float, v2: float, t1: float, t2: float, t3: float | None = None,
                 t4: float | None = None, s0: float = 0.0, t0: float = 0.0, blend: Blend = SMOOTH) -> None:
        if (t3 is None) != (t4 is None):
            raise ValueError("give both t3 and t4, or neither")
        if t3 is not None and t3 < t2:
            raise ValueError("the return blend must start after the approach blend ends (t3 >= t2)")
        self.v1, self.v2, self.t1, self.t2, self.t3, self.t4 = v1, v2, t1, t2, t3, t4
        self.s0 = float(s0)
        trans = [Transition(t1, t2, v2)]
        if t3 is not None:
            trans.append(Transition(t3, t4, v1))
        self.rate = BlendedRate(v1, trans, blend, t0=t0)

    @classmethod
    def slowdown(cls, s_c: float, v1: float, v2: float, T: float, hold: float | None = None,
                 T_return: float | None = None, s0: float = 0.0, t0: float = 0.0,
                 blend: Blend = SMOOTH) -> "SpeedProfile":
        """Reach arc length s_c at t2 = t1 + T with speed v2 (`plan_slowdown`); hold v2 for
        ``hold`` seconds after t2, then return to v1 over ``T_return`` (default T)."""
        t1 = plan_slowdown(s_c, v1, v2, T, s0, t0)
        t2 = t1 + T
        if hold is None:
            return cls(v1, v2, t1, t2, s0=s0, t0=t0, blend=blend)
        t3 = t2 + hold
        return cls(v1, v2, t1, t2, t3, t3 + (T if T_return is None else T_return), s0, t0, blend)

    @property
    def switch_times(self) -> tuple[float, ...]:
        return tuple(x for x in (self.t1, self.t2, self.t3, self.t4) if x is not None)

    def arc_length(self, t: ArrayLike) -> np.ndarray:
        """s(t) = s0 + int_{t0}^t v (closed form through the integral of sigma)."""
        return self.s0 + self.rate.integral(t)

    def speed(self, t: ArrayLike) -> np.ndarray:
        return self.rate.value(t)

    def acceleration(self, t: ArrayLike) -> np.ndarray:
        return self.rate.derivatives(t)[1]

    def jerk(self, t: ArrayLike) -> np.ndarray:
        return self.rate.derivatives(t)[2]

    def snap(self, t: ArrayLike) -> np.ndarray:
        """d(jerk)/dt = (v2 - v1) sigma''' / T^3 inside a blend."""
        return self.rate.derivatives(t)[3]

    def time_at(self, s: ArrayLike) -> np.ndarray:
        """Inverse of `arc_length` (needs positive speeds)."""
        return self.rate.inverse_integral(np.asarray(s, dtype=float) - self.s0)


# --------------------------------------------------------------------------- time map


@dataclass(frozen=True)
class ScaleSegment:
    """Blend the speed scale factor (v / v_nominal) to ``scale`` over [start, end]."""

    start: float
    end: float
    scale: float


class TimeMap:
    """t -> tau, the original plan's time, with dtau/dt = scale(t) > 0.

    ``scale`` starts at ``scale0`` (1 = the plan's own timing) and follows the
    `ScaleSegment` blends; tau(t0) = tau0. Integrated exactly per segment with
    the closed-form integral of the blend.
    """

    def __init__(self, segments: Sequence[ScaleSegment] = (), scale0: float = 1.0, t0: float = 0.0,
                 tau0: float = 0.0, blend: Blend = SMOOTH) -> None:
        self.segments, self.tau0 = tuple(segments), float(tau0)
        self.rate = BlendedRate(scale0, [Transition(s.start, s.end, s.scale) for s in self.segments],
                                blend, t0=t0)
        if np.any(self.rate.levels <= 0.0):
            raise ValueError("scale factors must be positive (tau must increase)")
        # Hold pieces (between blends): start time, tau there and the held scale, for `derivatives_at`.
        self._breaks = [float(x) for x in self.rate.breakpoints()]
        starts = [self._breaks[0] - 1.0 if self._breaks else t0] + self._breaks[1::2]
        self._holds = [(t, float(self.tau(t)), float(level)) for t, level in zip(starts, self.rate.levels)]

    @classmethod
    def slowdown(cls, tau_c: float, scale: float, T: float, hold: float | None = None,
                 T_return: float | None = None, blend: Blend = SMOOTH) -> "TimeMap":
        """Plan time tau_c (where the plan passes p_c) is reached at t2 = t1 + T with dtau/dt = scale.

        With tau(t) = t before t1, this is `plan_slowdown(tau_c, 1, scale, T)`. If the plan
        moves at v1 near p_c, the retimed speed there is scale * v1 (choose scale = v2 / v1).
        """
        t1 = plan_slowdown(tau_c, 1.0, scale, T)
        segs = [ScaleSegment(t1, t1 + T, scale)]
        if hold is not None:
            t3 = t1 + T + hold
            segs.append(ScaleSegment(t3, t3 + (T if T_return is None else T_return), 1.0))
        return cls(segs, blend=blend)

    def tau(self, t: ArrayLike) -> np.ndarray:
        return self.tau0 + self.rate.integral(t)

    def dtau_dt(self, t: ArrayLike) -> np.ndarray:
        return self.rate.derivatives(t)[0]

    def d2tau_dt2(self, t: ArrayLike) -> np.ndarray:
        return self.rate.derivatives(t)[1]

    def d3tau_dt3(self, t: ArrayLike) -> np.ndarray:
        return self.rate.derivatives(t)[2]

    def derivatives(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """tau, tau', tau'', tau'''."""
        r, r1, r2, _ = self.rate.derivatives(t)
        return self.tau(t), r, r1, r2

    def derivatives_at(self, t: float) -> tuple[float, float, float, float]:
        """`derivatives` at one time; while the scale is held, in closed form without numpy
        (the retimer calls this every control tick)."""
        j = bisect.bisect_right(self._breaks, t)
        if j % 2 == 0:
            start, tau, level = self._holds[j // 2]
            return tau + level * (t - start), level, 0.0, 0.0
        integral, r, r1, r2 = self.rate.at(t, (j - 1) // 2)
        return self.tau0 + integral, r, r1, r2

    def t_of_tau(self, tau: ArrayLike) -> np.ndarray:
        """The inverse map: t with tau(t) = tau."""
        return self.rate.inverse_integral(np.asarray(tau, dtype=float) - self.tau0)


# --------------------------------------------------------------------------- chain rule


@dataclass(frozen=True)
class RetimedSample:
    """x(t) = p(tau(t)) and its time derivatives; ``source`` is the sampler's raw output at tau."""

    t: np.ndarray
    tau: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray | None
    source: object = None


def _chain(tau1, tau2, tau3, p, dp, d2p, d3p):
    """Broadcast the scalar-in-time factors against the trailing dimensions of p'."""
    def b(x):
        x = np.asarray(x, dtype=float)
        return x.reshape(x.shape + (1,) * (np.ndim(dp) - x.ndim))
    v = dp * b(tau1)
    a = d2p * b(tau1) ** 2 + dp * b(tau2)
    j = None if d3p is None else d3p * b(tau1) ** 3 + 3.0 * d2p * b(tau1) * b(tau2) + dp * b(tau3)
    return v, a, j


def retime(time_map: TimeMap, t: ArrayLike, p: Callable, dp: Callable, d2p: Callable,
           d3p: Callable | None = None) -> RetimedSample:
    """Retime a path given as callables of the plan time tau (vectorised over t if they are).

    velocity = p' tau', acceleration = p'' tau'^2 + p' tau'',
    jerk = p''' tau'^3 + 3 p'' tau' tau'' + p' tau''' (None without d3p).
    The callables receive tau with t's shape and should return arrays whose
    leading dimensions match it (e.g. (N, 3) for N times).
    """
    t = np.asarray(t, dtype=float)
    tau, tau1, tau2, tau3 = time_map.derivatives(t)
    P, D1, D2 = (np.asarray(f(tau), dtype=float) for f in (p, dp, d2p))
    D3 = None if d3p is None else np.asarray(d3p(tau), dtype=float)
    v, a, j = _chain(tau1, tau2, tau3, P, D1, D2, D3)
    return RetimedSample(t, tau, P, v, a, j)


def retime_sample(sample: Callable[[float], object], time_map: TimeMap, t: float,
                  jerk_step: float | None = 1e-4) -> RetimedSample:
    """Retime a plan sampler (e.g. `TaskPlan.sample`) at one time t.

    The sampler returns an object with ``position``, ``velocity`` and
    ``acceleration`` (d/dtau); p''' is estimated by a central difference of the
    sampler's acceleration with step ``jerk_step`` (None: no jerk).
    """
    tau, tau1, tau2, tau3 = time_map.derivatives_at(float(t))
    raw = sample(tau)
    P, D1, D2 = (np.asarray(getattr(raw, k), dtype=float) for k in ("position", "velocity", "acceleration"))
    j = None
    if jerk_step is not None:
        D3 = (np.asarray(sample(tau + jerk_step).acceleration, dtype=float)
              - np.asarray(sample(tau - jerk_step).acceleration, dtype=float)) / (2.0 * jerk_step)
        j = D3 * tau1 ** 3 + 3.0 * D2 * tau1 * tau2 + D1 * tau3
    # `_chain` for one time (the retimer calls this every control tick)
    return RetimedSample(t, tau, P, D1 * tau1, D2 * tau1 ** 2 + D1 * tau2, j, raw)


class RetimedPlan:
    """Drop-in `sample(t)` for a plan under a `TimeMap`.

    Returns the plan's own sample at tau(t) (force targets etc. follow the plan
    time) with position, velocity and acceleration replaced by the retimed ones
    when the sample is a dataclass (like `drake_avic.core.motion.plan.PlanSample`), else a
    `RetimedSample`.
    """

    def __init__(self, plan_sample: Callable[[float], object], time_map: TimeMap) -> None:
        self.plan_sample, self.time_map = plan_sample, time_map

    def sample(self, t: float):
        r = retime_sample(self.plan_sample, self.time_map, t, jerk_step=None)
        if dataclasses.is_dataclass(r.source):
            return dataclasses.replace(r.source, position=r.position, velocity=r.velocity,
                                       acceleration=r.acceleration)
        return r


def retimed_values(plan, time_map: TimeMap, t: float):
    """(plan time, position, velocity, acceleration, plan values) of `plan` (a `TaskPlan`)
    re-timed by `time_map` at time t: `retime_sample` without its jerk, on
    `TaskPlan.sample_values` (the same arithmetic, fewer objects per tick)."""
    tau, tau1, tau2, _ = time_map.derivatives_at(t)
    values = plan.sample_values(tau)
    _, dp, d2p = values[:3]
    return tau, values[0], dp * tau1, d2p * tau1 ** 2 + dp * tau2, values


def retimed_reference(plan, time_map: TimeMap, t: float) -> tuple[float, np.ndarray, np.ndarray]:
    """(plan time, position, velocity) of `plan` re-timed by `time_map` at time t."""
    tau, p, v, _, _ = retimed_values(plan, time_map, t)
    return tau, p, v
