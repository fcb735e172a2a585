"""The adaptive variable impedance law, AVIC (`eq:final_control_eq` to `eq:logistic_func`).

    u_t   = H + Kp_t Δx + Kd_t Δẋ + λ_{t−1} W_pred_t + u_fc        (H added by the host)
    Kp_t  = Kfree + (1 − λ_{t−1}) (Kmax − Kfree)                      eq:kp_update
    λ_t   = 1 − 1 / (1 + exp(−r (ε_t − ε0)))                          eq:logistic_func

ε_t is the forward model's one-step prediction error ‖D_t − D̂_t‖ (N and N·m
magnitudes). The model predicts magnitudes; `W_pred` gets its direction from
`feedforward_direction`: "motion" — the predicted force resists the planned
motion, so the feed-forward pushes along it (the paper's choice, right for
friction and viscosity); "force" — along the last measured external force
(needed where forces are not resistive, such as springs). The feed-forward acts
on motion-controlled axes; force-controlled axes keep the PI force loop, and the
force-controlled components of the measured force (the normal force while
sliding) are taken out of the predicted magnitude before it is applied.

One forward model per contact mode (`mode` input; unconnected: mode 0);
`force_max_stiffness` > 0.5 holds Kmax (mode detection, Algorithm 1 line 3).
"""
from __future__ import annotations

import math

import numpy as np

from drake_avic.core.laws.hybrid import HybridForceImpedanceLaw, LawOutput, TaskSpaceState, critical_damping
from drake_avic.core.estimators.forward_model import FixedForwardModel, IncrementalForwardModel, state_features

FEEDFORWARD_DIRECTIONS = ("motion", "force")
DAMPING_RULES = ("critical", "paper")
_MIN_SPEED = 1e-3      # m/s, rad/s: below this the motion has no direction
_MIN_FORCE = 1e-6


def logistic_lambda(error: float, rate: float, midpoint: float) -> float:
    """λ of `eq:logistic_func`: 1 for an accurate model, 0 for a bad one."""
    z = -rate * (error - midpoint)          # λ = 1 − σ(r(ε − ε0)) = σ(z), σ the logistic sigmoid
    if z >= 0:
        return 1.0 / (1.0 + math.exp(-z))
    return math.exp(z) / (1.0 + math.exp(z)) if z > -700 else 0.0


def _unit(v: np.ndarray, floor: float) -> np.ndarray:
    n = math.sqrt(v @ v)
    return v / n if n > floor else np.zeros_like(v)


class AVICLaw(HybridForceImpedanceLaw):
    """AVIC with an incremental forward model per mode (kind `avic`).

    Parameters (beyond the hybrid law's force-control ones): `stiffness_free`,
    `stiffness_max` (6 each), `logistic_rate` r (1/N), `error_midpoint` ε0 (N),
    `damping` "critical" (operational-space critical damping) or "paper"
    (Kd = sqrt(Kp/4), the paper's unit-mass rule), `feedforward_direction`,
    `model_params` (IncrementalGMM hyper-parameters).
    """

    INPUTS = {"mode": (1, 0.0), "force_max_stiffness": (1, 0.0)}
    OUTPUTS = {"lambda": 1, "predicted_wrench": 6, "prediction_error": 1}

    def __init__(self, stiffness_free, stiffness_max, logistic_rate: float = 4.0,
                 error_midpoint: float = 1.0, damping: str = "critical",
                 feedforward_direction: str = "motion", model_params: dict | None = None,
                 **force_params) -> None:
        super().__init__(stiffness_max, **force_params)
        self.stiffness_free = np.asarray(stiffness_free, dtype=float)
        self.stiffness_max = np.asarray(stiffness_max, dtype=float)
        self.logistic_rate, self.error_midpoint = logistic_rate, error_midpoint
        if damping not in DAMPING_RULES:
            raise ValueError(f"damping must be one of {DAMPING_RULES}, got {damping!r}")
        if feedforward_direction not in FEEDFORWARD_DIRECTIONS:
            raise ValueError(f"feedforward_direction must be one of {FEEDFORWARD_DIRECTIONS}, "
                             f"got {feedforward_direction!r}")
        self.damping, self.feedforward_direction = damping, feedforward_direction
        self.model_params = dict(model_params or {})
        self.models_: dict[int, IncrementalForwardModel | FixedForwardModel] = {}

    # --- models ---------------------------------------------------------------------------
    def new_model(self) -> IncrementalForwardModel | FixedForwardModel:
        return IncrementalForwardModel(**self.model_params)

    def model(self, mode: int):
        if mode not in self.models_:
            self.models_[mode] = self.new_model()
        return self.models_[mode]

    def reset(self) -> None:
        super().reset()
        self._lambda = 0.0                 # λ_{t−1}: start stiff until the model proves itself
        self._S_prev: np.ndarray | None = None
        self._D_pred: np.ndarray | None = None
        self._mode_prev: int | None = None
        self._force_dir = np.zeros(3)
        self._torque_dir = np.zeros(3)

    def export_learned_state(self) -> dict:
        return {"models": {str(m): model.to_dict() for m, model in self.models_.items()}}

    def import_learned_state(self, state: dict) -> None:
        models = {}
        for key, d in state.get("models", {}).items():
            cls = FixedForwardModel if d.get("kind") == "fixed" else IncrementalForwardModel
            models[int(key)] = cls.from_dict(d)
        self.models_ = models

    # --- the law --------------------------------------------------------------------------
    def _predicted_wrench(self, s: TaskSpaceState, D_pred: np.ndarray | None) -> np.ndarray:
        """W_pred: the feed-forward wrench that cancels the predicted external wrench."""
        if D_pred is None:
            return np.zeros(6)
        f_mag, t_mag = max(D_pred[0], 0.0), max(D_pred[1], 0.0)
        if s.force_axes.any():
            # ‖F‖ includes the force-controlled components (the normal force while
            # sliding): only the rest acts along the motion axes.
            f_axes = s.force_axes * s.measured_force
            f_mag = math.sqrt(max(f_mag * f_mag - f_axes @ f_axes, 0.0))
        w = np.empty(6)
        if self.feedforward_direction == "motion":
            w[:3] = f_mag * _unit(s.desired_velocity[:3], _MIN_SPEED)
            w[3:] = t_mag * _unit(s.desired_velocity[3:], _MIN_SPEED)
        else:
            w[:3] = -f_mag * self._force_dir
            w[3:] = -t_mag * self._torque_dir
        return w

    def compute(self, s: TaskSpaceState) -> LawOutput:
        mode = int(round(float(s.inputs.get("mode", [0.0])[0])))
        model = self.model(mode)
        S = state_features(s.tool_velocity[:3], s.tool_velocity[3:], s.measured_force, s.measured_torque)
        D = S[2:]
        if self._S_prev is not None and self._mode_prev == mode:
            e = D - self._D_pred if self._D_pred is not None else None
            error = math.sqrt(e @ e) if e is not None else math.inf
            model.update(self._S_prev, D)
        else:
            error = math.inf                # no prediction yet in this mode
        lam_prev = self._lambda
        lam = logistic_lambda(error, self.logistic_rate, self.error_midpoint)

        kp = self.stiffness_free + (1.0 - lam_prev) * (self.stiffness_max - self.stiffness_free)
        if float(s.inputs.get("force_max_stiffness", [0.0])[0]) > 0.5:
            kp = self.stiffness_max
        if self.damping == "paper":
            kd = np.diag(np.sqrt(kp / 4.0))
        else:
            kd = self.damping_matrix(s.inertia, kp)
        kd = self.with_force_damping(kd, s.force_axes)
        if self.feedforward_direction == "force":
            self._force_dir = _unit(s.measured_force, _MIN_FORCE)
            self._torque_dir = _unit(s.measured_torque, _MIN_FORCE)
        D_pred = model.predict(S)
        w_pred = self._predicted_wrench(s, D_pred)

        u_ff = lam_prev * w_pred
        motion = kp * s.pose_error + u_ff
        u_fc, force_error = self.force_control(s)
        if s.force_axes.any():
            selection = np.concatenate([s.force_axes, np.zeros(3)])
            motion = (1.0 - selection) * motion + selection * np.concatenate([u_fc, np.zeros(3)])
            u_ff = (1.0 - selection) * u_ff
        wrench = motion + kd @ s.velocity_error

        self._S_prev, self._D_pred, self._mode_prev, self._lambda = S, D_pred, mode, lam
        return LawOutput(wrench=wrench, stiffness=kp, force_error=force_error, feed_forward=u_ff, extras={
            "lambda": np.array([lam]), "predicted_wrench": w_pred,
            "prediction_error": np.array([min(error, 1e6)])})


class FixedGMMLaw(AVICLaw):
    """The `fixed_gmm` baseline: AVIC's law with a batch-fitted forward model that never learns."""

    def __init__(self, *args, fixed_model: FixedForwardModel | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if fixed_model is not None:
            self.models_ = {0: fixed_model}

    def new_model(self) -> FixedForwardModel:
        return FixedForwardModel()
