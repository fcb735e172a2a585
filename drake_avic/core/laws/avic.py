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

One forward model per contact mode (`mode` input; unconnected: mode 0), up to
`max_modes`; `force_max_stiffness` > 0.5 holds Kmax (mode detection, Algorithm 1
line 3). The forward models are the law's LEARNED state (`mode_present` and one
IGMM state vector per mode, `models`), carried from trial to trial; λ_{t−1},
S_{t−1}, D̂_t, the previous mode and the feed-forward directions its MEMORY.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from drake_avic.core.layout import EMPTY, Layout
from drake_avic.core.laws.hybrid import (HybridForceImpedanceLaw, LawOutput, ParamsCheck, SharedGains,
                                        TaskSpaceState, cached_damping, force_gains, pi_force_control)
from drake_avic.core.estimators.igmm import IGMMParams, check_state
from drake_avic.core.estimators.learned_fields import FieldError, flag, numbers
from drake_avic.core.estimators.modes import MAX_MODES
from drake_avic.core.estimators.forward_model import (FixedForwardModel, ForwardModelState, IncrementalForwardModel,
                                                      N_INPUTS, tick_features)
from drake_avic.core.vec3 import norm3_at

FEEDFORWARD_DIRECTIONS = ("motion", "force")
DAMPING_RULES = ("critical", "paper")
_MIN_SPEED = 1e-3      # m/s, rad/s: below this the motion has no direction
_MIN_FORCE = 1e-6
_UNCONNECTED = (0.0,)                   # an INPUTS port's value when it is not connected
_NO_PREDICTION = np.zeros(2)


@dataclass
class AVICParams:
    """The `avic` law's section and its defaults (docs/controllers.md)."""

    logistic_rate: float = 4.0              # r of eq:logistic_func, 1/N
    error_midpoint_N: float = 1.0           # ε0 of eq:logistic_func
    damping_rule: str = "critical"          # "critical" | "paper" (Kd = sqrt(Kp/4))
    feedforward_direction: str = "motion"   # "motion" | "force": W_pred's direction
    igmm: IGMMParams = field(default_factory=IGMMParams)   # the forward models' IGMM

    def check(self, check: ParamsCheck) -> None:
        """The values a scenario may give."""
        check.choice("damping_rule", self.damping_rule, DAMPING_RULES, "damping rule")
        check.choice("feedforward_direction", self.feedforward_direction, FEEDFORWARD_DIRECTIONS,
                     "feed-forward direction")
        check.positive("logistic_rate", self.logistic_rate)
        check.nonnegative("error_midpoint_N", self.error_midpoint_N)
        igmm = self.igmm
        if not 0.0 < igmm.novelty_p < 1.0:
            check.fail("igmm.novelty_p", f"must be in (0, 1), got {igmm.novelty_p}")
        check.positive("igmm.initial_std", igmm.initial_std)
        check.nonnegative("igmm.v_min", igmm.v_min)
        check.nonnegative("igmm.sp_min", igmm.sp_min)
        if igmm.max_components < 1:
            check.fail("igmm.max_components", f"must be >= 1, got {igmm.max_components}")
        if not (igmm.forgetting_rows == 0 or igmm.forgetting_rows > 1):
            check.fail("igmm.forgetting_rows", f"must be 0 (no forgetting) or > 1 rows, got {igmm.forgetting_rows}")
        if igmm.split_every < 0:
            check.fail("igmm.split_every", f"must be >= 0 rows (0: no splitting), got {igmm.split_every}")
        check.positive("igmm.split_threshold", igmm.split_threshold)


@dataclass
class FixedGMMParams(AVICParams):
    """The `fixed_gmm` law's section: AVIC's, and the training log its model is fitted on."""

    log: str = ""            # a training run's log.npz ("": no model, no prediction)
    components: int = 5      # of the batch-fitted Gaussian mixture

    def check(self, check: ParamsCheck) -> None:
        """The values a scenario may give."""
        super().check(check)
        if self.components < 1:
            check.fail("components", f"must be >= 1, got {self.components}")
        check.file("log", self.log)


@njit(cache=True)
def logistic_lambda(error: float, rate: float, midpoint: float) -> float:
    """λ of `eq:logistic_func`: 1 for an accurate model, 0 for a bad one."""
    z = -rate * (error - midpoint)          # λ = 1 − σ(r(ε − ε0)) = σ(z), σ the logistic sigmoid
    if z >= 0:
        return 1.0 / (1.0 + math.exp(-z))
    return math.exp(z) / (1.0 + math.exp(z)) if z > -700 else 0.0


# Where `_model_error_and_stiffness` and `_avic_output` find their parts of the law's MEMORY
# (`AVICLaw._memory_at`), in this order.
_MEMORY_AT = ("lambda", "S_prev", "D_pred", "has_D_pred", "mode_prev", "force_dir", "torque_dir", "force_integral")
_LAMBDA, _S_PREV, _D_PRED, _HAS_D_PRED, _MODE_PREV, _FORCE_DIR, _TORQUE_DIR, _FORCE_INTEGRAL = range(len(_MEMORY_AT))


@njit(cache=True)
def _model_error_and_stiffness(memory: np.ndarray, at: np.ndarray, mode: float, hold_max: bool,
                               tool_velocity: np.ndarray, force: np.ndarray, torque: np.ndarray,
                               stiffness_free: np.ndarray, stiffness_span: np.ndarray,
                               stiffness_max: np.ndarray, rate: float, midpoint: float, inertia: np.ndarray,
                               inertia_cache_at: np.ndarray, damping_ratio: float, critical: bool) -> tuple:
    """The tick's first half, from the memory before it: S_t (`tick_features`), whether the
    previous tick was in this mode, ε_t = ‖D_t − D̂_t‖ (inf without a prediction in this mode),
    λ_t (`eq:logistic_func`), Kp_t (`eq:kp_update` with λ_{t−1}; Kmax while held) and, for the
    critical rule while its cached Λ^½ holds, Kd_t (`cached_damping`; else a (0, 0) array)."""
    S = tick_features(tool_velocity, force, torque)
    same_mode = memory[at[_MODE_PREV]] == mode
    error = math.inf
    if same_mode and memory[at[_HAS_D_PRED]]:
        e0, e1 = S[2] - memory[at[_D_PRED]], S[3] - memory[at[_D_PRED] + 1]
        error = math.sqrt(0.0 + e0 * e0 + e1 * e1)     # ‖D − D̂‖, in numpy's order
    lam = logistic_lambda(error, rate, midpoint)
    lam_prev = memory[at[_LAMBDA]]
    kp = np.empty(6)
    for i in range(6):
        kp[i] = stiffness_max[i] if hold_max else stiffness_free[i] + (1.0 - lam_prev) * stiffness_span[i]
    kd = cached_damping(memory, inertia_cache_at, inertia, kp, damping_ratio) if critical else np.empty((0, 0))
    return S, same_mode, error, lam, kp, kd


@njit(cache=True)
def _along_into(out: np.ndarray, at: int, magnitude: float, v: np.ndarray, floor: float) -> None:
    """magnitude · u/‖u‖ of u = v[at:at + 3] into out[at:at + 3] (0 where ‖u‖ <= floor)."""
    n = norm3_at(v, at)
    for i in range(at, at + 3):
        out[i] = magnitude * (v[i] / n) if n > floor else magnitude * 0.0


@njit(cache=True)
def _predicted_wrench(memory: np.ndarray, at: np.ndarray, D_pred: np.ndarray, along_motion: bool,
                      force_axes: np.ndarray, measured_force: np.ndarray, desired_velocity: np.ndarray) -> np.ndarray:
    """W_pred, the feed-forward wrench that cancels the predicted external wrench: magnitudes
    D̂ along the planned motion (`feedforward_direction` "motion") or against the last measured
    force and torque ("force"). ‖F‖ includes the force-controlled components (the normal force
    while sliding): only the rest acts along the motion axes."""
    f_mag, t_mag = max(D_pred[0], 0.0), max(D_pred[1], 0.0)
    if force_axes[0] != 0.0 or force_axes[1] != 0.0 or force_axes[2] != 0.0:
        f0, f1, f2 = force_axes[0] * measured_force[0], force_axes[1] * measured_force[1], \
            force_axes[2] * measured_force[2]
        f_mag = math.sqrt(max(f_mag * f_mag - (0.0 + f0 * f0 + f1 * f1 + f2 * f2), 0.0))
    w = np.empty(6)
    if along_motion:
        _along_into(w, 0, f_mag, desired_velocity, _MIN_SPEED)
        _along_into(w, 3, t_mag, desired_velocity, _MIN_SPEED)
    else:
        for i in range(3):
            w[i] = -f_mag * memory[at[_FORCE_DIR] + i]
            w[3 + i] = -t_mag * memory[at[_TORQUE_DIR] + i]
    return w


@njit(cache=True)
def _avic_output(memory: np.ndarray, at: np.ndarray, S: np.ndarray, mode: float, lam: float,
                 D_pred: np.ndarray, has_D_pred: bool, along_motion: bool, kp: np.ndarray, kd: np.ndarray,
                 pose_error: np.ndarray, velocity_error: np.ndarray,
                 measured_force: np.ndarray, measured_torque: np.ndarray, force_target: np.ndarray,
                 force_axes: np.ndarray, desired_velocity: np.ndarray, dt: float, p_gain: float,
                 i_gain: float, bound: float) -> tuple:
    """The tick's second half: u of `eq:final_control_eq` without H — Kp Δx + λ_{t−1} W_pred on
    motion axes, the PI force loop u_fc on force-controlled ones, plus Kd Δẋ (Kd with the force
    damping) — then the memory for the next tick. Returns (u, u_ff, force error, W_pred)."""
    if not along_motion:
        _along_into(memory[at[_FORCE_DIR]:at[_FORCE_DIR] + 3], 0, 1.0, measured_force, _MIN_FORCE)
        _along_into(memory[at[_TORQUE_DIR]:at[_TORQUE_DIR] + 3], 0, 1.0, measured_torque, _MIN_FORCE)
    w_pred = _predicted_wrench(memory, at, D_pred, along_motion, force_axes, measured_force,
                               desired_velocity) if has_D_pred else np.zeros(6)
    integral = memory[at[_FORCE_INTEGRAL]:at[_FORCE_INTEGRAL] + 3]
    u_fc, force_error = pi_force_control(force_axes, measured_force, force_target, integral, dt, p_gain, i_gain, bound)
    lam_prev = memory[at[_LAMBDA]]
    motion, u_ff = np.empty(6), np.empty(6)
    blend = force_axes[0] != 0.0 or force_axes[1] != 0.0 or force_axes[2] != 0.0
    for i in range(6):
        ff = lam_prev * w_pred[i]
        value = kp[i] * pose_error[i] + ff
        if blend:
            selection, fc = (force_axes[i], u_fc[i]) if i < 3 else (0.0, 0.0)
            value = (1.0 - selection) * value + selection * fc
            ff = (1.0 - selection) * ff
        motion[i], u_ff[i] = value, ff
    wrench = motion + kd @ velocity_error          # numba's @ is numpy's BLAS call: the same sums
    for i in range(4):
        memory[at[_S_PREV] + i] = S[i]
    memory[at[_HAS_D_PRED]] = 1.0 if has_D_pred else 0.0
    if has_D_pred:
        memory[at[_D_PRED]], memory[at[_D_PRED] + 1] = D_pred[0], D_pred[1]
    memory[at[_MODE_PREV]], memory[at[_LAMBDA]] = mode, lam
    return wrench, u_ff, force_error, w_pred


class AVICLaw(HybridForceImpedanceLaw):
    """AVIC with an incremental forward model per mode (kind `avic`).

    Parameters (beyond the hybrid law's force-control ones): `stiffness_free`,
    `stiffness_max` (6 each), `logistic_rate` r (1/N), `error_midpoint` ε0 (N),
    `damping` "critical" (operational-space critical damping) or "paper"
    (Kd = sqrt(Kp/4), the paper's unit-mass rule), `feedforward_direction`,
    `model_params` (IncrementalGMM hyper-parameters), `max_modes` (modes with a
    forward model; a mode beyond it is an error).

    Memory (beyond the hybrid law's): `lambda` λ_{t−1}, `S_prev` (4), `D_pred`
    (2) with `has_D_pred`, `mode_prev` (−1: none yet), `force_dir`, `torque_dir`.
    Learned: `mode_present` (max_modes + 1), `models` (max_modes + 1, IGMM state size);
    slot 0 is mode −1 (the mode detector's "not classified yet"), slot m + 1 mode m.
    """

    INPUTS = {"mode": (1, 0.0), "force_max_stiffness": (1, 0.0)}
    OUTPUTS = {"lambda": 1, "predicted_wrench": 6, "prediction_error": 1}

    def __init__(self, stiffness_free, stiffness_max, logistic_rate: float = AVICParams.logistic_rate,
                 error_midpoint: float = AVICParams.error_midpoint_N, damping: str = AVICParams.damping_rule,
                 feedforward_direction: str = AVICParams.feedforward_direction, model_params: dict | None = None,
                 max_modes: int = MAX_MODES, **force_params) -> None:
        super().__init__(stiffness_max, **force_params)
        self.stiffness_free = np.asarray(stiffness_free, dtype=float)
        self.stiffness_max = np.asarray(stiffness_max, dtype=float)
        self.logistic_rate, self.error_midpoint = logistic_rate, error_midpoint
        if damping not in DAMPING_RULES:
            raise ValueError(f"damping must be one of {DAMPING_RULES}, got {damping!r}")
        if feedforward_direction not in FEEDFORWARD_DIRECTIONS:
            raise ValueError(f"feedforward_direction must be one of {FEEDFORWARD_DIRECTIONS}, "
                             f"got {feedforward_direction!r}")
        if int(max_modes) < 1:
            raise ValueError(f"max_modes must be >= 1, got {max_modes!r}")
        self.damping, self.feedforward_direction = damping, feedforward_direction
        self.model_params = dict(model_params or {})
        self.max_modes = int(max_modes)
        self.LEARNED = self._learned_layout()
        self._tick_model = ForwardModelState(**self.model_params)
        self._stiffness_span = self.stiffness_max - self.stiffness_free
        self._memory_at = np.array([self.MEMORY.slices[name].start for name in _MEMORY_AT], dtype=np.int64)
        self._S_prev = self.MEMORY.slices["S_prev"]
        # Where the tick finds a slot's flag and model in LEARNED (views cost more than slices).
        self._present_at = self.LEARNED.slices["mode_present"].start
        models, size = self.LEARNED.slices["models"].start, self.LEARNED.parts["models"][1]
        self._model_slices = [slice(models + i * size, models + (i + 1) * size) for i in range(self.max_modes + 1)]

    @staticmethod
    def _law_arguments(params: AVICParams, gains: SharedGains) -> dict:
        return dict(logistic_rate=params.logistic_rate, error_midpoint=params.error_midpoint_N,
                    damping=params.damping_rule, feedforward_direction=params.feedforward_direction,
                    model_params=dataclasses.asdict(params.igmm), **force_gains(gains))

    @classmethod
    def from_params(cls, params: AVICParams, gains: SharedGains) -> AVICLaw:
        """The `avic` law of its section and the shared gains (Kfree, Kmax, the force gains)."""
        return cls(gains.stiffness_free, gains.stiffness_max, **cls._law_arguments(params, gains))

    def _memory_parts(self) -> dict:
        return {**super()._memory_parts(), "lambda": 1, "S_prev": 4, "D_pred": 2, "has_D_pred": 1,
                "mode_prev": 1, "force_dir": 3, "torque_dir": 3}

    def _learned_layout(self) -> Layout:
        size = IncrementalForwardModel.state_size(**self.model_params)
        return Layout({"mode_present": self.max_modes + 1, "models": (self.max_modes + 1, size)})

    def _slot(self, mode: int) -> int:
        if not -1 <= mode < self.max_modes:
            raise ValueError(f"AVIC: mode {mode} is beyond max_modes = {self.max_modes} forward models")
        return mode + 1

    def initial_memory(self) -> np.ndarray:
        """λ_{t−1} = 0 (start stiff until the model proves itself), no previous mode."""
        memory = super().initial_memory()
        self.MEMORY.view(memory, "mode_prev")[0] = -1.0
        return memory

    # --- models ---------------------------------------------------------------------------
    def model(self, mode: int, learned: np.ndarray) -> IncrementalForwardModel | FixedForwardModel | None:
        """The forward model of `mode`, over its part of `learned` (created empty on first use)."""
        slot = self._slot(mode)
        self.LEARNED.view(learned, "mode_present")[slot] = 1.0
        return IncrementalForwardModel(self.LEARNED.view(learned, "models")[slot], **self.model_params)

    def _learn_and_predict(self, mode: int, learned: np.ndarray, S_prev: np.ndarray | None, D: np.ndarray,
                           S: np.ndarray) -> np.ndarray | None:
        """The tick of `mode`'s model: update with (S_prev, D) unless S_prev is None, then D̂ for S
        (None: no prediction yet); what `model(mode, learned)`'s update and predict do."""
        slot = self._slot(mode)
        learned[self._present_at + slot] = 1.0
        state = learned[self._model_slices[slot]]
        if S_prev is None:
            return self._tick_model.predict(state, S)
        return self._tick_model.learn_and_predict(state, S_prev, D, S)

    def models(self, learned: np.ndarray) -> dict[int, IncrementalForwardModel | FixedForwardModel]:
        """The forward models of the modes met so far, by mode (views of `learned`)."""
        present = np.flatnonzero(self.LEARNED.view(learned, "mode_present"))
        models = self.LEARNED.view(learned, "models")
        return {int(slot) - 1: IncrementalForwardModel(models[slot], **self.model_params) for slot in present}

    def import_learned_state(self, state: dict) -> np.ndarray:
        """Also reads the format before the learned state was a vector: {"models": {mode: to_dict()}}."""
        if isinstance(state.get("models"), dict):
            learned = self.initial_learned()
            for key, d in state["models"].items():
                mode = int(key)
                if d.get("kind") == "fixed":
                    raise ValueError("learned state: a fixed forward model is the fixed_gmm law's parameter")
                self.model(mode, learned)
                IncrementalForwardModel.from_dict(d, self.LEARNED.view(learned, "models")[self._slot(mode)],
                                                  **self.model_params)
            return learned
        models = state.get("models")
        if models is not None:        # forward models saved before the IGMM kept its running spread
            rows = numbers(models, "models")
            size = self.LEARNED.parts["models"][1]
            if rows.ndim == 2 and rows.shape[0] == self.max_modes + 1 and rows.shape[1] != size:
                upgrade = IncrementalForwardModel.upgrade_state
                state = {**state, "models": np.array([upgrade(row, **self.model_params) for row in rows])}
        learned = super().import_learned_state(state)
        self.check_learned(learned)
        return learned

    def check_learned(self, learned: np.ndarray) -> None:
        """Whether `learned` is what models write: `mode_present` flags 0 or 1, and each slot's
        IGMM state its counts within the cap (`igmm.check_state`); FieldError names the field,
        e.g. `models[1].n_components`."""
        for slot, present in enumerate(self.LEARNED.view(learned, "mode_present")):
            flag(present, f"mode_present[{slot}]")
        cap = {**IGMMParams().__dict__, **self.model_params}["max_components"]
        for slot, row in enumerate(self.LEARNED.view(learned, "models")):
            try:
                check_state(row, N_INPUTS + 2, N_INPUTS, cap)
            except FieldError as exc:
                raise exc.under(f"models[{slot}]") from None

    # --- the law --------------------------------------------------------------------------
    def compute(self, s: TaskSpaceState, memory: np.ndarray,
                learned: np.ndarray) -> tuple[LawOutput, np.ndarray, np.ndarray]:
        """`eq:final_control_eq` with `eq:kp_update` and `eq:logistic_func` for one tick: the
        compiled halves around the forward model's update and prediction."""
        mode = int(round(float(s.inputs.get("mode", _UNCONNECTED)[0])))
        hold_max = float(s.inputs.get("force_max_stiffness", _UNCONNECTED)[0]) > 0.5
        S, same_mode, error, lam, kp, kd = _model_error_and_stiffness(
            memory, self._memory_at, mode, hold_max, s.tool_velocity, s.measured_force, s.measured_torque,
            self.stiffness_free, self._stiffness_span, self.stiffness_max, self.logistic_rate, self.error_midpoint,
            s.inertia, self._inertia_cache_at, float(self.damping_ratio), self.damping == "critical")
        if not kd.shape[0]:          # the paper's rule, or Λ moved beyond the cached Λ^½
            kd = (np.diag(np.sqrt(kp / 4.0)) if self.damping == "paper"
                  else self.recached_damping(s.inertia, kp, memory))
        kd = self.with_force_damping(kd, s.force_axes)
        D_pred = self._learn_and_predict(mode, learned, memory[self._S_prev] if same_mode else None, S[2:], S)
        has_D_pred = D_pred is not None
        wrench, u_ff, force_error, w_pred = _avic_output(
            memory, self._memory_at, S, mode, lam, D_pred if has_D_pred else _NO_PREDICTION, has_D_pred,
            self.feedforward_direction == "motion", kp, kd, s.pose_error,
            s.velocity_error, s.measured_force, s.measured_torque, s.force_target, s.force_axes,
            s.desired_velocity, s.dt, self.force_p_gain, self.force_i_gain, self._integral_bound)
        return LawOutput(wrench=wrench, stiffness=kp, force_error=force_error, feed_forward=u_ff, extras={
            "lambda": np.array([lam]), "predicted_wrench": w_pred,
            "prediction_error": np.array([min(error, 1e6)])}), memory, learned


class FixedGMMLaw(AVICLaw):
    """The `fixed_gmm` baseline: AVIC's law with a batch-fitted forward model that never learns.

    `fixed_model` (a parameter) is mode 0's model; other modes, or none given: no prediction.
    Nothing is learned (LEARNED is empty).
    """

    def __init__(self, *args, fixed_model: FixedForwardModel | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.fixed_model = fixed_model
        self.LEARNED = EMPTY

    @classmethod
    def from_params(cls, params: FixedGMMParams, gains: SharedGains,
                    fixed_model: FixedForwardModel | None = None) -> FixedGMMLaw:
        """The `fixed_gmm` law of its section, the shared gains and the model fitted on `params.log`
        (by `law_factory`, which reads it)."""
        return cls(gains.stiffness_free, gains.stiffness_max, fixed_model=fixed_model,
                   **cls._law_arguments(params, gains))

    def model(self, mode: int, learned: np.ndarray) -> FixedForwardModel | None:
        self._slot(mode)
        return self.fixed_model if mode == 0 else None

    def models(self, learned: np.ndarray) -> dict[int, FixedForwardModel]:
        return {} if self.fixed_model is None else {0: self.fixed_model}

    def _learn_and_predict(self, mode: int, learned: np.ndarray, S_prev: np.ndarray | None, D: np.ndarray,
                           S: np.ndarray) -> np.ndarray | None:
        model = self.model(mode, learned)
        return None if model is None else model.predict(S)

    def import_learned_state(self, state: dict) -> np.ndarray:
        """Nothing to learn; today's files hold the fixed model, which is the scenario's parameter."""
        if any(d.get("kind") != "fixed" for d in state.get("models", {}).values()):
            raise ValueError("learned state: the fixed_gmm law learns no forward model")
        return self.initial_learned()
