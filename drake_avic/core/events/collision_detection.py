"""Collision detection from the wrench sensor and the tool's motion (no Drake import).

Paper, Section "Predicting contact changes" (`sec:probform-kf-pred`): a
collision is marked by a spike of the contact force against the motion and by
the loss of velocity along the motion ("it will always remove at least one
degree of freedom"). An impact-less transition (a friction change) raises the
resistance too but the tool keeps moving, so both conditions are required.

`CollisionDetector.step` is fed one control tick at a time with the tool
position p, velocity v and the measured external force F on the tool (world
frame). While idle it keeps a reference window of `reference_window_s`
ending `reference_gap_s` ago: the direction of motion d (the mean velocity
there, which must be at least `min_speed_m_s`), the pre-impact speed v0 along
d and the pre-impact load F0 (friction, the pressing force: the mean force).

* Onset: the force against the motion −(F − F0)·d exceeds `onset_force_N`;
  the reference is frozen and the tool position there is the contact
  position (the sensor model of the contact beliefs).
* Confirmation, within `confirm_window_s` of the onset (150 ms: multi_collision's block, met
  where the tool overlaps its face by 5 of 8 cm, lost 70 % of its speed 110-114 ms after the
  onset at 7 and at 15 mm/s): the force against
  the motion exceeds `force_threshold_N` and the speed along d has fallen
  below `(1 − velocity_loss)·v0`, or the force against the motion exceeds
  `push_through_force_N` whatever the speed: a fast tool that meets an
  obstacle can push into it or ride over it without slowing down (the
  one_wall wall moved 3 cm closer: 49 N at an unchanged 0.12 m/s), and no
  friction change resists that much. Either way the load must grow (|F| > |F0|):
  a tool backing slowly out of a press meets the released force as resistance too
  (multi_collision's leaving the block at 3 mm/s, 103 ms after the onset). If the
  force drops back below half the onset level first, or the window passes, it was
  no collision: an impact builds
  its force within tens of ms, whereas the tool sticking as it starts to
  slide (the controller's spring stretching against static friction) takes
  far longer.
* Measurement: over `impact_window_s` from the onset, the contact normal n is
  the direction of the largest force change F − F0 and the impact force is
  its peak along n, max (F − F0)·n, with the pre-impact load taken out.

After an event the detector is quiet for `refractory_s`.

A slow rise (a contact met at a learned, slow approach speed: 5 N over 100 ms) is trailed by
the sliding reference window, and under noise it never exceeds the onset level against it. So
once the force against the motion exceeds half the onset level, the reference is frozen
(`suspect_since`): onsets are judged against it, and a candidate that falls back returns to
it, until the force falls half the onset level below it or `suspect_window_s` passes; then the
reference slides again.

Under sensor noise the detector is fed the low-passed force and its noise
floor σ (`force_conditioning`): the onset level is at least `ONSET_N_SIGMA` σ
and the confirmation force at least `CONFIRM_N_SIGMA` σ. A candidate whose
force falls back (noise, a touch) leaves the reference
window as it was, so that a false onset does not blind the detector for a
window's length; one that times out starts a new window (the load changed).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from drake_avic.core.layout import Layout
from drake_avic.core.motion.contact_hold import HOLD_ROW
from drake_avic.core.vec3 import dot3

__all__ = ["CollisionEvent", "CollisionParams", "CollisionDetector", "MAX_EVENTS"]


@dataclass(frozen=True)
class CollisionParams:
    """Thresholds of `CollisionDetector` (SI units)."""

    force_threshold_N: float = 3.0
    onset_force_N: float = 0.5
    velocity_loss: float = 0.7
    min_speed_m_s: float = 0.003
    reference_window_s: float = 0.02
    reference_gap_s: float = 0.005
    confirm_window_s: float = 0.15
    suspect_window_s: float = 0.1
    impact_window_s: float = 0.08
    refractory_s: float = 0.5
    push_through_force_N: float = 15.0     # (at least the confirmation force)

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"collision detection: {name} must be finite and > 0, got {value}")
        if self.velocity_loss >= 1:
            raise ValueError(f"collision detection: velocity_loss must be < 1, got {self.velocity_loss}")
        if self.onset_force_N >= self.force_threshold_N:
            raise ValueError("collision detection: onset_force_N must be below force_threshold_N")


@dataclass
class CollisionEvent:
    """One detected collision (world frame)."""

    t: float                      # onset time, s
    position: np.ndarray          # tool position at the onset, m
    normal: np.ndarray            # unit contact normal (the force on the tool grows along it)
    direction: np.ndarray         # unit direction of motion before the impact
    approach_speed_m_s: float     # measured speed along the motion before the impact
    pre_impact_force: np.ndarray  # F0, N
    impact_force_N: float         # peak of (F − F0)·n within the impact window
    detected_t: float             # when the collision was confirmed, s

    def to_dict(self) -> dict:
        return {"t": self.t, "position": self.position.tolist(), "normal": self.normal.tolist(),
                "direction": self.direction.tolist(), "approach_speed_m_s": self.approach_speed_m_s,
                "pre_impact_force": self.pre_impact_force.tolist(),
                "impact_force_N": self.impact_force_N, "detected_t": self.detected_t}


#: Under noise of std σ (the filtered force's), the onset and confirmation levels are at least these
#: multiples of σ: false onsets then come seconds apart, and 2 N of noise on the raw samples
#: (σ ≈ 0.63 N) still confirms at 3.8 N, half the 8 N impacts the approach learner aims for.
ONSET_N_SIGMA = 4.0
CONFIRM_N_SIGMA = 6.0
#: Collisions one trial can hold (the events are fixed-size memory); more is an error.
MAX_EVENTS = 16
_EVENT = Layout(t=1, position=3, normal=3, direction=3, approach_speed_m_s=1, pre_impact_force=3,
                impact_force_N=1, detected_t=1, detected_change=3)
IDLE, CONFIRMING, MEASURING = 0, 1, 2
#: An event's parts and the memory's that make a `contact_hold.HOLD_ROW` (t, direction, force_change).
_EVENT_HOLD_PARTS = ("detected_t", "direction", "detected_change")
_MEMORY_HOLD_PARTS = ("detected_t", "d", "detected_change")


class CollisionDetector:
    """Streaming collision detection and impact measurement (module docstring).

    Its memory is one fixed-size float vector (`layout`): the reference window
    (`history_v`, `history_F`, `n_history` of them filled, oldest first), the
    candidate (`phase` IDLE / CONFIRMING / MEASURING, `onset_t`, `onset_p`, `d`,
    `speed0`, `F0`, `detected_t` and the force change there `detected_change`, the first
    `forces` since the onset and `n_forces` counted; `d`, `speed0`, `F0` are also the frozen reference, from
    `suspect_since`, NaN when none), `quiet_until`, and the measured `events` (`max_events`
    rows of `event_layout`, `n_events` filled). `update(memory, t, p, v, F)` is a
    pure function returning the next memory; `events_of(memory)` decodes the
    events. The streaming face (`step`, `events`, `state`) keeps `memory_`.
    """

    event_layout = _EVENT

    def __init__(self, params: CollisionParams | None = None, dt: float = 1e-3,
                 max_events: int = MAX_EVENTS) -> None:
        self.params = params or CollisionParams()
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        p = self.params
        self._w = max(1, round(p.reference_window_s / dt))
        self._gap = max(1, round(p.reference_gap_s / dt))
        self._confirm_n = max(1, round(p.confirm_window_s / dt))
        self._impact_n = max(1, round(p.impact_window_s / dt))
        self.max_events = int(max_events)
        n = self._w + self._gap
        self.layout = Layout(history_v=(n, 3), history_F=(n, 3), n_history=1, phase=1, onset_t=1,
                             onset_p=3, d=3, speed0=1, F0=3, detected_t=1, forces=(self._impact_n, 3),
                             n_forces=1, quiet_until=1, events=(self.max_events, _EVENT.size), n_events=1,
                             suspect_since=1, detected_change=3)
        S = self.layout.slices              # read per tick: the scalars' indices, the two adjacent windows
        self._at = {name: S[name].start for name in ("n_history", "phase", "onset_t", "speed0", "detected_t",
                                                     "n_forces", "quiet_until", "suspect_since")}
        self._forces_slice, self._detected_change = S["forces"], S["detected_change"]
        self._parts = np.array([S[name].start for name in _WATCHED], dtype=np.int64)
        assert S["history_v"].start == 0 and S["history_F"].start == 3 * n     # where _watch reads them
        self.reset()

    def initial_memory(self) -> np.ndarray:
        """The memory of a new trial: no history, idle, no events, no frozen reference."""
        x = self.layout.zeros()
        self.layout.set(x, "quiet_until", -math.inf)
        self.layout.set(x, "suspect_since", math.nan)
        return x

    def reset(self) -> None:
        """Forget the history and the events (a new trial)."""
        self.memory_ = self.initial_memory()

    def phase(self, memory: np.ndarray) -> int:
        """IDLE (0), CONFIRMING (1: onset seen) or MEASURING (2: confirmed, measuring the impact)."""
        return int(memory[self.layout.slices["phase"]][0])

    def n_events(self, memory: np.ndarray) -> int:
        return int(memory[self.layout.slices["n_events"]][0])

    def holds_of(self, memory: np.ndarray) -> np.ndarray:
        """The confirmed collisions as `contact_hold.HOLD_ROW` rows (confirmation time, direction
        of motion, force change F − F0 at the confirmation; `max_events` of them, NaN after the
        last): the measured events, then the one being measured."""
        L, out = self.layout, np.full((self.max_events, HOLD_ROW.size), np.nan)
        k = self.n_events(memory)
        for i, row in enumerate(L.view(np.asarray(memory, float), "events")[:k]):
            out[i] = np.concatenate([_EVENT.view(row, name) for name in _EVENT_HOLD_PARTS])
        if self.phase(memory) == MEASURING and k < self.max_events:
            out[k] = np.concatenate([L.view(memory, name) for name in _MEMORY_HOLD_PARTS])
        return out

    def events_of(self, memory: np.ndarray) -> list[CollisionEvent]:
        """The events measured so far in the trial whose memory this is."""
        rows = self.layout.view(np.asarray(memory, float), "events")[: self.n_events(memory)]
        out = []
        for row in rows:
            g = {name: _EVENT.view(row, name) for name in _EVENT.names}
            out.append(CollisionEvent(
                t=float(g["t"][0]), position=g["position"].copy(), normal=g["normal"].copy(),
                direction=g["direction"].copy(), approach_speed_m_s=float(g["approach_speed_m_s"][0]),
                pre_impact_force=g["pre_impact_force"].copy(), impact_force_N=float(g["impact_force_N"][0]),
                detected_t=float(g["detected_t"][0])))
        return out

    @property
    def state(self) -> int:
        """The phase of `memory_`."""
        return self.phase(self.memory_)

    @property
    def events(self) -> list[CollisionEvent]:
        """The events of `memory_`."""
        return self.events_of(self.memory_)

    def step(self, t: float, p: np.ndarray, v: np.ndarray, F: np.ndarray) -> CollisionEvent | None:
        """Feed one tick to `memory_`; returns the event whose measurement completed at this tick, if any."""
        before = self.n_events(self.memory_)
        self.memory_ = self.update(self.memory_, t, p, v, F)
        return self.events[-1] if self.n_events(self.memory_) > before else None

    def update(self, memory: np.ndarray, t: float, p: np.ndarray, v: np.ndarray, F: np.ndarray,
               noise_std: float = 0.0) -> np.ndarray:
        """The memory after one tick at time t (tool position p, velocity v, external force F, its
        noise floor `noise_std`)."""
        x = np.array(memory, dtype=float)
        self.update_in_place(x, t, p, v, F, noise_std)
        return x

    def levels(self, noise_std: float = 0.0) -> tuple[float, float]:
        """(onset, confirmation) force levels under noise of std `noise_std` (module docstring)."""
        prm = self.params
        return (max(prm.onset_force_N, ONSET_N_SIGMA * noise_std),
                max(prm.force_threshold_N, CONFIRM_N_SIGMA * noise_std))

    def update_in_place(self, x: np.ndarray, t: float, p: np.ndarray, v: np.ndarray, F: np.ndarray,
                        noise_std: float = 0.0) -> None:
        """`update` over `x` itself (a Drake system's next discrete state)."""
        p, v, F = np.asarray(p, dtype=float)[:3], np.asarray(v, dtype=float)[:3], np.asarray(F, dtype=float)[:3]
        i, prm = self._at, self.params
        onset, threshold = self.levels(noise_std)
        phase = x[i["phase"]]
        if phase != IDLE:
            n = int(x[i["n_forces"]])
            if n < self._impact_n:
                self._forces(x)[n] = F
            x[i["n_forces"]] = n + 1
            if phase == CONFIRMING:
                self._confirm(x, t, v, F, onset, threshold)
            else:
                self._measure(x, t)
            return
        _watch(x, self._parts, self._w + self._gap, self._w, t, p, v, F, prm.min_speed_m_s, onset,
               prm.suspect_window_s)

    def _forces(self, x: np.ndarray) -> np.ndarray:
        """The view of the forces since the onset."""
        return x[self._forces_slice].reshape(self._impact_n, 3)

    def _confirm(self, x: np.ndarray, t: float, v: np.ndarray, F: np.ndarray, onset: float,
                 threshold: float) -> None:
        S, i, prm = self.layout.slices, self._at, self.params
        d, F_, F0 = x[S["d"]].tolist(), F.tolist(), x[S["F0"]].tolist()
        against = _against(F_, F0, d)
        if (against > threshold and dot3(F_, F_) > dot3(F0, F0)
                and (dot3(v.tolist(), d) < (1 - prm.velocity_loss) * x[i["speed0"]]
                     or against > max(prm.push_through_force_N, threshold))):
            x[i["phase"]], x[i["detected_t"]] = MEASURING, t
            x[self._detected_change] = [F_[c] - F0[c] for c in range(3)]
        elif against < 0.5 * onset:
            x[i["phase"]] = IDLE            # no collision (noise, a touch): the reference before it holds
        elif x[i["n_forces"]] > self._confirm_n:
            self._back_to_watching(x)       # no collision, and the load changed: a new reference

    def _measure(self, x: np.ndarray, t: float) -> None:
        if x[self._at["n_forces"]] < self._impact_n:
            return
        L = self.layout
        k = self.n_events(x)
        if k >= self.max_events:
            raise RuntimeError(f"collision detection: more than {self.max_events} collisions in one trial "
                               f"(at t = {t:.3f} s); raise max_events")
        F0 = L.view(x, "F0").copy()
        change = L.view(x, "forces") - F0
        biggest = change[np.argmax(np.linalg.norm(change, axis=1))]
        normal = biggest / max(np.linalg.norm(biggest), 1e-12)
        row = L.view(x, "events")[k]
        for name, value in (("t", L.view(x, "onset_t")), ("position", L.view(x, "onset_p")), ("normal", normal),
                            ("direction", L.view(x, "d")), ("approach_speed_m_s", L.view(x, "speed0")),
                            ("pre_impact_force", F0), ("impact_force_N", float(np.max(change @ normal))),
                            ("detected_t", L.view(x, "detected_t")), ("detected_change", L.view(x, "detected_change"))):
            _EVENT.set(row, name, value)
        L.set(x, "n_events", k + 1)
        L.set(x, "quiet_until", t + self.params.refractory_s)
        self._back_to_watching(x)

    def _back_to_watching(self, x: np.ndarray) -> None:
        """Idle with an empty reference window (the candidate's parts are left as they were: unread)."""
        x[self._at["phase"]] = IDLE
        x[self._at["n_history"]] = 0
        x[self._at["suspect_since"]] = math.nan


_WATCHED = ("n_history", "quiet_until", "phase", "onset_t", "onset_p", "d", "speed0", "F0", "detected_t",
            "forces", "n_forces", "suspect_since")
"""The memory parts `_watch` reads and writes, by the first index of each (the windows start at 0)."""


@njit(cache=True)
def _watch(x: np.ndarray, at: np.ndarray, full: int, w: int, t: float, p: np.ndarray, v: np.ndarray,
           F: np.ndarray, min_speed: float, onset_force: float, suspect_s: float) -> None:
    """An IDLE tick on memory x: (v, F) enters the reference windows (`full` rows each, oldest
    first, the velocity's at 0 and the force's after it); with `w` rows of reference, an onset
    freezes the candidate and turns CONFIRMING. Above half the onset level the reference (d,
    speed0, F0) is frozen instead, for up to `suspect_s` (module docstring). `at` holds the first
    index of each `_WATCHED` part. The window means sum as np.mean(window, axis=0) does (from the
    oldest row), the dots from 0.0 in order (`core.vec3`): compiled, the closed loop's logs
    stayed bit for bit those of the numpy version it replaced."""
    n_history, quiet_until, d_at, speed0_at, F0_at, suspect_since = at[0], at[1], at[5], at[6], at[7], at[11]
    n = int(x[n_history])
    if n < full:
        x[n_history] = n + 1
    else:                                       # drop the oldest row of both windows
        for k in range(3 * (full - 1)):
            x[k] = x[k + 3]
            x[3 * full + k] = x[3 * full + k + 3]
        n = full - 1
    for c in range(3):
        x[3 * n + c] = v[c]
        x[3 * (full + n) + c] = F[c]
    if t < x[quiet_until] or n + 1 < full:
        return
    if not math.isnan(x[suspect_since]):        # the frozen reference
        against = 0.0
        for c in range(3):
            against += -(F[c] - x[F0_at + c]) * x[d_at + c]
        if against > onset_force:
            _open_candidate(x, at, t, p, F)
            return
        if against > -0.5 * onset_force and t - x[suspect_since] < suspect_s:
            return
        x[suspect_since] = math.nan
    v_ref, F0 = np.empty(3), np.empty(3)
    for c in range(3):
        sv, sF = x[c], x[3 * full + c]
        for k in range(1, w):
            sv += x[3 * k + c]
            sF += x[3 * (full + k) + c]
        v_ref[c], F0[c] = sv / w, sF / w
    speed0 = math.sqrt(0.0 + v_ref[0] * v_ref[0] + v_ref[1] * v_ref[1] + v_ref[2] * v_ref[2])
    if speed0 < min_speed:
        return
    d = v_ref / speed0
    against = 0.0 + -(F[0] - F0[0]) * d[0] + -(F[1] - F0[1]) * d[1] + -(F[2] - F0[2]) * d[2]
    if against > 0.5 * onset_force:
        x[speed0_at] = speed0
        for c in range(3):
            x[d_at + c], x[F0_at + c] = d[c], F0[c]
        if against > onset_force:
            _open_candidate(x, at, t, p, F)
        else:
            x[suspect_since] = t


@njit(cache=True)
def _open_candidate(x: np.ndarray, at: np.ndarray, t: float, p: np.ndarray, F: np.ndarray) -> None:
    """An onset at t: CONFIRMING, the tool position p and the first force F recorded (the
    reference d, speed0, F0 already in place)."""
    phase, onset_t, onset_p, detected_t, forces, n_forces = at[2], at[3], at[4], at[8], at[9], at[10]
    x[phase], x[onset_t], x[detected_t], x[n_forces] = CONFIRMING, t, math.nan, 1.0
    for c in range(3):
        x[onset_p + c], x[forces + c] = p[c], F[c]


def _against(F: list[float], F0: list[float], d: list[float]) -> float:
    """−(F − F0)·d: the force change against the motion d (`dot3`: summed from 0.0 in order)."""
    return dot3([-(F[0] - F0[0]), -(F[1] - F0[1]), -(F[2] - F0[2])], d)
