"""The forward model of a contact mode (no Drake import).

The paper's state space (right before `eq:final_control_eq`):
S_t = [‖v_lin‖, ‖v_rot‖, ‖F‖, ‖τ‖] and D_t = [‖F‖, ‖τ‖]; a mixture model is fitted over
X_t = [S_{t−1}, D_t], and Gaussian mixture regression gives f_fm: S_t ↦ D_{t+1}
(`eq:w1-fmodel_function`). Features are divided by `FEATURE_SCALE` before they reach
the mixture, so that one isotropic initial covariance suits all of them.
"""
from __future__ import annotations

from dataclasses import asdict

import numpy as np
from numba import njit
from sklearn.mixture import GaussianMixture

from drake_avic.core.estimators.igmm import (UNFITTED, IGMMParams, IncrementalGMM, RowParams, finish_state_row,
                                             learn_state_row, regress_state_row, state_size, step_kernel_args,
                                             upgrade_state)
from drake_avic.core.estimators.igmm_kernels import learn_and_regress_step
from drake_avic.core.vec3 import norm3_at

#: Typical magnitudes: m/s, rad/s, N, N·m (S), then N, N·m (D).
FEATURE_SCALE = np.array([0.05, 0.05, 2.0, 0.2, 2.0, 0.2])
N_INPUTS = 4
_INV_SCALE = 1.0 / FEATURE_SCALE
_INV_SCALE_S, _SCALE_D = _INV_SCALE[:N_INPUTS], FEATURE_SCALE[N_INPUTS:]
_DEFAULT_PARAMS = {"n_inputs": N_INPUTS, **asdict(IGMMParams())}   # asdict costs 15 µs a tick


def state_features(linear_velocity: np.ndarray, angular_velocity: np.ndarray, force: np.ndarray,
                   torque: np.ndarray) -> np.ndarray:
    """S = [‖v_lin‖, ‖v_rot‖, ‖F‖, ‖τ‖] of logged rows (one sample on the tick: `tick_features`)."""
    return np.stack([np.linalg.norm(linear_velocity, axis=-1), np.linalg.norm(angular_velocity, axis=-1),
                     np.linalg.norm(force, axis=-1), np.linalg.norm(torque, axis=-1)], axis=-1)


@njit(cache=True)
def tick_features(tool_velocity: np.ndarray, force: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """`state_features` of one sample, V = [v_lin, v_rot] (compiled for the control tick; bit for
    bit numpy's norms)."""
    return np.array([norm3_at(tool_velocity, 0), norm3_at(tool_velocity, 3), norm3_at(force, 0),
                     norm3_at(torque, 0)])


def training_rows(S: np.ndarray) -> np.ndarray:
    """X_t = [S_{t−1}, D_t] for a sequence of states S (n, 4): (n − 1, 6), unscaled."""
    return np.hstack([S[:-1], S[1:, 2:]])


class IncrementalForwardModel:
    """f_fm learned online: `update(S_prev, D)` then `predict(S)` (IGMM + GMR).

    `igmm_params` are IncrementalGMM's, over the defaults of `IGMMParams`. With `buffer`
    (`state_size(**igmm_params)` doubles) the model's state is that vector, updated in place
    (zeros: nothing learned yet).
    """

    def __init__(self, buffer: np.ndarray | None = None, **igmm_params) -> None:
        params = {**_DEFAULT_PARAMS, **igmm_params}
        if buffer is None:
            self.gmm = IncrementalGMM(**params)
        else:
            self.gmm = IncrementalGMM.from_state(params, buffer, N_INPUTS + 2)

    @classmethod
    def state_size(cls, **igmm_params) -> int:
        """Doubles in the state of a model with these IGMM parameters."""
        params = {**_DEFAULT_PARAMS, **igmm_params}
        return state_size(N_INPUTS + 2, N_INPUTS, params["max_components"])

    @classmethod
    def upgrade_state(cls, vector: np.ndarray, **igmm_params) -> np.ndarray:
        """A state saved before the IGMM kept its running spread, at today's size (`igmm.upgrade_state`)."""
        params = {**_DEFAULT_PARAMS, **igmm_params}
        return upgrade_state(vector, N_INPUTS + 2, N_INPUTS, params["max_components"])

    def update(self, S_prev: np.ndarray, D: np.ndarray) -> None:
        self.gmm.partial_fit(_scaled_row(S_prev, D))

    def predict(self, S: np.ndarray) -> np.ndarray | None:
        """D̂_{t+1} (2) for S_t, or None before the first update."""
        if getattr(self.gmm, "n_components_", 0) == 0:
            return None
        return self.gmm.predict(S * _INV_SCALE[:N_INPUTS]) * FEATURE_SCALE[N_INPUTS:]

    @property
    def n_components(self) -> int:
        return int(getattr(self.gmm, "n_components_", 0))

    def to_dict(self) -> dict:
        return {"kind": "incremental", "gmm": self.gmm.to_dict() if self.n_components else None}

    @classmethod
    def from_dict(cls, d: dict, buffer: np.ndarray | None = None, **igmm_params) -> "IncrementalForwardModel":
        """The model `to_dict` wrote (in `buffer` if given, whose size follows `igmm_params`)."""
        model = cls(buffer, **igmm_params)
        if d.get("gmm"):
            model.gmm = IncrementalGMM.from_dict(d["gmm"], buffer)
        return model


def _scaled_row(S_prev: np.ndarray, D: np.ndarray) -> np.ndarray:
    x = np.empty(6)
    x[:N_INPUTS], x[N_INPUTS:] = S_prev, D
    return x * _INV_SCALE


@njit(cache=True)
def _tick_step(state: np.ndarray, starts: np.ndarray, S_prev: np.ndarray, D: np.ndarray, S: np.ndarray,
               K, ns, exact, floor, gamma_min, decay, refresh_every, v_min, sp_min, split_every) -> tuple:
    """The tick's model step, compiled with its scaling (`_scaled_row`'s products): the row
    [S_prev, D] learned and D̂ for S (igmm's `learn_and_regress_step`, D̂ scaled back), on a state
    with components. Returns (status, D̂, x, s, bad): status UNFITTED when there is none yet
    (nothing done), else the step's (0: D̂ is the prediction; else `finish_state_row` is due)."""
    x, s, out = np.empty(6), np.empty(N_INPUTS), np.empty(2)
    for i in range(N_INPUTS):
        x[i], s[i] = S_prev[i] * _INV_SCALE[i], S[i] * _INV_SCALE[i]
    for i in range(2):
        x[N_INPUTS + i] = D[i] * _INV_SCALE[N_INPUTS + i]
    k = int(state[1])
    bad = np.zeros(k, dtype=np.bool_)
    if not state[0] or k == 0:
        return UNFITTED, out, x, s, bad
    status = learn_and_regress_step(state, starts, x, bad, s, out, K, ns, exact, floor, gamma_min, decay,
                                    refresh_every, v_min, sp_min, split_every)
    if status == 0:
        for i in range(2):
            out[i] *= _SCALE_D[i]
    return status, out, x, s, bad


class ForwardModelState:
    """`IncrementalForwardModel`'s update and prediction on a state vector, for the control tick:
    no model object is bound (it costs more than the compiled update), nothing is checked (the
    host's features are finite). Built once per law from the IGMM parameters."""

    def __init__(self, **igmm_params) -> None:
        self.params = {**_DEFAULT_PARAMS, **igmm_params}
        self.row = RowParams.of(IncrementalGMM(**self.params), n_features=N_INPUTS + 2)
        self._starts, self._step = step_kernel_args(self.row)

    def update(self, state: np.ndarray, S_prev: np.ndarray, D: np.ndarray) -> None:
        """`IncrementalForwardModel.update` of the model whose state is `state` (in place)."""
        learn_state_row(state, self.row, self.params, _scaled_row(S_prev, D))

    def learn_and_predict(self, state: np.ndarray, S_prev: np.ndarray, D: np.ndarray,
                          S: np.ndarray) -> np.ndarray | None:
        """`update(state, S_prev, D)` then `predict(state, S)`, in one compiled call on most ticks."""
        status, y, x, s, bad = _tick_step(state, self._starts, S_prev, D, S, *self._step)
        if status == 0:
            return y
        y = finish_state_row(state, self.row, self.params, x, s, status, bad)
        return None if y is None else y * _SCALE_D

    def predict(self, state: np.ndarray, S: np.ndarray) -> np.ndarray | None:
        """`IncrementalForwardModel.predict` of the model whose state is `state`."""
        y = regress_state_row(state, self.row, S * _INV_SCALE_S)
        return None if y is None else y * _SCALE_D


def gmr_predict(weights: np.ndarray, means: np.ndarray, covariances: np.ndarray, n_inputs: int,
                S: np.ndarray) -> np.ndarray:
    """Gaussian mixture regression E[D | S] for full-covariance mixture parameters."""
    S = np.atleast_2d(S)
    mu_s, mu_d = means[:, :n_inputs], means[:, n_inputs:]
    c_ss, c_ds = covariances[:, :n_inputs, :n_inputs], covariances[:, n_inputs:, :n_inputs]
    inv = np.linalg.inv(c_ss)
    diff = S[:, None, :] - mu_s[None]                                       # (n, K, ni)
    d2 = np.einsum("nki,kij,nkj->nk", diff, inv, diff)
    logdet = np.linalg.slogdet(c_ss)[1]
    logh = np.log(weights)[None] - 0.5 * (d2 + logdet[None])
    h = np.exp(logh - logh.max(axis=1, keepdims=True))
    h /= h.sum(axis=1, keepdims=True)
    cond = mu_d[None] + np.einsum("kij,kjl,nkl->nki", c_ds, inv, diff)      # (n, K, no)
    return np.einsum("nk,nki->ni", h, cond)


class FixedForwardModel:
    """The `fixed_gmm` baseline's model: scikit-learn's batch EM on a training run, never updated."""

    def __init__(self, weights=None, means=None, covariances=None) -> None:
        self.weights = None if weights is None else np.asarray(weights, dtype=float)
        self.means = None if means is None else np.asarray(means, dtype=float)
        self.covariances = None if covariances is None else np.asarray(covariances, dtype=float)

    @classmethod
    def fit(cls, X: np.ndarray, n_components: int = 5, seed: int = 0) -> "FixedForwardModel":
        """Fit on unscaled rows X_t = [S_{t−1}, D_t] (see `training_rows`)."""
        gm = GaussianMixture(n_components=n_components, covariance_type="full", reg_covar=1e-4,
                             random_state=seed).fit(X / FEATURE_SCALE)
        return cls(gm.weights_, gm.means_, gm.covariances_)

    def update(self, S_prev: np.ndarray, D: np.ndarray) -> None:
        """Fixed: learns nothing online."""

    def predict(self, S: np.ndarray) -> np.ndarray | None:
        if self.weights is None:
            return None
        return gmr_predict(self.weights, self.means, self.covariances, N_INPUTS,
                           S / FEATURE_SCALE[:N_INPUTS])[0] * FEATURE_SCALE[N_INPUTS:]

    @property
    def n_components(self) -> int:
        return 0 if self.weights is None else len(self.weights)

    def to_dict(self) -> dict:
        if self.weights is None:
            return {"kind": "fixed", "gmm": None}
        return {"kind": "fixed", "gmm": {"weights": self.weights.tolist(), "means": self.means.tolist(),
                                         "covariances": self.covariances.tolist()}}

    @classmethod
    def from_dict(cls, d: dict) -> "FixedForwardModel":
        return cls(**d["gmm"]) if d.get("gmm") else cls()
