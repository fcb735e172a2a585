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
* Confirmation, within `confirm_window_s` of the onset: the force against
  the motion exceeds `force_threshold_N` and the speed along d has fallen
  below `(1 − velocity_loss)·v0`. If the force drops back below the onset
  level first, or the window passes, it was no collision: an impact builds
  its force within tens of ms, whereas the tool sticking as it starts to
  slide (the controller's spring stretching against static friction) takes
  far longer.
* Measurement: over `impact_window_s` from the onset, the contact normal n is
  the direction of the largest force change F − F0 and the impact force is
  its peak along n, max (F − F0)·n, with the pre-impact load taken out.

After an event the detector is quiet for `refractory_s`.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["CollisionEvent", "CollisionParams", "CollisionDetector"]


@dataclass(frozen=True)
class CollisionParams:
    """Thresholds of `CollisionDetector` (SI units)."""

    force_threshold_N: float = 3.0
    onset_force_N: float = 0.5
    velocity_loss: float = 0.7
    min_speed_m_s: float = 0.003
    reference_window_s: float = 0.02
    reference_gap_s: float = 0.005
    confirm_window_s: float = 0.1
    impact_window_s: float = 0.08
    refractory_s: float = 0.5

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


class CollisionDetector:
    """Streaming collision detection and impact measurement (module docstring)."""

    def __init__(self, params: CollisionParams | None = None, dt: float = 1e-3) -> None:
        self.params = params or CollisionParams()
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        p = self.params
        self._w = max(1, round(p.reference_window_s / dt))
        self._gap = max(1, round(p.reference_gap_s / dt))
        self._confirm_n = max(1, round(p.confirm_window_s / dt))
        self._impact_n = max(1, round(p.impact_window_s / dt))
        self._history: deque = deque(maxlen=self._w + self._gap)
        self.reset()

    def reset(self) -> None:
        """Forget the history and the events (a new trial)."""
        self._history.clear()
        self._candidate: dict | None = None
        self._quiet_until = -math.inf
        self.events: list[CollisionEvent] = []

    @property
    def state(self) -> int:
        """0 idle, 1 onset seen (confirming), 2 confirmed (measuring the impact)."""
        c = self._candidate
        return 0 if c is None else 2 if c["detected_t"] is not None else 1

    def step(self, t: float, p: np.ndarray, v: np.ndarray, F: np.ndarray) -> CollisionEvent | None:
        """Feed one tick; returns the event whose measurement completed at this tick, if any."""
        p, v, F = (np.asarray(x, dtype=float)[:3] for x in (p, v, F))
        c = self._candidate
        if c is not None:
            c["forces"].append(F)
            return self._confirm(t, v, F) if c["detected_t"] is None else self._measure(t)
        self._history.append((v, F))
        if t < self._quiet_until or len(self._history) < self._history.maxlen:
            return None
        ref = list(self._history)[: self._w]
        v_ref = np.mean([x[0] for x in ref], axis=0)
        speed0 = float(np.linalg.norm(v_ref))
        if speed0 < self.params.min_speed_m_s:
            return None
        d = v_ref / speed0
        F0 = np.mean([x[1] for x in ref], axis=0)
        if -(F - F0) @ d > self.params.onset_force_N:
            self._candidate = {"t": t, "p": p, "d": d, "speed0": speed0, "F0": F0,
                               "detected_t": None, "forces": [F]}
        return None

    def _confirm(self, t: float, v: np.ndarray, F: np.ndarray) -> None:
        c, prm = self._candidate, self.params
        against = -(F - c["F0"]) @ c["d"]
        if against > prm.force_threshold_N and v @ c["d"] < (1 - prm.velocity_loss) * c["speed0"]:
            c["detected_t"] = t
        elif against < prm.onset_force_N or len(c["forces"]) > self._confirm_n:
            self._candidate = None          # no collision: back to watching
            self._history.clear()
        return None

    def _measure(self, t: float) -> CollisionEvent | None:
        c = self._candidate
        if len(c["forces"]) < self._impact_n:
            return None
        change = np.asarray(c["forces"][: self._impact_n]) - c["F0"]
        biggest = change[np.argmax(np.linalg.norm(change, axis=1))]
        normal = biggest / max(np.linalg.norm(biggest), 1e-12)
        event = CollisionEvent(t=c["t"], position=c["p"].copy(), normal=normal, direction=c["d"],
                               approach_speed_m_s=c["speed0"], pre_impact_force=c["F0"],
                               impact_force_N=float(np.max(change @ normal)), detected_t=c["detected_t"])
        self.events.append(event)
        self._candidate = None
        self._quiet_until = t + self.params.refractory_s
        self._history.clear()
        return event
