"""Smooth velocity profiles (no Drake import).

`smooth_step` is the C-infinity blend of the paper's `eq:vel_prof`:
v(tau) = v1 + (v2 - v1) * sigma(tau) with
sigma(tau) = e^{-1/tau} / (e^{-1/tau} + e^{-1/(1-tau)}) on (0, 1), 0 before, 1 after.
Every derivative of sigma vanishes at tau = 0 and tau = 1.
"""
from __future__ import annotations

import bisect
import math

import numpy as np

_TABLE_TAU = np.linspace(0.0, 1.0, 4001)


def _bump(x: np.ndarray) -> np.ndarray:
    """e^{-1/x} for x > 0, 0 otherwise."""
    out = np.zeros_like(x, dtype=float)
    pos = x > 0
    out[pos] = np.exp(-1.0 / x[pos])
    return out


def smooth_step(tau: np.ndarray | float) -> np.ndarray:
    """sigma(tau) of `eq:vel_prof`: 0 for tau <= 0, 1 for tau >= 1, C-infinity."""
    t = np.asarray(tau, dtype=float)
    a, b = _bump(t), _bump(1.0 - t)
    return np.where(t >= 1.0, 1.0, np.where(t <= 0.0, 0.0, a / np.where(a + b > 0, a + b, 1.0)))


def smooth_step_derivatives(tau: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivatives of sigma with respect to tau (analytic)."""
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    inside = (t > 0.0) & (t < 1.0)
    ti = np.where(inside, t, 0.5)
    u = 1.0 - ti
    a, b = np.exp(-1.0 / ti), np.exp(-1.0 / u)
    da, db = a / ti**2, -b / u**2                      # d/dtau of a and of b
    d2a = a * (1.0 - 2.0 * ti) / ti**4
    d2b = b * (1.0 - 2.0 * u) / u**4                   # d2/dtau2 of e^{-1/(1-tau)}
    s = a + b
    ds, d2s = da + db, d2a + d2b
    first = (da * s - a * ds) / s**2
    second = (d2a * s - a * d2s) / s**2 - 2.0 * ds * (da * s - a * ds) / s**3
    return np.where(inside, first, 0.0), np.where(inside, second, 0.0)


_TABLE_SIGMA = smooth_step(_TABLE_TAU)
_TABLE_INTEGRAL = np.concatenate(
    [[0.0], np.cumsum(0.5 * (_TABLE_SIGMA[1:] + _TABLE_SIGMA[:-1]) * np.diff(_TABLE_TAU))])
_TABLE_INTEGRAL *= 0.5 / _TABLE_INTEGRAL[-1]   # exact value by symmetry: sigma(t) + sigma(1-t) = 1


def smooth_step_integral(tau: np.ndarray | float) -> np.ndarray:
    """Integral of sigma from 0 to tau (tau >= 1 continues linearly: 0.5 + (tau - 1))."""
    t = np.asarray(tau, dtype=float)
    inside = np.interp(np.clip(t, 0.0, 1.0), _TABLE_TAU, _TABLE_INTEGRAL)
    return np.where(t > 1.0, 0.5 + (t - 1.0), np.where(t < 0.0, 0.0, inside))


def smooth_step_scalar(tau: float) -> tuple[float, float]:
    """sigma(tau) and its first derivative for one float (the control loop's fast path)."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    u = 1.0 - tau
    a, b = math.exp(-1.0 / tau), math.exp(-1.0 / u)
    if a == 0.0:        # what the formulas give (and not 0 / 0 where tau * tau underflows too)
        return 0.0, 0.0
    s = a + b
    da, db = a / (tau * tau), -b / (u * u)
    return a / s, (da * s - a * (da + db)) / (s * s)


_TABLE_TAU_LIST, _TABLE_INTEGRAL_LIST = _TABLE_TAU.tolist(), _TABLE_INTEGRAL.tolist()


def smooth_step_integral_scalar(tau: float) -> float:
    """`smooth_step_integral` for one float."""
    if tau <= 0.0:
        return 0.0
    if tau >= 1.0:
        return 0.5 + (tau - 1.0)
    # np.interp's own arithmetic on floats (bit for bit; np.interp on one value costs ~5 µs)
    j = bisect.bisect_right(_TABLE_TAU_LIST, tau) - 1
    x0, y0 = _TABLE_TAU_LIST[j], _TABLE_INTEGRAL_LIST[j]
    if x0 == tau:
        return y0
    slope = (_TABLE_INTEGRAL_LIST[j + 1] - y0) / (_TABLE_TAU_LIST[j + 1] - x0)
    return slope * (tau - x0) + y0


# ---------------------------------------------------------------------------
# Additions for retiming (`drake_avic.core.motion.retiming`). Nothing above changes.
#
# Why sigma is C-infinity with every derivative zero at both ends: on (0, 1),
# sigma = L(x) with L(x) = 1 / (1 + e^{-x}) the logistic function and
# x(tau) = 1/(1 - tau) - 1/tau.  By the chain rule (Faa di Bruno), the n-th
# derivative is a finite sum of terms L^{(k)}(x) * prod x^{(j)}, where every
# L^{(k)} (k >= 1) is sigma (1 - sigma) times a polynomial in sigma, and
# sigma (1 - sigma) = 1 / (e^{x/2} + e^{-x/2})^2 <= e^{-|x|}.  Near tau = 0,
# |x| >= 1/tau - 2 while each x^{(j)} grows only like tau^{-(j+1)}, so every
# derivative is bounded by poly(1/tau) e^{-1/tau} -> 0 (and symmetrically at
# tau = 1, since sigma(tau) + sigma(1 - tau) = 1).  The constant pieces outside
# [0, 1] have zero derivatives too, so all one-sided derivatives agree at
# tau = 0 and tau = 1: sigma is C-infinity on the real line, yet not analytic
# at the ends (a flat function that is not constant).
# ---------------------------------------------------------------------------

_X_CUTOFF = 700.0   # beyond |x| = 700, sigma (1 - sigma) < e^{-700}: every derivative is 0 in float


def smooth_step_derivatives_upto3(tau: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """sigma and its first, second and third derivatives with respect to tau (analytic).

    Uses the logistic form sigma = L(x), x = 1/(1 - tau) - 1/tau, with
    L' = L (1 - L), L'' = L' (1 - 2L), L''' = L' (1 - 6L + 6L^2) and
    sigma' = L' x', sigma'' = L'' x'^2 + L' x'', sigma''' = L''' x'^3 + 3 L'' x' x'' + L' x'''.
    All derivatives are exactly 0 for tau <= 0 and tau >= 1.
    """
    t = np.asarray(tau, dtype=float)
    inside = (t > 0.0) & (t < 1.0)
    ti = np.where(inside, t, 0.5)
    u = 1.0 - ti
    x = 1.0 / u - 1.0 / ti
    live = inside & (np.abs(x) < _X_CUTOFF)
    xs = np.clip(x, -_X_CUTOFF, _X_CUTOFF)
    ti = np.where(live, ti, 0.5)
    u = 1.0 - ti
    L = 1.0 / (1.0 + np.exp(-xs))
    one_minus_L = 1.0 / (1.0 + np.exp(xs))          # 1 - L without cancellation near tau = 1
    L1 = L * one_minus_L
    L2 = L1 * (one_minus_L - L)
    L3 = L1 * (1.0 - 6.0 * L * one_minus_L)
    x1 = 1.0 / u**2 + 1.0 / ti**2
    x2 = 2.0 / u**3 - 2.0 / ti**3
    x3 = 6.0 / u**4 + 6.0 / ti**4
    d1 = L1 * x1
    d2 = L2 * x1**2 + L1 * x2
    d3 = L3 * x1**3 + 3.0 * L2 * x1 * x2 + L1 * x3
    zero = 0.0
    return (smooth_step(t), np.where(live, d1, zero), np.where(live, d2, zero), np.where(live, d3, zero))


def smooth_step_derivatives_upto3_scalar(tau: float) -> tuple[float, float, float, float]:
    """`smooth_step_derivatives_upto3` for one float, bit for bit (the same operations in the same
    order on floats; math.exp is the libm exp numpy's float64 exp calls without AVX-512)."""
    if not 0.0 < tau < 1.0:         # NaN too
        return float(smooth_step(tau)), 0.0, 0.0, 0.0
    u = 1.0 - tau
    a, b = math.exp(-1.0 / tau), math.exp(-1.0 / u)
    s = a + b
    sigma = a / (s if s > 0 else 1.0)
    x = 1.0 / u - 1.0 / tau
    if not abs(x) < _X_CUTOFF:
        return sigma, 0.0, 0.0, 0.0
    L = 1.0 / (1.0 + math.exp(-x))
    one_minus_L = 1.0 / (1.0 + math.exp(x))
    L1 = L * one_minus_L
    L2 = L1 * (one_minus_L - L)
    L3 = L1 * (1.0 - 6.0 * L * one_minus_L)
    x1 = 1.0 / u**2 + 1.0 / (tau * tau)      # numpy squares the 0-d array ti: x * x, not pow
    x2 = 2.0 / u**3 - 2.0 / tau**3
    x3 = 6.0 / u**4 + 6.0 / tau**4
    return (sigma, L1 * x1, L2 * x1**2 + L1 * x2, L3 * x1**3 + 3.0 * L2 * x1 * x2 + L1 * x3)


def smooth_step_third_derivative(tau: np.ndarray | float) -> np.ndarray:
    """sigma'''(tau): the derivative of jerk for v = v1 + (v2 - v1) sigma(t / T) is (v2 - v1) sigma''' / T^3."""
    return smooth_step_derivatives_upto3(tau)[3]


_GL_X, _GL_W = np.polynomial.legendre.leggauss(48)


def _smooth_step_open(x: np.ndarray) -> np.ndarray:
    """`smooth_step` for x in (0, 1) and x = 0, bit for bit, in a third of its time (the
    quadrature's nodes): e^{-1/x} is 0 in float below x = 1e-300, as for x <= 0."""
    a, b = np.exp(-1.0 / np.maximum(x, 1e-300)), np.exp(-1.0 / (1.0 - x))
    s = a + b
    return a / np.where(s > 0, s, 1.0)


def _integral_01_half(t: np.ndarray) -> np.ndarray:
    """int_0^t sigma for t in [0, 1/2] by 48-point Gauss-Legendre (error ~ 1e-16)."""
    nodes = 0.5 * t[..., None] * (_GL_X + 1.0)
    return 0.5 * t * np.sum(_GL_W * _smooth_step_open(nodes), axis=-1)


def smooth_step_integral_exact(tau: np.ndarray | float) -> np.ndarray:
    """Integral of sigma from 0 to tau to machine precision (~1e-16; `smooth_step_integral`'s table is ~1e-8).

    For tau in (1/2, 1] the symmetry sigma(t) + sigma(1 - t) = 1 gives
    I(tau) = tau - 1/2 + I(1 - tau), so I(1) = 1/2 exactly. Continues as 0 for
    tau < 0 and 1/2 + (tau - 1) for tau > 1, like `smooth_step_integral`.
    """
    t = np.asarray(tau, dtype=float)
    out = np.where(t >= 1.0, 0.5 + (t - 1.0), 0.0)
    inside = (t > 0.0) & (t < 1.0)
    if np.any(inside):                    # quadrature only where needed
        ti = t[inside]
        base = _integral_01_half(np.minimum(ti, 1.0 - ti))
        out[inside] = np.where(ti <= 0.5, base, ti - 0.5 + base)
    return out


def smooth_step_integral_exact_scalar(tau: float) -> float:
    """`smooth_step_integral_exact` for one float, bit for bit (one quadrature, no masks)."""
    if tau >= 1.0:
        return 0.5 + (tau - 1.0)
    if not tau > 0.0:       # NaN too
        return 0.0
    base = float(_integral_01_half(np.array([min(tau, 1.0 - tau)]))[0])
    return base if tau <= 0.5 else tau - 0.5 + base


# Seventh-order ("septic") smoothstep, the polynomial alternative the paper's
# related-work section attributes to grassmann2018smooth:
#   S(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7 on [0, 1], 0 before, 1 after.
#   S'   = 140 tau^3 (1 - tau)^3
#   S''  = 420 tau^2 (1 - tau)^2 (1 - 2 tau)
#   S''' = 840 tau (1 - tau) (5 tau^2 - 5 tau + 1)
#   S''''(0+) = 840, S''''(1-) = -840  (and 0 outside [0, 1])
# So S'..S''' vanish at both ends but S'''' does not: S is C^3 and not C^4.
# As a velocity blend v = v1 + (v2 - v1) S(t/T): velocity, acceleration, jerk
# and snap (d jerk / dt) are continuous, the derivative of snap (the 5th
# derivative of position) jumps by (v2 - v1) 840 / T^4 at t1 and t2.  Position
# is therefore C^4 (the "C^4 motion profile from a C^3 septic velocity profile").
# The C-infinity sigma has no such jump at any order.


def septic_step(tau: np.ndarray | float) -> np.ndarray:
    """S(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7, clamped to 0 / 1 outside [0, 1]."""
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return t**4 * (35.0 + t * (-84.0 + t * (70.0 - 20.0 * t)))


def septic_step_derivatives(tau: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """S', S'', S''' and S'''' (the last is discontinuous at 0 and 1; 0 outside, one-sided inside)."""
    t = np.asarray(tau, dtype=float)
    inside = (t > 0.0) & (t < 1.0)
    c = np.clip(t, 0.0, 1.0)
    u = 1.0 - c
    d1 = 140.0 * c**3 * u**3
    d2 = 420.0 * c**2 * u**2 * (1.0 - 2.0 * c)
    d3 = 840.0 * c * u * (5.0 * c * c - 5.0 * c + 1.0)
    d4 = 840.0 * (1.0 - 12.0 * c + 30.0 * c**2 - 20.0 * c**3)
    return (np.where(inside, d1, 0.0), np.where(inside, d2, 0.0),
            np.where(inside, d3, 0.0), np.where(inside, d4, 0.0))


def septic_step_integral(tau: np.ndarray | float) -> np.ndarray:
    """Exact integral of S from 0 to tau: 7 tau^5 - 14 tau^6 + 10 tau^7 - 2.5 tau^8 (= 1/2 at tau = 1)."""
    t = np.asarray(tau, dtype=float)
    c = np.clip(t, 0.0, 1.0)
    inside = c**5 * (7.0 + c * (-14.0 + c * (10.0 - 2.5 * c)))
    return np.where(t > 1.0, 0.5 + (t - 1.0), np.where(t < 0.0, 0.0, inside))
