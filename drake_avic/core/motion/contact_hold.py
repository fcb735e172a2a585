"""Holding at a felt contact: after a collision the plan stops going into it (numpy only).

The expected contacts are wrong by design, so a plan runs through the place where
a contact really is: after the impact the rest of the segment would press the
tool on into the obstacle at the plan's speed, and AVIC's feed-forward, which
pushes along the planned motion against the predicted resistance, adds what the
forward model learned of that press. A collision confirmed at time t0, the tool
moving along d before it, therefore stops the position reference along d: its
coordinate along d may not exceed the ceiling

    h(t) = h0 + v0 T (u − I(u)),    u = (t − t0) / T,    I(u) = ∫₀ᵘ σ,

with h0 = p(t0)·d and v0 = max(ṗ(t0)·d, 0) the reference's coordinate and speed
along d at t0, σ the C-infinity step of `eq:vel_prof` and T = `HOLD_BLEND_S`:
the reference decelerates smoothly (its speed along d is v0 (1 − σ(u))) and
comes to rest v0 T / 2 beyond where it was, instead of stopping in a jump. (It
stops there rather than at the tool's position at the onset: pulling the
reference back by its lead over the tool makes the tool leave the contact
and hit it again.) Velocity and acceleration follow. The hold lasts until the
plan itself moves back out below the ceiling (plan time `tau_release`: it backs
off) and is gone for the rest of the trial after that. Only the position
reference changes: a force-controlled axis keeps its force target, so where
the scenario asks for a press the press is what it asks.

A collision whose force change at the confirmation lies mostly on the plan's
force-controlled axes (more than half its square there) gets no hold: the
force control already presses with what the scenario asks, and the motion along
d is the plan's along another axis (a wall moved out of its segment's reach and
met while the tool slides along it, pressed against it by the force target).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from drake_avic.core.layout import Layout
from drake_avic.core.motion.profiles import smooth_step_integral_exact, smooth_step_scalar

__all__ = ["HOLD_BLEND_S", "HOLD_ROW", "ContactHold", "holds_from_rows", "release_tau"]

#: How long the reference takes to stop along the motion after a confirmed collision (s).
HOLD_BLEND_S = 0.05
#: One collision as the CollisionDetector reports it for a hold: when it was confirmed, the unit
#: direction of motion before it and the force change F − F0 at the confirmation (N; NaN rows: no
#: collision).
HOLD_ROW = Layout(t=1, direction=3, force_change=3)
_RELEASE_STEP_S = 0.005     # plan-time resolution of the search for the release


@dataclass(frozen=True)
class ContactHold:
    """One collision's hold (module docstring)."""

    t_start: float                  # t0, the confirmation, s
    direction: np.ndarray           # d, unit
    level: float                    # h0, m
    speed: float                    # v0, m/s
    tau_release: float              # plan time at which the plan backs out below the ceiling (inf: never)

    @property
    def final_level(self) -> float:
        """The ceiling once the reference has stopped (m along d)."""
        return self.level + 0.5 * self.speed * HOLD_BLEND_S

    def ceiling(self, t: float) -> tuple[float, float, float]:
        """h(t) and its first two time derivatives."""
        T, u = HOLD_BLEND_S, (t - self.t_start) / HOLD_BLEND_S
        if u >= 1.0:
            return self.final_level, 0.0, 0.0
        s, s1 = smooth_step_scalar(u)
        return (self.level + self.speed * T * (u - float(smooth_step_integral_exact(u))),
                self.speed * (1.0 - s), -self.speed * s1 / T)

    def apply(self, t: float, tau: float, p: np.ndarray, v: np.ndarray,
              a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The held (position, velocity, acceleration) at time t, plan time tau."""
        if t <= self.t_start or tau >= self.tau_release:
            return p, v, a
        d = self.direction
        h, h1, h2 = self.ceiling(t)
        along = float(p @ d)
        if along <= h:
            return p, v, a
        return p - (along - h) * d, v - (float(v @ d) - h1) * d, a - (float(a @ d) - h2) * d


def release_tau(motion_at: Callable[[float], tuple[np.ndarray, np.ndarray]], tau_start: float,
                tau_end: float, direction: np.ndarray, level: float) -> float:
    """The first plan time after tau_start at which the plan moves back out (its velocity
    against `direction`) at or below `level` along it, on a `_RELEASE_STEP_S` grid; inf if it
    never does. motion_at(tau) is the plan's (position, velocity) at plan time tau."""
    for tau in np.arange(tau_start + _RELEASE_STEP_S, tau_end + _RELEASE_STEP_S, _RELEASE_STEP_S):
        p, v = motion_at(float(tau))
        if float(p @ direction) <= level and float(v @ direction) < 0.0:
            return float(tau)
    return math.inf


def holds_from_rows(rows: np.ndarray, reference_at: Callable[[float], tuple[float, np.ndarray, np.ndarray]],
                    motion_at: Callable[[float], tuple[np.ndarray, np.ndarray]], tau_end: float,
                    force_axes_at: Callable[[float], np.ndarray] = lambda tau: np.zeros(3)) -> list[ContactHold]:
    """The holds of the collisions in `rows` (HOLD_ROW each, NaN rows skipped). reference_at(t)
    is the (plan time, position, velocity) the reference has at time t, motion_at(tau) the
    plan's (position, velocity) at plan time tau, tau_end the plan's duration, force_axes_at(tau)
    the plan's force-controlled axes there (3, 1 where controlled; a collision mostly on them
    gets no hold, module docstring)."""
    holds = []
    for row in np.asarray(rows, float).reshape(-1, HOLD_ROW.size):
        if math.isnan(row[0]):
            continue
        t0, d = float(row[0]), HOLD_ROW.view(row, "direction").copy()
        tau0, p0, v0 = reference_at(t0)
        change_sq = HOLD_ROW.view(row, "force_change") ** 2
        if 2.0 * float(change_sq @ force_axes_at(tau0)) > float(change_sq.sum()):
            continue
        hold = ContactHold(t0, d, float(p0 @ d), max(float(v0 @ d), 0.0), math.inf)
        holds.append(replace(hold, tau_release=release_tau(motion_at, tau0, tau_end, d, hold.final_level)))
    return holds
