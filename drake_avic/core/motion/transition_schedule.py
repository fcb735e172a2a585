"""Where and how the plan is slowed and the controllers blended around anticipated contacts.

Pure numpy, no Drake. Paper Sections "Transition-phase controller for contact
changes" and "Smooth Transition between Controllers" (`eq:ctrl_interp`,
`eq:vel_prof`). From the contact beliefs (the regions C) and the plan P:

1. `transition_windows`: for each belief, its plan segment (`segment`, given
   with the expected contact or the one it was felt in) or else the one that passes closest
   to it (Mahalanobis distance to its mean over the segment's motion-controlled
   axes: on force-controlled axes the tool sits on the surface, not on the
   plan, which pushes into it), and in that segment the first
   stretch of plan time [tau_in, tau_out] where the plan lies inside the
   belief's n-sigma region: tau_in is where the plan crosses the boundary
   point p_c. An impact-less window ends where the plan leaves the region; a
   collision's is held to the end of its segment, since the tool stops at the
   contact (and the window ends when the contact is felt, below; the tool
   lags the plan, so the plan's own exit from the region says little). A collision's window slows the plan by
   `scale` = v2 / (plan speed at the point nearest the belief's mean), so that
   the tool meets the contact at the approach speed v2; an impact-less one
   keeps the plan's speed (scale 1). Overlapping windows merge (the slower
   scale, collision if either is).
2. `TransitionSchedule`: the time map tau(t) (`retiming.TimeMap`) and the
   blending weight alpha(t). Before each window the speed scale and alpha
   blend over T with the C-infinity sigma so that both are complete when the
   plan reaches p_c (tau_in) (alpha = sigma(t/T) rather than eq:ctrl_interp's linear
   t/T, so that the blended command is C-infinity too); they hold through the window and blend back over
   T from tau_out. `after_contact(t)` returns the schedule in which the
   window active at t ends at t (the return to the nominal speed "after the
   contact"); its past is identical (the map is rebuilt from the same windows).
   alpha is released later, where the window would have ended (`tau_release`,
   the end of the collision's segment): the tool stays on the transition-phase
   controller while the plan finishes pushing into the contact.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, Mapping, NamedTuple, Optional

import numpy as np

from drake_avic.core.motion.profiles import smooth_step_scalar
from drake_avic.core.motion.retiming import ScaleSegment, TimeMap

#: T of eq:ctrl_interp and of the eq:vel_prof speed blends (s): `contact_handling.blend_time_s`.
BLEND_TIME_S = 0.2
#: The region C of a belief: its covariance ellipsoid at this many standard deviations
#: (`contact_handling.region_n_std`).
REGION_N_STD = 2.0

__all__ = ["ContactRegion", "TransitionWindow", "ScheduledWindow", "TransitionSchedule", "transition_windows"]

MIN_BLEND_S = 0.02        # a blend squeezed by a window that starts too early is never shorter
_SAMPLE_S = 0.002         # plan-time resolution of the window search


@dataclass(frozen=True)
class TransitionWindow:
    """A stretch of plan time handled by a transition-phase controller."""

    name: str            # the belief(s) it serves ("a+b" when merged)
    kind: str            # "collision" or "impactless"
    tau_in: float        # plan time at p_c, the region's boundary along the plan
    tau_out: float       # plan time where the window ends
    scale: float         # speed scale factor inside (v2 / v_plan; 1 for impact-less)
    tau_release: float | None = None    # plan time where alpha falls (None: tau_out)


@dataclass(frozen=True)
class ScheduledWindow:
    """A window with its blend times: alpha and the scale rise over [t1, t2]; the scale falls
    over [t3, t4] (t4 = t3 for an impact-less window: its speed is the plan's), alpha over [a3, a4]."""

    window: TransitionWindow
    t1: float
    t2: float
    t3: float
    t4: float
    a3: float
    a4: float

    def alpha(self, t: float) -> float:
        if t < self.t1 or t > self.a4:
            return 0.0
        if t < self.t2:
            return smooth_step_scalar((t - self.t1) / (self.t2 - self.t1))[0]
        if t <= self.a3:
            return 1.0
        return 1.0 - smooth_step_scalar((t - self.a3) / (self.a4 - self.a3))[0]


def _mahalanobis(P: np.ndarray, mean: np.ndarray, cov: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Distance of the points P to N(mean, cov) marginalised onto `axes`."""
    d = (P - mean)[:, axes]
    return np.sqrt(np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov[np.ix_(axes, axes)]), d))


class ContactRegion(NamedTuple):
    """A contact belief as the schedule reads it (a snapshot: this floor does not call the
    estimators' beliefs)."""

    name: str
    kind: str                       # "collision" | "impactless"
    mean: np.ndarray                # 3
    covariance: np.ndarray          # 3 x 3
    segment: Optional[int] = None   # the plan segment it is met in (None: the closest)


def transition_windows(plan, beliefs: Iterable[ContactRegion], approach_speeds: Mapping[str, float],
                       n_std: float = REGION_N_STD) -> list[TransitionWindow]:
    """The windows of every belief the plan enters (module docstring, step 1).

    `plan` is a `plan.TaskPlan`; `beliefs` yields `ContactRegion`s (or objects with their
    fields); `approach_speeds` maps collision names to v2 (m/s).
    """
    taus = np.arange(0.0, plan.duration_s + _SAMPLE_S, _SAMPLE_S)
    samples = [plan.sample(t) for t in taus]
    P = np.array([s.position for s in samples])
    speed = np.array([np.linalg.norm(s.velocity) for s in samples])
    seg = np.array([plan.segment_index(t) for t in taus])
    motion_axes = [np.flatnonzero(f == 0) for f in plan.forces]
    candidates = [i for i in range(len(plan.durations))          # moving, not all force-controlled
                  if speed[seg == i].max() > 1e-6 and motion_axes[i].size]
    windows = []
    for b in beliefs:
        if not candidates:
            break
        m = np.full(len(taus), np.inf)
        for i in candidates:
            m[seg == i] = _mahalanobis(P[seg == i], np.asarray(b.mean, float),
                                       np.asarray(b.covariance, float), motion_axes[i])
        nearest = b.segment if getattr(b, "segment", None) is not None else \
            min(candidates, key=lambda i: m[seg == i].min())
        idx = np.flatnonzero((seg == nearest) & (m <= n_std))
        if idx.size == 0:
            continue                       # the plan does not reach this region
        breaks = np.flatnonzero(np.diff(idx) > 1)
        run = idx[: breaks[0] + 1] if breaks.size else idx          # the first contiguous stretch
        scale, end = 1.0, run[-1]
        if b.kind == "collision":
            k = run[np.argmin(m[run])]
            v_plan = speed[k] if speed[k] > 0.1 * speed[run].max() else speed[run].max()
            scale = float(np.clip(approach_speeds[b.name] / max(v_plan, 1e-9), 1e-3, 1.0))
            end = np.flatnonzero(seg == nearest)[-1]     # held until the contact is felt
        windows.append(TransitionWindow(b.name, b.kind, float(taus[run[0]]), float(taus[end]), scale))
    return _merge(sorted(windows, key=lambda w: w.tau_in))


def _merge(windows: list[TransitionWindow]) -> list[TransitionWindow]:
    out: list[TransitionWindow] = []
    for w in windows:
        if out and w.tau_in <= out[-1].tau_out:
            a = out[-1]
            out[-1] = TransitionWindow(f"{a.name}+{w.name}",
                                       "collision" if "collision" in (a.kind, w.kind) else "impactless",
                                       a.tau_in, max(a.tau_out, w.tau_out), min(a.scale, w.scale))
        else:
            out.append(w)
    return out


class TransitionSchedule:
    """The time map and alpha(t) for a list of windows (module docstring, step 2)."""

    def __init__(self, windows: Iterable[TransitionWindow] = (), blend_s: float = BLEND_TIME_S) -> None:
        if not blend_s > 0:
            raise ValueError(f"blend time must be > 0, got {blend_s}")
        self.windows = sorted(windows, key=lambda w: w.tau_in)
        self.blend_s = float(blend_s)
        segments, times = [], []
        t, tau, level = 0.0, 0.0, 1.0          # the end of the last blend
        for w in self.windows:
            t1, t2, tau, level, seg = self._blend(t, tau, level, w.scale, w.tau_in)
            segments += seg
            t3 = t2 + max(w.tau_out - tau, 0.0) / level
            t, tau, level, seg = self._blend_from(t3, max(w.tau_out, tau), level, 1.0)
            segments += seg
            times.append((t1, t2, t3, t))
        self.time_map = TimeMap(segments)
        self.scheduled = []
        for w, (t1, t2, t3, t4) in zip(self.windows, times):
            a3 = t3 if w.tau_release is None else max(t3, float(self.time_map.t_of_tau(w.tau_release)))
            self.scheduled.append(ScheduledWindow(w, t1, t2, t3, t4, a3, a3 + self.blend_s))

    def _blend(self, t, tau, level, to, tau_target):
        """Blend level -> to so that it completes as the plan reaches tau_target (or at once)."""
        T = self.blend_s
        travel = 0.5 * T * (level + to)
        if tau_target - travel < tau:               # no room: squeeze the blend, start now
            T = max(2.0 * (tau_target - tau) / (level + to), MIN_BLEND_S)
            t1 = t
        else:
            t1 = t + (tau_target - travel - tau) / level
        t2 = t1 + T
        seg = [ScaleSegment(t1, t2, to)] if to != level else []
        tau_end = tau + (t1 - t) * level + 0.5 * T * (level + to)
        return t1, t2, tau_end, to, seg

    def _blend_from(self, t, tau, level, to):
        if to == level:              # an impact-less window keeps the speed: the next blend may start at once
            return t, tau, level, []
        T = self.blend_s
        return t + T, tau + 0.5 * T * (level + to), to, [ScaleSegment(t, t + T, to)]

    def alpha(self, t: float) -> float:
        """The blending weight of the transition-phase controller at time t (`eq:ctrl_interp`)."""
        return self.blend_at(t)[0]

    def active(self, t: float) -> ScheduledWindow | None:
        """The window with the largest alpha at t, if any has alpha > 0."""
        return self.blend_at(t)[1]

    def blend_at(self, t: float) -> tuple[float, ScheduledWindow | None]:
        """(`alpha(t)`, `active(t)`), each window's α computed once (the retimer's tick)."""
        best, best_alpha = None, 0.0
        for sw in self.scheduled:
            a = sw.alpha(t)
            if best is None or a > best_alpha:
                best, best_alpha = sw, a
        return best_alpha, (best if best_alpha > 0.0 else None)

    def after_contact(self, t: float) -> "TransitionSchedule":
        """The schedule with the window active at t ending at t (unchanged if none is, or it
        is already returning)."""
        sw = next((sw for sw in self.scheduled if sw.t1 <= t <= sw.t3), None)
        if sw is None:
            return self
        w = sw.window
        tau_now = float(self.time_map.tau(t))
        ended = replace(w, tau_out=max(tau_now, w.tau_in), tau_release=w.tau_out if w.tau_release is None
                        else w.tau_release)
        return TransitionSchedule([ended if x is w else x for x in self.windows], self.blend_s)

    def time_in_transition_s(self, end_s: float = math.inf) -> float:
        """Time with alpha > 0, up to end_s."""
        return float(sum(max(min(sw.a4, end_s) - sw.t1, 0.0) for sw in self.scheduled))
