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
collects (travel, μ̂) samples (the smoothed μ̂ under noise, `step`'s `noise_std`).
An 8 cm tool crosses a boundary over 8 cm of travel, μ̂ moving linearly from the old
surface's value to the new one's, so a batch is classified only once it has settled (its range over the last
`settle_travel_m` of travel — the trend of μ̂ against travel — below `settle_range`), or — optionally, for modes
already known — earlier: once `early_travel_m` (> 0) has been travelled, the
line fitted to μ̂ against travel, extrapolated over one tool length from the
old value, predicts the settled value, and if the library recognises that value
as a known mode the decision is taken then. On the arm the blend is steeper at
the start of a crossing than at its end (S1→S2: about 0.043 per cm, then 0.028), so
a line fitted on the first 2 cm overshot and called S2 "S3"; after 4.5 cm (the
default) every recognition on `sliding_surfaces` named the right surface. A decision is an existing mode, a new mode, or no transition (the
current mode: the trigger was an anomaly, the mode and its model are kept).

State, all fixed-size arrays so that a Drake Context can hold them (see
`TransitionDetector`): the detector's memory (averages, the frozen μ̂, travel,
the state machine, timers and the batch, a ring buffer of the latest
`batch_capacity_s` of samples: 3000 at 1 kHz, the longest detection on
`sliding_surfaces` holding 1083), a trial's decisions (`decision_buffer`,
`max_decisions` rows) and the library's state (`ModeLibrary.state_`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from drake_avic.core.estimators.modes import FREE_SPACE_FEATURE, ModeDecision, ModeLibrary

TRIGGERS = ("start", "force jump", "prediction error", "drift")
"""Trigger names; a decision's `trigger` is stored as its index here."""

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
    trigger_position: list[float] = field(default_factory=list)   # [] for the start decision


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
    batch_capacity_s: float = 3.0      # the batch keeps this long's latest samples (a ring buffer)
    max_decisions: int = 64            # decisions a trial's buffer holds


def _layout(parts: tuple[tuple[str, int], ...]) -> tuple[dict[str, slice], int]:
    slices, start = {}, 0
    for name, size in parts:
        slices[name] = slice(start, start + size)
        start += size
    return slices, start


_SCALARS = ("mode", "mode_feature", "confidence", "runner_up", "in_detection", "trigger", "trigger_t",
            "last_decision_t", "force_avg", "feature_avg", "travel", "quiet_until", "sample_count", "normal_avg")
_DECISION_PARTS = (("t", 1), ("position", 3), ("mode", 1), ("new", 1), ("transition", 1), ("confidence", 1),
                   ("runner_up_confidence", 1), ("trigger", 1), ("early", 1), ("trigger_t", 1),
                   ("trigger_position", 3))
DECISION_FIELDS, DECISION_SIZE = _layout(_DECISION_PARTS)
"""One row of the decision buffer: field -> slice (a trigger as its TRIGGERS index; a
missing trigger position as NaN)."""


def decision_buffer(capacity: int) -> np.ndarray:
    """An empty decision buffer: [count, capacity rows of DECISION_SIZE values]."""
    return np.zeros(1 + int(capacity) * DECISION_SIZE)


def record_decision(buffer: np.ndarray, decision: Decision) -> None:
    """Append `decision` to `buffer` in place; RuntimeError when it is full."""
    count, capacity = int(buffer[0]), (buffer.size - 1) // DECISION_SIZE
    if count >= capacity:
        raise RuntimeError(f"mode detection: more than max_decisions={capacity} decisions in one trial "
                           f"(the last at t = {decision.t:.3f} s); raise mode_detection.max_decisions")
    row = buffer[1 + count * DECISION_SIZE:1 + (count + 1) * DECISION_SIZE]
    for name, sl in DECISION_FIELDS.items():
        value = getattr(decision, name)
        if name == "trigger":
            value = TRIGGERS.index(value)
        elif name == "trigger_position" and not value:
            value = [math.nan] * 3
        row[sl] = value
    buffer[0] = count + 1


def decisions_from_buffer(buffer: np.ndarray) -> list[dict]:
    """The buffer's decisions as summary.json `modes` holds them (Decision's fields, in its order)."""
    out = []
    for k in range(int(buffer[0])):
        row = buffer[1 + k * DECISION_SIZE:1 + (k + 1) * DECISION_SIZE]
        value = {name: row[sl] for name, sl in DECISION_FIELDS.items()}
        tp = value["trigger_position"]
        out.append({"t": float(value["t"][0]), "position": [float(x) for x in value["position"]],
                    "mode": int(value["mode"][0]), "new": bool(value["new"][0]),
                    "confidence": float(value["confidence"][0]),
                    "runner_up_confidence": float(value["runner_up_confidence"][0]),
                    "transition": bool(value["transition"][0]),
                    "trigger": TRIGGERS[int(value["trigger"][0])], "early": bool(value["early"][0]),
                    "trigger_t": float(value["trigger_t"][0]),
                    "trigger_position": [] if np.isnan(tp).any() else [float(x) for x in tp]})
    return out


def _vector(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)


# The memory's scalars sit first, in _SCALARS order, then trigger_position (3) and the samples.
(_MODE_FEATURE, _IN_DETECTION, _TRIGGER, _TRIGGER_T, _LAST_DECISION_T, _FORCE_AVG, _FEATURE_AVG, _TRAVEL,
 _QUIET_UNTIL, _SAMPLE_COUNT, _NORMAL_AVG) = (_SCALARS.index(name) for name in (
    "mode_feature", "in_detection", "trigger", "trigger_t", "last_decision_t", "force_avg", "feature_avg",
    "travel", "quiet_until", "sample_count", "normal_avg"))
_TRIGGER_POSITION = len(_SCALARS)
_SAMPLES = _TRIGGER_POSITION + 3


_NOT_PRESSED = np.zeros(3)      # no force-controlled axis: F_t is all of F off the normal
#: Under noise of std σ per axis (the measured force's, from `force_conditioning`): a force jump
#: is at least JUMP_N_SIGMA σ, contact needs a normal force (its 20 ms average) of NORMAL_N_SIGMA σ, the prediction
#: error at least ERROR_N_SIGMA σ, a drift DRIFT_N_SIGMA times the smoothed feature's own noise σ_μ
#: (`feature_noise`), and a settled batch's trend may be SETTLE_N_SIGMA σ_μ (but is not trusted
#: before a tool length of travel).
JUMP_N_SIGMA = 4.0
NORMAL_N_SIGMA = 3.0
ERROR_N_SIGMA = 4.0
DRIFT_N_SIGMA = 4.0
SETTLE_N_SIGMA = 1.0
#: Under noise, early recognition needs the slope of μ̂ against travel to exceed this many standard
#: errors (`slope_std`): a line fitted to noise on one surface, extrapolated over a tool length and
#: tried at every tick, names a neighbouring mode sooner or later (multi_collision under 1 N of
#: noise: the table slide taken for a change between the table's mode and one its touch-down made).
EARLY_N_SIGMA = 3.0


def smoothing_gain(dt: float, smoothing_s: float) -> float:
    """The smoothed feature's noise std over its input's (per newton of R): white noise through
    the feature's exponential average (rate b) has std √(b / (2 − b)) times its own."""
    b = min(1.0, dt / smoothing_s)
    return math.sqrt(b / (2.0 - b))


def slope_std(travel: np.ndarray, sigma_mu: float, rate: float) -> float:
    """Standard error of the least-squares slope of the smoothed μ̂ against travel, its noise σ_μ
    (`feature_noise`) an exponential average of white noise at `rate` b per sample: correlated
    from sample to sample by 1 − b, which multiplies the white-noise variance σ²/Σ(s − s̄)² by
    (2 − b)/b (samples evenly spaced in travel)."""
    spread = float(np.sum((travel - travel.mean()) ** 2))
    return math.inf if spread <= 0.0 else sigma_mu * math.sqrt((2.0 - rate) / rate / spread)


@njit(cache=True)
def feature_noise(noise_std: float, force: np.ndarray, normal: np.ndarray, smoothed_gain: float,
                  min_normal_force: float) -> float:
    """σ_μ: the smoothed μ̂'s noise std, at the normal force of `force` (N; at least the contact level)."""
    R = max(0.0 + force[0] * normal[0] + force[1] * normal[1] + force[2] * normal[2], min_normal_force,
            NORMAL_N_SIGMA * noise_std)
    return noise_std * smoothed_gain / R


@njit(cache=True)
def _feature(force: np.ndarray, normal: np.ndarray, pressed: np.ndarray, min_normal_force: float) -> float:
    """μ̂ = ‖F_t‖/R of one sample (`friction_feature`, eq:mu_f_R), R the force along the normal. F_t
    leaves out the force the plan commands on each world axis, by its weight `pressed` (the plan's
    `force_axes`, 0 to 1): pressed into a wall while sliding, the wall's normal force is the press
    the plan asks for, not friction. The dots are summed from 0.0 in order (as `core.vec3`'s), the
    same bits on every CPU."""
    ft, R = _split(force, normal, pressed)
    return _mu(ft, R, min_normal_force)


@njit(cache=True)
def _mu(ft: float, R: float, min_normal_force: float) -> float:
    """μ̂ from (‖F_t‖, R) of `_split`: free space below `min_normal_force`."""
    return abs(ft) / R if R >= min_normal_force else FREE_SPACE_FEATURE


@njit(cache=True)
def _split(force: np.ndarray, normal: np.ndarray, pressed: np.ndarray) -> tuple[float, float]:
    """(‖F_t‖, R) of `_feature`."""
    R = 0.0 + force[0] * normal[0] + force[1] * normal[1] + force[2] * normal[2]
    t0, t1, t2 = ((force[0] - R * normal[0]) * (1.0 - pressed[0]), (force[1] - R * normal[1]) * (1.0 - pressed[1]),
                  (force[2] - R * normal[2]) * (1.0 - pressed[2]))
    return math.sqrt(0.0 + t0 * t0 + t1 * t1 + t2 * t2), R


@njit(cache=True)
def _observe(m: np.ndarray, t: float, position: np.ndarray, velocity: np.ndarray, force: np.ndarray,
             normal: np.ndarray, pressed: np.ndarray, noise_std: float, feature_sigma: float,
             smoothed_samples: bool, prediction_error: float, dt: float, a: float,
             jump_threshold: float, error_threshold: float, holdoff: float, drift_threshold: float,
             min_normal_force: float, capacity: int) -> bool:
    """One sample on memory m (in place): the smoothed force and feature (rate a), the travel, the
    triggers (a)-(c) of the module docstring opening a detection, and in a detection the (travel,
    μ̂) sample into the ring, the smoothed μ̂ with `smoothed_samples`. True when in a detection (the
    batch is to be judged). Under noise of std `noise_std` the jump, prediction-error and
    normal-force levels rise to their multiples of it, the drift level to its multiple of the
    smoothed feature's noise `feature_sigma` (σ_μ; the _N_SIGMA constants)."""
    averaged_contact = NORMAL_N_SIGMA * noise_std > min_normal_force     # the noise sets the contact level
    if noise_std > 0.0:
        jump_threshold = max(jump_threshold, JUMP_N_SIGMA * noise_std)
        error_threshold = max(error_threshold, ERROR_N_SIGMA * noise_std)
        drift_threshold = max(drift_threshold, DRIFT_N_SIGMA * feature_sigma)
        min_normal_force = max(min_normal_force, NORMAL_N_SIGMA * noise_std)
    ft, R = _split(force, normal, pressed)
    normal_avg = m[_NORMAL_AVG]
    m[_NORMAL_AVG] = R if math.isnan(normal_avg) else normal_avg + a * (R - normal_avg)
    # In contact or not by R (`_feature`), or, where the noise sets the contact level, by its
    # average: one sample in a few hundred exceeds 3 σ, and a free-space batch with one would
    # never settle (nor free space stay quiet).
    if not averaged_contact:
        mu = _mu(ft, R, min_normal_force)
    else:
        mu = abs(ft) / max(R, min_normal_force) if m[_NORMAL_AVG] >= min_normal_force else FREE_SPACE_FEATURE
    f = math.sqrt(0.0 + force[0] * force[0] + force[1] * force[1] + force[2] * force[2])
    force_avg = m[_FORCE_AVG]
    jump = not math.isnan(force_avg) and abs(f - force_avg) > jump_threshold
    m[_FORCE_AVG] = f if math.isnan(force_avg) else force_avg + a * (f - force_avg)
    feature_avg = m[_FEATURE_AVG]
    if mu == FREE_SPACE_FEATURE or math.isnan(feature_avg) or feature_avg == FREE_SPACE_FEATURE:
        m[_FEATURE_AVG] = mu
    else:
        m[_FEATURE_AVG] = feature_avg + a * (mu - feature_avg)
    m[_TRAVEL] += math.sqrt(0.0 + velocity[0] * velocity[0] + velocity[1] * velocity[1]
                            + velocity[2] * velocity[2]) * dt
    if m[_IN_DETECTION] == 0.0:
        now, ref = m[_FEATURE_AVG], m[_MODE_FEATURE]
        if jump:
            trigger = 1                                             # TRIGGERS[1]: "force jump"
        elif error_threshold < prediction_error < _NO_PREDICTION and t - m[_LAST_DECISION_T] > holdoff:
            trigger = 2                                             # "prediction error"
        elif not math.isnan(ref) and m[_TRAVEL] >= m[_QUIET_UNTIL] and (
                (now == FREE_SPACE_FEATURE) != (ref == FREE_SPACE_FEATURE) or abs(now - ref) > drift_threshold):
            trigger = 3                                             # "drift"
        else:
            return False
        m[_IN_DETECTION], m[_TRIGGER], m[_TRIGGER_T] = 1.0, trigger, t
        for c in range(3):
            m[_TRIGGER_POSITION + c] = position[c]
        m[_SAMPLE_COUNT] = m[_TRAVEL] = m[_QUIET_UNTIL] = 0.0
    n = int(m[_SAMPLE_COUNT])
    row = _SAMPLES + 2 * (n % capacity)
    m[row], m[row + 1] = m[_TRAVEL], m[_FEATURE_AVG] if smoothed_samples else mu
    m[_SAMPLE_COUNT] = n + 1
    return True


_TREND_MARGIN = 1e-9
"""How near settle_range a closed-form trend is left to np.polyfit: the two agree to ~1e-13 (both
least squares on a window of >= 1 cm of travel), so beyond this the closed form decides alike."""


@njit(cache=True)
def _batch_window(m: np.ndarray, capacity: int, batch_size: int, settle_travel: float):
    """The latest window of the batch in memory m (>= batch_size samples): (n samples, moving, too
    short a travel yet, any free-space sample, the feature's range max - min, the closed-form trend
    |slope| (s_last - s_first) of the feature against travel). The comparisons and the range are
    computed as _maybe_decide did on the samples' arrays, value for value."""
    count = int(m[_SAMPLE_COUNT])
    start = 0 if count <= capacity else count % capacity       # the oldest held, in the ring
    count = min(count, capacity)
    travel_now = m[_SAMPLES + 2 * ((start + count - 1) % capacity)]
    n = count
    for k in range(count - batch_size + 1):                   # the fewest latest spanning settle_travel
        if travel_now - m[_SAMPLES + 2 * ((start + count - batch_size - k) % capacity)] >= settle_travel:
            n = batch_size + k
            break
    first = count - n                                          # the window, chronologically
    s0 = m[_SAMPLES + 2 * ((start + first) % capacity)]
    moving = travel_now - s0 > 0.5 * settle_travel
    short = moving and travel_now - s0 < settle_travel
    free, lo, hi, s_sum, mu_sum = False, math.inf, -math.inf, 0.0, 0.0
    for j in range(first, count):
        s, mu = m[_SAMPLES + 2 * ((start + j) % capacity)], m[_SAMPLES + 2 * ((start + j) % capacity) + 1]
        free = free or mu == FREE_SPACE_FEATURE
        lo, hi = (math.nan, math.nan) if math.isnan(mu) or math.isnan(lo) else (min(lo, mu), max(hi, mu))
        s_sum += s
        mu_sum += mu
    s_mean, mu_mean, sxy, sxx = s_sum / n, mu_sum / n, 0.0, 0.0
    for j in range(first, count):
        ds = m[_SAMPLES + 2 * ((start + j) % capacity)] - s_mean
        sxy += ds * (m[_SAMPLES + 2 * ((start + j) % capacity) + 1] - mu_mean)
        sxx += ds * ds
    trend = abs(sxy / sxx) * (travel_now - s0) if sxx > 0.0 else math.nan
    return n, moving, short, free, hi - lo, trend


class TransitionDetector:
    """Feeds a mode library with settled batches; see the module docstring.

    The detector holds only its parameters: everything it remembers from one
    tick to the next is the `memory` array passed to `step` (named parts:
    `MEMORY`; `initial_memory()` is a new trial's), the library's learned state
    is the `library_state` array (`ModeLibrary.state_`), and both are updated in
    place. The batch is a ring buffer of the latest ``batch_capacity_s / dt``
    (travel, μ̂) samples.
    """

    def __init__(self, library: ModeLibrary, params: DetectorParams | None = None, dt: float = 1e-3) -> None:
        self.library = library             # its parameters; the learned state comes with each step
        self.params = params or DetectorParams()
        self.dt = dt
        self.capacity = int(math.ceil(self.params.batch_capacity_s / dt - 1e-9))
        if self.capacity < self.params.batch_size:
            raise ValueError(f"mode detection: batch_capacity_s={self.params.batch_capacity_s} holds "
                             f"{self.capacity} samples, fewer than batch_size={self.params.batch_size}")
        self.MEMORY, self.memory_size = _layout(tuple((n, 1) for n in _SCALARS)
                                                + (("trigger_position", 3), ("samples", 2 * self.capacity)))
        self._i = {name: self.MEMORY[name].start for name in _SCALARS}
        assert self.MEMORY["samples"].start == _SAMPLES and self._i["travel"] == _TRAVEL     # (_observe's)
        self._library_params = library.get_params()
        self._smoothed_gain = smoothing_gain(dt, self.params.smoothing_s)
        self._smoothing_rate = min(1.0, dt / self.params.smoothing_s)

    def initial_memory(self, mode: int | None = None) -> np.ndarray:
        """A new trial: no current mode until the first decision, detecting from the start."""
        m, i = np.zeros(self.memory_size), self._i
        m[i["mode"]] = -1 if mode is None else mode
        for name in ("mode_feature", "force_avg", "feature_avg", "normal_avg"):
            m[i[name]] = math.nan              # none yet
        m[i["in_detection"]] = 1.0             # nothing is known at the start: classify first
        m[i["trigger"]] = TRIGGERS.index("start")
        m[i["last_decision_t"]] = -math.inf
        m[self.MEMORY["trigger_position"]] = math.nan
        return m

    def bound_library(self, library_state: np.ndarray) -> ModeLibrary:
        """A ModeLibrary working in `library_state` (no copy)."""
        return ModeLibrary(**self._library_params).set_state(library_state, copy=False)

    # ------------------------------------------------------------------------------------------
    def feature(self, force: np.ndarray, normal: np.ndarray, pressed: np.ndarray = _NOT_PRESSED) -> float:
        """μ̂ of one sample, R the force along the contact normal (the environment pushes the tool),
        the plan's commanded force left out of F_t by its weights `pressed` (`_feature`)."""
        self._check_min_normal_force()
        return _feature(_vector(force), _vector(normal), _vector(pressed), self.params.min_normal_force_N)

    def step(self, memory: np.ndarray, library_state: np.ndarray, t: float, position: np.ndarray,
             velocity: np.ndarray, force: np.ndarray, normal: np.ndarray,
             prediction_error: float, pressed: np.ndarray = _NOT_PRESSED,
             noise_std: float = 0.0) -> Decision | None:
        """One control tick (position, velocity, force, normal and the plan's force axes `pressed`:
        3-vectors; the force's noise floor `noise_std`); updates `memory` (and `library_state` on a
        decision) in place."""
        p = self.params
        self._check_min_normal_force()
        force, normal = _vector(force), _vector(normal)
        settle, sigma_mu = p.settle_range, 0.0
        if noise_std > 0.0:
            sigma_mu = feature_noise(float(noise_std), force, normal, self._smoothed_gain, p.min_normal_force_N)
            settle = max(settle, SETTLE_N_SIGMA * sigma_mu)
        noisy = settle > p.settle_range        # even the smoothed feature's noise exceeds the settle range
        if not _observe(memory, float(t), _vector(position), _vector(velocity), force, normal,
                        _vector(pressed), float(noise_std), sigma_mu, noisy,
                        float(prediction_error), self.dt, min(1.0, self.dt / p.smoothing_s), p.jump_threshold_N,
                        p.error_threshold_N, p.holdoff_s, p.drift_threshold, p.min_normal_force_N, self.capacity):
            return None
        return self._maybe_decide(memory, library_state, t, position, settle, sigma_mu)

    def _check_min_normal_force(self) -> None:
        if not self.params.min_normal_force_N > 0:        # as friction_feature refuses it
            raise ValueError(f"min_normal_force_N must be > 0, got {self.params.min_normal_force_N}")

    def _samples(self, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(travel, μ̂) of the batch's samples held, oldest first."""
        n = int(m[self._i["sample_count"]])
        ring = m[self.MEMORY["samples"]].reshape(self.capacity, 2)
        held = ring[:n] if n <= self.capacity else np.roll(ring, -(n % self.capacity), axis=0)
        return held[:, 0], held[:, 1]

    def _maybe_decide(self, m: np.ndarray, library_state: np.ndarray, t: float,
                      position: np.ndarray, settle_range: float, sigma_mu: float = 0.0) -> Decision | None:
        p = self.params
        noisy = settle_range > p.settle_range     # (step's: the smoothed feature's noise exceeds it)
        if m[self._i["sample_count"]] < p.batch_size:
            return None
        # the batch spans settle_travel_m when the tool moves: the fewest latest samples (at
        # least batch_size) that do, else all
        n, moving, short, free, spread, trend = _batch_window(m, self.capacity, p.batch_size, p.settle_travel_m)
        if short:
            return None                    # not yet a full window of travel
        if moving and not free:
            # settled: the trend over the window changes the feature by less than settle_range.
            # The closed-form trend decides unless it is within _TREND_MARGIN of the threshold:
            # then np.polyfit's (an SVD, ~100 µs), as ever.
            if abs(trend - settle_range) > _TREND_MARGIN:
                settled = trend < settle_range
            else:
                s, recent = (x[-n:] for x in self._samples(m))
                settled = abs(np.polyfit(s, recent, 1)[0]) * (s[-1] - s[0]) < settle_range
        else:
            settled = spread < settle_range
        if (settled and moving and noisy and m[self._i["travel"]] < p.tool_length_m
                and m[self._i["mode_feature"]] != FREE_SPACE_FEATURE):
            # Under noise a flat-looking trend cannot tell a plateau from a crossing still under way
            # (8 cm long for an 8 cm tool): no settled decision before a crossing could have ended.
            # A touch-down starts on one surface: sliding_surfaces' table is 4 cm long before S1.
            settled = False
        if settled or m[self._i["travel"]] > p.max_travel_m:
            recent = self._samples(m)[1][-n:]
            return self._decide(m, self.bound_library(library_state), t, position, recent, early=False,
                                noisy=noisy)
        early = self._early_batch(m, sigma_mu if noisy else 0.0)
        if early is not None:
            library = self.bound_library(library_state)     # (only here: it costs ~20 µs)
            shares = library.peek(early)
            best = max(shares, key=shares.get) if shares else None
            if best is not None and best != m[self._i["mode"]] and shares[best] >= library.confidence_threshold:
                return self._decide(m, library, t, position, early, early=True, noisy=noisy)
        return None

    def _early_batch(self, m: np.ndarray, sigma_mu: float = 0.0) -> np.ndarray | None:
        """The settled feature predicted from a crossing still under way, as a batch; None before
        `early_travel_m`, or, given the feature's noise σ_μ (> 0: where it exceeds the settle range),
        while the fitted slope is within EARLY_N_SIGMA of its standard error (no crossing is evident
        yet)."""
        p, ref = self.params, m[self._i["mode_feature"]]
        if (p.early_travel_m <= 0 or math.isnan(ref) or ref == FREE_SPACE_FEATURE
                or m[self._i["travel"]] < p.early_travel_m):
            return None
        s, mu = self._samples(m)
        if np.any(mu == FREE_SPACE_FEATURE):
            return None
        slope, intercept = np.polyfit(s, mu, 1)
        if sigma_mu > 0.0 and abs(slope) < EARLY_N_SIGMA * slope_std(s, sigma_mu, self._smoothing_rate):
            return None
        residual = mu - (slope * s + intercept)
        # The crossing began where the line leaves the old value and ends one tool length later.
        return ref + slope * p.tool_length_m + residual[-p.batch_size:]

    def _decide(self, m: np.ndarray, library: ModeLibrary, t: float, position: np.ndarray,
                batch: np.ndarray, early: bool, noisy: bool = False) -> Decision | None:
        i = self._i
        d: ModeDecision = library.decide(batch, int(m[i["mode"]]), noisy)
        if d.ambiguous and not early and m[i["travel"]] <= self.params.max_travel_m:
            return None                    # a mix of known modes: collect more
        tp = m[self.MEMORY["trigger_position"]]
        decision = Decision(t=t, position=[float(x) for x in position[:3]], mode=d.mode, new=d.new,
                            transition=d.transition, confidence=d.confidence,
                            runner_up_confidence=d.runner_up_confidence, trigger=TRIGGERS[int(m[i["trigger"]])],
                            early=early, trigger_t=float(m[i["trigger_t"]]),
                            trigger_position=[] if np.isnan(tp).any() else [float(x) for x in tp])
        m[i["last_decision_t"]] = t
        m[i["mode"]], m[i["confidence"]], m[i["runner_up"]] = d.mode, d.confidence, d.runner_up_confidence
        m[i["mode_feature"]] = library.modes[d.mode].mean          # frozen for trigger (c)
        if early:      # the rest of the crossing is known: no drift trigger until it is over
            m[i["quiet_until"]] = m[i["travel"]] + self.params.tool_length_m
        m[i["in_detection"]] = 0.0
        m[i["sample_count"]] = 0.0
        return decision
