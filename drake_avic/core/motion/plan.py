"""The task plan P: segments of the tool frame as functions of time.

Pure numpy. Each segment moves the tool-frame origin along a straight line
(or a horizontal circular arc) with a cruise speed reached and left through the C-infinity blend of
`eq:vel_prof` (so velocity and acceleration are continuous at every
waypoint); force targets and force-controlled axes change through the same
blend at the start of the segment that sets them (see `TaskPlan.sample`). The tool's orientation is
held facing down throughout.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from drake_avic.core.layout import Layout
from drake_avic.core.motion.profiles import smooth_step_integral_scalar, smooth_step_scalar

#: Roll-pitch-yaw of the tool frame facing down: its z axis along world -z and
#: its x axis along world -x, the orientation the flange has in the arm's
#: nominal posture (so the last joint starts near the middle of its range).
FACING_DOWN_RPY = np.array([np.pi, 0.0, np.pi])

#: A plan sample as one vector, the parts end to end (the plan sources' `signals`, the
#: controller's `plan_sample` input).
PLAN_SAMPLE = Layout(desired_pose=6, desired_velocity=6, desired_acceleration=6, force_target=3, force_axes=3)


def write_sample_values(out: np.ndarray, position, velocity, acceleration, force, force_axes) -> None:
    """A plan sample's fields (`TaskPlan.sample_values`) into the PLAN_SAMPLE-shaped head of out
    (orientation facing down, no angular motion)."""
    out[:3], out[3:6] = position, FACING_DOWN_RPY
    out[6:9], out[9:12] = velocity, 0.0
    out[12:15], out[15:18] = acceleration, 0.0
    out[18:21], out[21:24] = force, force_axes

# What a scenario's plan may ask of the arm (checked by `config.validation`):
#: the shortest segment: 0.1 s is 100 control ticks at 1 kHz, and its blends last 30 ms;
MIN_SEGMENT_DURATION_S = 0.1
#: the tool's highest speed and acceleration: the iiwa14's joints (1.3–2.4 rad/s, 0.8 m of reach)
#: move the tool at about 1 m/s; a contact task's 1 g is far above anything it needs;
MAX_TOOL_SPEED_M_S = 1.0
MAX_TOOL_ACCELERATION_M_S2 = 10.0
#: the largest force target, N (‖force‖; also the impact force target): about the iiwa14's
#: rated payload of 14 kg as a force;
MAX_FORCE_TARGET_N = 150.0
#: a force-controlled axis ignores the plan's motion along it: a segment may travel at most this
#: far (m) along an axis it force-controls.
MAX_FORCE_AXIS_TRAVEL_M = 1e-3


@dataclass(frozen=True)
class PlanSample:
    """The plan at one instant: tool-frame origin and the force target (world frame)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    force: np.ndarray        # N, the force the tool should apply to the environment
    force_axes: np.ndarray   # per world axis, 0 = motion-controlled, 1 = force-controlled


def ramp_time(duration_s: float) -> float:
    """Time to reach or leave a segment's cruise speed."""
    return min(0.3 * duration_s, 1.0)


class Line:
    """p(s) = p0 + s (p1 − p0), s in [0, 1]."""

    def __init__(self, p0: np.ndarray, p1: np.ndarray) -> None:
        self.p0, self.delta = p0, p1 - p0

    def at(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """p, dp/ds, d²p/ds²."""
        return self.p0 + s * self.delta, self.delta, np.zeros(3)


class Arc:
    """A horizontal arc around `center` from p0, `turns` turns (counter-clockwise if > 0)."""

    def __init__(self, p0: np.ndarray, center: np.ndarray, turns: float) -> None:
        r = p0[:2] - center[:2]
        self.center, self.radius = np.array([center[0], center[1], p0[2]]), float(np.hypot(*r))
        self.theta0, self.sweep = float(np.arctan2(r[1], r[0])), 2.0 * np.pi * turns

    def at(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        th = self.theta0 + s * self.sweep
        c, sn = np.cos(th), np.sin(th)
        R, W = self.radius, self.sweep
        return (self.center + R * np.array([c, sn, 0.0]), R * W * np.array([-sn, c, 0.0]),
                -R * W * W * np.array([c, sn, 0.0]))


class TaskPlan:
    """Time -> desired tool position, velocity, acceleration, force target."""

    def __init__(self, start: np.ndarray, waypoints: list[np.ndarray], durations: list[float],
                 forces: list[np.ndarray], circle_centers: list | None = None,
                 circle_turns: list[float] | None = None) -> None:
        self.start = np.asarray(start, dtype=float)
        self.ends = [np.asarray(p, dtype=float) for p in waypoints]
        self.durations = np.asarray(durations, dtype=float)
        centers = circle_centers or [None] * len(self.ends)
        turns = circle_turns or [1.0] * len(self.ends)
        starts = [self.start] + self.ends[:-1]
        self.paths = [Line(p0, p1) if c is None else Arc(p0, np.asarray(c, dtype=float), n)
                      for p0, p1, c, n in zip(starts, self.ends, centers, turns)]
        self.forces = [np.asarray(f, dtype=float) for f in forces]
        self.start_times = np.concatenate([[0.0], np.cumsum(self.durations)[:-1]])
        self.duration_s = float(np.sum(self.durations))
        self._starts = [float(x) for x in self.start_times]       # for bisect, once per tick
        # Per segment, the force targets and axes it blends from and to (see `sample`).
        self._force_blends = [self._force_blend(i) for i in range(len(self.durations))]
        # ... and once its blend is complete (blend = 1: the same sums, done once).
        self._force_ends = [(f0 + 1.0 * df, a0 + 1.0 * da) for f0, df, a0, da in self._force_blends]
        # Per segment, (D, ramp r, cruise rate, D - r) as floats (numpy scalars cost µs per tick).
        self._timing = [(D, r, 1.0 / (D - r), D - r) for D, r in
                        ((float(D), float(ramp_time(D))) for D in self.durations)]

    def _force_blend(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(force at blend 0, its change to blend 1, axes at blend 0, their change) of segment i.
        An axis entering force control takes its target at once (its weight ramps in); one
        leaving keeps the old target while its weight ramps out."""
        f_prev = self.forces[i - 1] if i > 0 else np.zeros(3)
        f_now = self.forces[i]
        axes_prev, axes_now = (f_prev != 0).astype(float), (f_now != 0).astype(float)
        ramped = (axes_prev != 0) & (axes_now != 0)
        force0 = np.where(axes_prev == 0, f_now, f_prev)
        return force0, np.where(ramped, f_now - f_prev, 0.0), axes_prev, axes_now - axes_prev

    @classmethod
    def from_scenario(cls, plan) -> "TaskPlan":
        """From a `scenario.Plan`."""
        segs = plan.segments
        return cls(plan.start, [s.to for s in segs], [s.duration for s in segs], [s.force for s in segs],
                   [s.circle_center for s in segs], [s.circle_turns for s in segs])

    def segment_peaks(self, i: int, samples: int = 400) -> tuple[float, float]:
        """Segment i's highest tool speed (m/s) and acceleration (m/s²), sampled over its duration."""
        t0, D = self.start_times[i], self.durations[i]
        points = [self.sample(t) for t in t0 + np.linspace(0.0, D, samples) * (1.0 - 1e-12)]
        return (max(float(np.linalg.norm(p.velocity)) for p in points),
                max(float(np.linalg.norm(p.acceleration)) for p in points))

    def segment_travel(self, i: int, samples: int = 101) -> np.ndarray:
        """How far (m) segment i's path spans along each world axis (max − min)."""
        points = np.array([self.paths[i].at(s)[0] for s in np.linspace(0.0, 1.0, samples)])
        return points.max(axis=0) - points.min(axis=0)

    def segment_index(self, t: float) -> int:
        """The segment active at time t (the last one after the plan ends)."""
        return min(max(bisect.bisect_right(self._starts, t) - 1, 0), len(self._starts) - 1)

    def sample(self, t: float) -> PlanSample:
        return PlanSample(*self.sample_values(t))

    def motion_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) at time t."""
        values = self.sample_values(t)
        return values[0], values[1]

    def force_axes_at(self, t: float) -> np.ndarray:
        """The force-controlled axes at time t (3, 1 where controlled)."""
        return self.sample_values(t)[4]

    def sample_values(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """`sample` as a tuple (position, velocity, acceleration, force, force_axes): the
        retimer's tick, without the dataclass."""
        i = self.segment_index(t)
        D, r, cruise, cruise_end = self._timing[i]       # cruise: path parameter rate; each ramp covers r/2 of it
        tl = min(max(t - self._starts[i], 0.0), D)
        if tl < r:
            sigma, dsigma = smooth_step_scalar(tl / r)
            s = cruise * r * smooth_step_integral_scalar(tl / r)
            sd, sdd = cruise * sigma, cruise * dsigma / r
        elif tl <= cruise_end:
            s, sd, sdd = cruise * (0.5 * r + tl - r), cruise, 0.0
        else:
            sigma, dsigma = smooth_step_scalar((D - tl) / r)
            s = 1.0 - cruise * r * smooth_step_integral_scalar((D - tl) / r)
            sd, sdd = cruise * sigma, -cruise * dsigma / r
        p, dp, d2p = self.paths[i].at(s)
        if tl < r:          # the force blend's sigma(tl / r) is the ramp's
            force0, force_change, axes0, axes_change = self._force_blends[i]
            force, axes = force0 + sigma * force_change, axes0 + sigma * axes_change
        else:               # tl / r >= 1: the blend is complete
            force, axes = self._force_ends[i]
            force, axes = force.copy(), axes.copy()
        return p, sd * dp, sdd * dp + sd * sd * d2p, force, axes
