"""Detecting contact-mode transitions from the sensed wrench (no Drake import).

Algorithm 1 of the paper, line 2 ("mode transition detected") to line 9, for one
stream of samples at the control rate. Three triggers open a detection:

(a) a sudden change of the sensed force: | ‖F‖ − its recent average | > `jump_threshold_N`;
(b) the forward model's prediction error over `error_threshold_N`;
(c) drift from the frozen mode: the friction feature μ̂ = ‖F_t‖/R (eq:mu_f_R, smoothed)
    leaves the current mode's value, frozen at its decision, by more than
    `drift_threshold`. Sliding from high to low friction makes no spike and the
    online forward model follows the new surface (its input holds the last force),
    so (a) and (b) stay quiet there; (c) is what catches B→A.

While detecting (`in_detection`: the controller holds Kmax) the detector
collects (travel, μ̂) samples. An 8 cm tool crosses a boundary over 8 cm of
travel, μ̂ moving linearly from the old surface's value to the new one's, so a
batch is classified only once it has settled (its range over the last
`settle_travel_m` of travel — the trend of μ̂ against travel — below `settle_range`), or — optionally, for modes
already known — earlier: once `early_travel_m` (> 0) has been travelled, the
line fitted to μ̂ against travel, extrapolated over one tool length from the
old value, predicts the settled value, and if the library recognises that value
as a known mode the decision is taken then. On the arm the blend is steeper at
the start of a crossing than at its end (S1→S2: about 0.043 per cm, then 0.028), so
a line fitted on the first 2 cm overshot and called S2 "S3"; after 4.5 cm (the
default) every recognition on `sliding_surfaces` named the right surface. A decision is an existing mode, a new mode, or no transition (the
current mode: the trigger was an anomaly, the mode and its model are kept).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drake_avic.core.estimators.modes import FREE_SPACE_FEATURE, ModeDecision, ModeLibrary, friction_feature

_NO_PREDICTION = 1e5       # a prediction error this large means the model had no prediction yet


@dataclass
class Decision:
    """One classification, as reported in summary.json `modes`."""

    t: float
    position: list[float]
    mode: int
    new: bool
    transition: bool
    confidence: float
    runner_up_confidence: float
    trigger: str
    early: bool
    trigger_t: float = 0.0             # when the detection opened (in_detection raised)
    trigger_position: list[float] = field(default_factory=list)


@dataclass
class DetectorParams:
    jump_threshold_N: float = 1.5
    error_threshold_N: float = 1.5
    drift_threshold: float = 0.015
    smoothing_s: float = 0.02          # time constant of the smoothed feature and force average
    batch_size: int = 60               # samples at least in a batch
    settle_range: float = 0.005        # change of the feature's trend over a settled batch ...
    settle_travel_m: float = 0.02      # ... over at least this much travel (when moving)
    holdoff_s: float = 0.1             # no prediction-error trigger this long after a decision
    tool_length_m: float = 0.08
    early_travel_m: float = 0.045      # > 0: try early recognition after this much travel (0: off)
    max_travel_m: float = 0.2          # decide with what there is after this much travel
    min_normal_force_N: float = 1.0


class TransitionDetector:
    """Feeds a ModeLibrary with settled batches; see the module docstring."""

    def __init__(self, library: ModeLibrary, params: DetectorParams | None = None, dt: float = 1e-3) -> None:
        self.library = library
        self.params = params or DetectorParams()
        self.dt = dt
        self.decisions: list[Decision] = []
        self.reset()

    def reset(self, mode: int | None = None) -> None:
        """A new trial: no current mode until the first decision (the library is kept)."""
        self.mode = mode
        self.mode_feature: float | None = None
        self.confidence = 0.0
        self.runner_up = 0.0
        self.in_detection = True           # nothing is known at the start: classify first
        self._trigger = "start"
        self._trigger_at: tuple[float, list[float]] = (0.0, [])
        self._last_decision_t = -math.inf
        self._force_avg: float | None = None
        self._feature_avg: float | None = None
        self._travel = 0.0
        self._quiet_until = 0.0            # after an early decision: the crossing is still under way
        self._samples: list[tuple[float, float]] = []
        self.decisions = []

    # ------------------------------------------------------------------------------------------
    def feature(self, force: np.ndarray, normal: np.ndarray) -> float:
        """μ̂ of one sample, R the force along the contact normal (the environment pushes the tool)."""
        R = float(force @ normal)
        tangential = force - R * normal
        return float(friction_feature(math.sqrt(tangential @ tangential), R, self.params.min_normal_force_N))

    def step(self, t: float, position: np.ndarray, velocity: np.ndarray, force: np.ndarray,
             normal: np.ndarray, prediction_error: float) -> Decision | None:
        p = self.params
        mu = self.feature(force, normal)
        f = math.sqrt(force @ force)
        a = min(1.0, self.dt / p.smoothing_s)
        jump = self._force_avg is not None and abs(f - self._force_avg) > p.jump_threshold_N
        self._force_avg = f if self._force_avg is None else self._force_avg + a * (f - self._force_avg)
        free = mu == FREE_SPACE_FEATURE
        if free or self._feature_avg is None or self._feature_avg == FREE_SPACE_FEATURE:
            self._feature_avg = mu
        else:
            self._feature_avg += a * (mu - self._feature_avg)
        self._travel += math.sqrt(velocity @ velocity) * self.dt

        if not self.in_detection:
            trigger = ""
            if jump:
                trigger = "force jump"
            elif (p.error_threshold_N < prediction_error < _NO_PREDICTION
                  and t - self._last_decision_t > p.holdoff_s):
                trigger = "prediction error"
            elif self.mode_feature is not None and self._travel >= self._quiet_until and self._drifted():
                trigger = "drift"
            if not trigger:
                return None
            self.in_detection, self._trigger = True, trigger
            self._trigger_at = (t, [float(x) for x in position])
            self._samples, self._travel, self._quiet_until = [], 0.0, 0.0
        self._samples.append((self._travel, mu))
        return self._maybe_decide(t, position)

    def _drifted(self) -> bool:
        now, ref = self._feature_avg, self.mode_feature
        if (now == FREE_SPACE_FEATURE) != (ref == FREE_SPACE_FEATURE):
            return True
        return abs(now - ref) > self.params.drift_threshold

    def _maybe_decide(self, t: float, position: np.ndarray) -> Decision | None:
        p = self.params
        if len(self._samples) < p.batch_size:
            return None
        travel_now = self._samples[-1][0]
        n = p.batch_size                   # the batch spans settle_travel_m when the tool moves
        while n < len(self._samples) and travel_now - self._samples[-n][0] < p.settle_travel_m:
            n += 1
        window = self._samples[-n:]
        moving = travel_now - window[0][0] > 0.5 * p.settle_travel_m
        if moving and travel_now - window[0][0] < p.settle_travel_m:
            return None                    # not yet a full window of travel
        recent = np.array([m for _, m in window])
        if moving and not np.any(recent == FREE_SPACE_FEATURE):
            # settled: the trend over the window changes the feature by less than settle_range
            s = np.array([x for x, _ in window])
            settled = abs(np.polyfit(s, recent, 1)[0]) * (s[-1] - s[0]) < p.settle_range
        else:
            settled = np.ptp(recent) < p.settle_range
        if settled or self._travel > p.max_travel_m:
            return self._decide(t, position, recent, early=False)
        early = self._early_batch()
        if early is not None:
            shares = self.library.peek(early)
            best = max(shares, key=shares.get) if shares else None
            if best is not None and best != self.mode and shares[best] >= self.library.confidence_threshold:
                return self._decide(t, position, early, early=True)
        return None

    def _early_batch(self) -> np.ndarray | None:
        """The settled feature predicted from a crossing still under way, as a batch."""
        p = self.params
        if (p.early_travel_m <= 0 or self.mode_feature is None or self.mode_feature == FREE_SPACE_FEATURE
                or self._travel < p.early_travel_m):
            return None
        s, mu = np.array(self._samples).T
        if np.any(mu == FREE_SPACE_FEATURE):
            return None
        slope, intercept = np.polyfit(s, mu, 1)
        residual = mu - (slope * s + intercept)
        # The crossing began where the line leaves the old value and ends one tool length later.
        return self.mode_feature + slope * p.tool_length_m + residual[-p.batch_size:]

    def _decide(self, t: float, position: np.ndarray, batch: np.ndarray, early: bool) -> Decision | None:
        current = self.mode if self.mode is not None else -1
        d: ModeDecision = self.library.decide(batch, current)
        if d.ambiguous and not early and self._travel <= self.params.max_travel_m:
            return None                    # a mix of known modes: collect more
        decision = Decision(t=t, position=[float(x) for x in position], mode=d.mode, new=d.new,
                            transition=d.transition, confidence=d.confidence,
                            runner_up_confidence=d.runner_up_confidence, trigger=self._trigger, early=early,
                            trigger_t=self._trigger_at[0], trigger_position=self._trigger_at[1])
        self.decisions.append(decision)
        self._last_decision_t = t
        self.mode, self.confidence, self.runner_up = d.mode, d.confidence, d.runner_up_confidence
        self.mode_feature = float(self.library.modes[d.mode].mean)      # frozen for trigger (c)
        if early:      # the rest of the crossing is known: no drift trigger until it is over
            self._quiet_until = self._travel + self.params.tool_length_m
        self.in_detection = False
        self._samples = []
        return decision
