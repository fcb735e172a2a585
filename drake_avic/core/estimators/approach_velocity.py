"""Approach velocity for a desired impact force, learned over trials (no Drake import).

Paper, Section "Transition-phase controller for collisions" (`eq:vel_update`).
The impact force grows (about linearly) with the approach velocity, so the
robot starts each collision at a safe low velocity (0.05 m/s in the H4
experiment, `sec:exp-smooth_motion`) and after each trial revises it:

* one record (v_1, F_1): the gradient step of `eq:vel_update`,
  v <- v_1 + beta (F_d - F_1), with beta at least v_1 / F_1 when the impact was too
  strong (F_1 > F_d; below);
* two or more records: the linear regression F = a v + b over the records
  (`window` most recent, default all) and the jump v = (F_d - b) / a when
  a > 0 and the velocities recorded are not all equal; otherwise the beta
  step from the latest record;

always clamped to [v_min, v_nominal] (never faster than the plan).

On beta: the paper asks for beta "less than or equal to the slope of the
function relating impact force to approach velocity". beta has units of
(m/s)/N, and on F = a v + b one step maps the velocity error e to
(1 - beta a) e, so the dimensionally consistent reading is
beta <= 1 / (dF/dv) (the slope of v(F)): 0 < beta a <= 1 gives monotone,
non-overshooting convergence. The default 0.005 (m/s)/N suits slopes up to
200 N s/m.

The slope is unknown before a second record, but one record bounds it: an impact
force that does not fall below zero at rest (F(0) = b >= 0) has a secant F_1 / v_1
at least its slope a, so beta = v_1 / F_1 <= 1 / a meets the paper's condition,
and the step lands at v_1 F_d / F_1 (the proportional law the paper observed; exact
when b = 0). It is taken only to slow down (F_1 > F_d), where a step too long
errs on the safe side (an impact below F_d, and never slower than v_min); a step
up stays at beta. multi_collision's block (F ~ 506 v + 1.2 N) takes 16.0 N at 0.030 m/s
in trial 1, then 13.4 N in trial 2 with beta = 0.001 and 9.2 N with the secant step.
"""
from __future__ import annotations

import functools
import math
from typing import Any, Mapping, Optional

import numpy as np

from drake_avic.core.layout import Layout

__all__ = ["ApproachVelocityModel", "approach_layout", "MAX_RECORDS"]

#: Trials an approach model remembers (its fixed-size array); more is an error.
MAX_RECORDS = 32
_STEPS = ("initial", "beta", "regression")


@functools.lru_cache(maxsize=None)
def approach_layout(max_records: int = MAX_RECORDS) -> Layout:
    """The named parts of an approach model's array: `v_nominal` (its clamp), `velocity` (the
    next approach speed), `coef`, `intercept` (NaN before a regression), `step` (index in
    initial / beta / regression), `n_records` and the (v, F) `records`."""
    return Layout(v_nominal=1, velocity=1, coef=1, intercept=1, step=1, n_records=1, records=(max_records, 2))


class ApproachVelocityModel:
    """Per-contact approach velocity for a desired impact force (`eq:vel_update`).

    Parameters
    ----------
    desired_force_N : F_d, the target impact force along the motion (N).
    beta : learning rate of the gradient step, (m/s)/N; see the module docstring.
    v_min, v_nominal : clamps of the velocity (m/s); v_nominal is the plan's speed.
    initial_velocity : the safe first-trial approach speed (m/s), 0.05 in the paper.
    window : number of most recent records used by the regression (None = all, >= 2).

    Learned attributes: `velocity_` (the next approach speed), `history_`
    (list of (v, F) records), `coef_` / `intercept_` (a, b of the last
    regression, None before), `step_` ("initial" | "beta" | "regression").
    """

    def __init__(
        self,
        desired_force_N: float = 8.0,
        beta: float = 0.005,
        v_min: float = 0.005,
        v_nominal: float = 0.2,
        initial_velocity: float = 0.05,
        window: Optional[int] = None,
    ) -> None:
        if not (desired_force_N > 0 and math.isfinite(desired_force_N)):
            raise ValueError(f"desired_force_N must be finite and > 0, got {desired_force_N}")
        if not (beta > 0 and math.isfinite(beta)):
            raise ValueError(f"beta must be finite and > 0, got {beta}")
        if not 0 < v_min <= v_nominal < math.inf:
            raise ValueError(f"need 0 < v_min <= v_nominal < inf, got {v_min}, {v_nominal}")
        if window is not None and window < 2:
            raise ValueError(f"window must be None or >= 2, got {window}")
        self.desired_force_N = float(desired_force_N)
        self.beta = float(beta)
        self.v_min = float(v_min)
        self.v_nominal = float(v_nominal)
        self.initial_velocity = float(initial_velocity)
        self.window = window
        self.velocity_ = self._clamp(self.initial_velocity)
        self.history_: list[tuple[float, float]] = []
        self.coef_: Optional[float] = None
        self.intercept_: Optional[float] = None
        self.step_ = "initial"

    def _clamp(self, v: float) -> float:
        return float(min(max(v, self.v_min), self.v_nominal))

    def update(self, approach_velocity: float, impact_force: float) -> float:
        """Record a trial's (approach velocity, measured impact force F_m) and return the next
        `velocity_` (`eq:vel_update` step, or the regression jump once >= 2 records exist)."""
        v, F = float(approach_velocity), float(impact_force)
        if not (math.isfinite(v) and math.isfinite(F)):
            raise ValueError(f"approach_velocity and impact_force must be finite, got {v}, {F}")
        self.history_.append((v, F))
        target = None
        if len(self.history_) >= 2:
            recs = np.asarray(self.history_[-self.window:] if self.window else self.history_)
            vs, Fs = recs[:, 0], recs[:, 1]
            if np.ptp(vs) > 1e-9 * max(1.0, float(np.abs(vs).max())):
                a, b = np.polyfit(vs, Fs, 1)
                self.coef_, self.intercept_ = float(a), float(b)
                if a > 0:
                    target = (self.desired_force_N - b) / a
                    self.step_ = "regression"
        if target is None:  # eq:vel_update, beta at least the inverse secant when slowing down
            beta = max(self.beta, v / F) if F > self.desired_force_N else self.beta
            target = v + beta * (self.desired_force_N - F)
            self.step_ = "beta"
        self.velocity_ = self._clamp(target)
        return self.velocity_

    def predict_force(self, v: float) -> Optional[float]:
        """F = a v + b from the last regression (None before one)."""
        if self.coef_ is None or self.intercept_ is None:
            return None
        return self.coef_ * float(v) + self.intercept_

    def is_converged(self, rel_tol: float = 0.1) -> bool:
        """Whether the last measured impact force was within rel_tol F_d of F_d."""
        return bool(self.history_) and abs(self.history_[-1][1] - self.desired_force_N) <= (
            rel_tol * self.desired_force_N)

    @property
    def n_trials_(self) -> int:
        return len(self.history_)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able state."""
        return {
            "desired_force_N": self.desired_force_N,
            "beta": self.beta,
            "v_min": self.v_min,
            "v_nominal": self.v_nominal,
            "initial_velocity": self.initial_velocity,
            "window": self.window,
            "velocity": self.velocity_,
            "history": [list(r) for r in self.history_],
            "coef": self.coef_,
            "intercept": self.intercept_,
            "step": self.step_,
        }

    def to_array(self, max_records: int = MAX_RECORDS) -> np.ndarray:
        """The learned state as the fixed-size array of `approach_layout(max_records)`."""
        if len(self.history_) > max_records or self.window is not None:
            raise ValueError(f"an approach model's array holds up to {max_records} records and no window; "
                             f"this one has {len(self.history_)} records, window {self.window}")
        L = approach_layout(max_records)
        x = L.zeros()
        nan = math.nan
        for name, value in (("v_nominal", self.v_nominal), ("velocity", self.velocity_),
                            ("coef", nan if self.coef_ is None else self.coef_),
                            ("intercept", nan if self.intercept_ is None else self.intercept_),
                            ("step", _STEPS.index(self.step_)), ("n_records", len(self.history_))):
            L.set(x, name, value)
        if self.history_:
            L.view(x, "records")[: len(self.history_)] = self.history_
        return x

    @classmethod
    def from_array(cls, x: np.ndarray, desired_force_N: float, beta: float, v_min: float,
                   initial_velocity: float) -> "ApproachVelocityModel":
        """Inverse of `to_array` (the parameters not in the array given)."""
        x = np.asarray(x, dtype=float)
        L = approach_layout((len(x) - 6) // 2)
        g = {name: L.view(x, name) for name in L.names}
        m = cls(desired_force_N, beta, v_min, float(g["v_nominal"][0]), initial_velocity)
        m.velocity_ = float(g["velocity"][0])
        m.coef_ = None if math.isnan(g["coef"][0]) else float(g["coef"][0])
        m.intercept_ = None if math.isnan(g["intercept"][0]) else float(g["intercept"][0])
        m.step_ = _STEPS[int(g["step"][0])]
        m.history_ = [(float(v), float(F)) for v, F in g["records"][: int(g["n_records"][0])]]
        return m

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ApproachVelocityModel":
        """Inverse of `to_dict`."""
        keys = ("desired_force_N", "beta", "v_min", "v_nominal", "initial_velocity", "window")
        m = cls(**{k: data[k] for k in keys if k in data})
        m.history_ = [(float(v), float(F)) for v, F in data.get("history", [])]
        m.velocity_ = float(data.get("velocity", m.velocity_))
        m.coef_ = data.get("coef")
        m.intercept_ = data.get("intercept")
        m.step_ = data.get("step", m.step_)
        return m

    def __repr__(self) -> str:
        return (f"ApproachVelocityModel(F_d={self.desired_force_N:g} N, velocity_={self.velocity_:.4g} m/s, "
                f"trials={len(self.history_)})")
