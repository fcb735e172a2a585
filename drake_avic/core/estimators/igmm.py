"""Incremental Gaussian mixture model with Gaussian mixture regression (no Drake import).

The forward model of a contact mode (paper, Section "Control Strategy and
Learning Dynamics in a Mode") is a GMM over rows X_t = [S_{t-1}, D_t], updated
one sample at a time with the IGMM of Engel & Heinen (2010), "Incremental
learning of multivariate Gaussian mixture models" (SBIA 2010), and queried with
Gaussian mixture regression, f_fm: S_t -> E[D_{t+1} | S_t]
(`eq:w1-fmodel_function`).

Algorithm, per row x (D = n_features):

* Novelty. d2_j = (x - mu_j)^T C_j^-1 (x - mu_j). x is novel for component j
  when d2_j > chi2.ppf(1 - novelty_p, D). If x is novel for every component
  (or there is none), a component is created: mu = x, C = diag(s^2) with
  s = max(initial_std, SPREAD_FRACTION x sigma) per feature, sigma the running
  standard deviation of all the rows seen (Welford, updated on every row), so
  that a new component is scale-aware once the data's spread exceeds what
  initial_std assumed; sp = 1, v = 1; priors are p(j) = sp_j / sum(sp).
* Every existing component is updated (a novel row's before its own component is
  created), unless x lies beyond TAIL_FACTOR (igmm_kernels, 2) novelty thresholds of
  all of them: p(j|x) ∝ N(x; mu_j, C_j) p(j)
  (log space, real log-determinant), v_j += 1, sp_j += p(j|x),
  e_j = x - mu_j, w_j = p(j|x) / sp_j, dmu_j = w_j e_j, mu_j += dmu_j,
  and the covariance update below; then p(j) = sp_j / sum(sp).
  Engel & Heinen update only when x is not novel; the novelty test then cuts every
  component's tails off, its covariance shrinks and more rows turn novel (on `regimes6d`
  4-6 % of the rows after the first 1000, each creating a component pruned five rows
  later; 1.4-2.5 % with the update). A row just past the threshold is a component's
  tail; one far past it is a new regime, which would drag the components it does not
  belong to (AVIC's tracking at an unseen wall friction, H3: 3.8 mm with every novel
  row updating, 2.8 with the gate, 3.2 without the update).
* Forgetting: after every row each sp_j is multiplied by 1 - 1/forgetting_rows, so that
  w_j stays above about p(j|x)/forgetting_rows: a component keeps following its rows rather
  than freezing where its first ones put it (the priors are unchanged by a common factor).
* Splitting. A component is a local linear model of D given S (GMR); where the true map
  bends inside it, its residual e = D - mu_D - C_DS C_SS^-1 (S - mu_S) correlates with the
  squared standardised inputs q_i = (S_i - mu_Si)^2 / C_ii - 1, which have mean 0. Over each
  window of `split_every` rows every component sums, with its posterior r, the terms r,
  r^2, r e_o^2 and r e_o q_i (rows novel for all count too); at the end of the window the
  statistic t_oi = |mean(e_o q_i)| / (std(e_o) sqrt(2 / n_eff)) (n_eff = (sum r)^2 / sum r^2,
  2 the variance of q_i for Gaussian inputs) of a component with sum r and n_eff >= 30 is
  its evidence of curvature. The one with the largest t above `split_threshold` is split,
  if there is room, into two children at mu +- delta, delta = 0.8 C[:, i] / sqrt(C_ii) (the
  regression direction of input i), each with C - delta delta^T and half the sp.
  Without forgetting the children would hardly move from where the split put them.
* Pruning: components with v_j > v_min and sp_j < sp_min are removed.
* Cap: when creating a component would exceed `max_components`, the existing
  component with the smallest sp (the least evidence) is *replaced* by the new
  one (no merging: a merge would need a moment-matching step whose result the
  novelty test may immediately contradict; replacing keeps established
  components and lets outliers churn among themselves).

Covariance update (`covariance_update`). Engel & Heinen print::

    C_j <- (1 - w) C_j + w e*e*^T - dmu dmu^T,   e* = x - mu_j(new).

Since e* = (1 - w) e and dmu = w e, that is (1 - w) C + c e e^T with
c = w (1 - 3w + w^2), which is *negative* for w > 0.382 (w reaches 1/2 on
the second sample of a fresh component: C <- C/2 - e e^T/8, indefinite as soon
as d2 > 4). The recursive weighted covariance the update is meant to be is::

    C_j <- (1 - w) C_j + w e e^T - dmu dmu^T = (1 - w) C_j + w (1 - w) e e^T

(e = x - mu_j(old)), which differs from the printed form by w^2 (2 - w) e e^T,
is exact (one component fed n samples with p(j|x) = 1 gives the sample mean
and C0/n + the biased sample covariance), and keeps C positive definite.
`covariance_update="exact"` (default) uses it; `"engel_heinen"` uses the
printed form, with the repair below catching the indefinite cases.

Either way the update is ONE rank-one update of a scaled matrix,
C_new = (1 - w)(C + a e e^T), a = c / (1 - w), so the caches follow by
Sherman-Morrison and the matrix determinant lemma with u = C^-1 e and
d2 = e^T u already computed by the novelty test::

    C_new^-1 = (C^-1 - a/(1 + a d2) u u^T) / (1 - w),
    log det C_new = log det C + D log(1 - w) + log(1 + a d2);

the input block C_SS is updated the same way with e_S, and the regression
matrix C_DS C_SS^-1 is re-multiplied (one small batched matmul).

Positive definiteness. Work in feature-normalised coordinates
C~ = diag(1/initial_std) C diag(1/initial_std) (a new component has C~ = I).
The floor is lambda_min(C~) >= covariance_floor, i.e. relative to the
initial variance of each feature. A lower bound of lambda_min(C~) is carried
per component (Weyl: lb <- (1 - w) lb + min(c, 0) |e~|^2, O(K)). When the bound
falls below the floor, when a Sherman-Morrison denominator 1 + a d2 drops
below 1e-8 (only possible for the printed form) or when a log-determinant
is not finite, that component's caches are recomputed from scratch: C is
symmetrised, eigendecomposed in normalised coordinates, eigenvalues below the
floor are reset to 2 x covariance_floor (hysteresis, so that a persistent
collapse -- the same row repeated forever, where C shrinks like C0/n --
triggers the eigendecomposition once per ~ln(2)/w updates, not every update),
and C^-1, log det C, C_SS^-1, log det C_SS and C_DS C_SS^-1 are rebuilt. All
caches are also rebuilt every `_REFRESH_EVERY` updates to stop round-off
drift of the rank-one updates. The rank-one updates themselves keep C and
C^-1 exactly symmetric (outer products of a vector with itself).

Default `initial_std` (None): 0.1 x max(max_n |X[n, i]| over the first batch
passed to `fit`/`partial_fit`, 1) per feature i -- a tenth of the feature's
magnitude, at least 0.1. With one-row `partial_fit` calls that is the first
row. It is stored as `initial_std_`. Pass `initial_std` explicitly whenever the
feature scales are known (they usually are: N, N m, m/s, rad/s). Either way it
is a lower bound of a new component's std (above) and the unit of the floor.

Accuracy (benchmarks/bench_igmm_accuracy.py, tests/unit/test_igmm_accuracy.py).
Against scikit-learn's batch EM on the same 6000 rows (BIC's component count),
scored on fresh rows, seeds 0-8, constructor defaults: on the forward model's features
the log-likelihood is 0.01-0.16 nats/sample below EM's and the GMR RMSE 1.00-1.02 x EM's;
on a stream of three nonlinear regimes with features of different magnitudes, -0.01-0.38
nats (median 0.23) and 0.88-1.27 x (0.33-0.65 and 0.87-1.26 x when novel rows updated
nothing). Before forgetting and splitting: 0.73-1.49 nats and 1.05-1.58 x with 4-8
components against BIC's 10-12 (more components from a looser novelty test are worse:
they are created at noise).

State. Everything the model learns and caches is one flat float vector of
`state_size(n_features, n_inputs, max_components)` doubles (layout
`state_layout`): a header (counts, the novelty threshold, initial_std_ and its
derived constants), `max_components` slots per component array, the active
components first, and last the running mean and sum of squared deviations of the
rows (`data_mean`, `data_m2`; a state saved before they were kept is the rest of
the vector, and `upgrade_state` completes it with the mixture's moments).
`IncrementalGMM.from_state(params, buffer, n_features)` binds
a model to an external buffer (a Drake discrete state group): `partial_fit`
then updates it in place and the trailing-underscore attributes are views of
its active rows. A model that is not bound owns its buffer.
"""
from __future__ import annotations

import functools
import numbers
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2
from sklearn.base import BaseEstimator
from sklearn.exceptions import NotFittedError

from drake_avic.core.estimators.igmm_kernels import (BAD, FLAT_PARTS, NOVEL, PRUNE, REFRESH, SPLIT, finish_row,
                                                     learn_and_regress_step, learn_row_step, regress_row_flat,
                                                     track_spread)
from drake_avic.core.estimators.learned_fields import count, flag, non_negative
from drake_avic.core.layout import Layout

_LOG_2PI = float(np.log(2.0 * np.pi))
_GAMMA_MIN = 1e-8          # smallest acceptable Sherman-Morrison denominator 1 + a d2
_FLOOR_HYSTERESIS = 2.0    # eigenvalues below the floor are reset to this x floor
_REFRESH_EVERY = 2000      # updates between full cache rebuilds (round-off control)
SPREAD_FRACTION = 0.3      # a new component's std: at least this x the data's running std

#: Per-component arrays of the state, in the order `_remove` compacts them.
_SPLIT_STATS = ("split_r", "split_r2", "split_e2", "split_eq")     # a window's sums, per component
_COMPONENT_PARTS = ("sp", "v", "weights", "log_weights", "logdet", "logdet_ss", "lam_lb",
                    "means", "covariances", "precisions", "prec_ss", "reg") + _SPLIT_STATS
_BOUND_PARTS = ("initial_std", "inv_std", "std_outer", "data_mean", "data_m2", "split_rows") + _COMPONENT_PARTS
_SPREAD_PARTS = 2          # data_mean and data_m2 (n_features each), before the split statistics
_SPLIT_SHIFT = 0.8         # a split's children sit this many stds apart from the parent's mean, each way
_SPLIT_MIN_SUPPORT = 30.0  # posterior mass and effective rows a component needs in a window to be tested


@functools.lru_cache(maxsize=None)
def state_layout(n_features: int, n_inputs: int, max_components: int) -> Layout:
    """The named parts of an IGMM's state vector (see the module docstring)."""
    d, ns, k = int(n_features), int(n_inputs), int(max_components)
    return Layout({
        "initialized": 1, "n_components": 1, "n_samples_seen": 1, "updates_since_refresh": 1,
        "novelty_threshold": 1, "init_logdet": 1, "init_logdet_ss": 1,
        "initial_std": d, "inv_std": d, "std_outer": (d, d),
        "sp": k, "v": k, "weights": k, "log_weights": k, "logdet": k, "logdet_ss": k, "lam_lb": k,
        "means": (k, d), "covariances": (k, d, d), "precisions": (k, d, d), "prec_ss": (k, ns, ns),
        "reg": (k, d - ns, ns), "data_mean": d, "data_m2": d,
        "split_r": k, "split_r2": k, "split_e2": (k, d - ns), "split_eq": (k, d - ns, ns), "split_rows": 1})


@functools.lru_cache(maxsize=None)
def _flat_starts(n_features: int, n_inputs: int, max_components: int) -> np.ndarray:
    """Where each of the kernels' `FLAT_PARTS` begins in the state vector."""
    slices = state_layout(n_features, n_inputs, max_components).slices
    starts = np.array([slices[name].start for name in FLAT_PARTS], dtype=np.int64)
    starts.flags.writeable = False
    return starts


def state_size(n_features: int, n_inputs: int, max_components: int) -> int:
    """Doubles in the state of an IGMM over `n_features` columns with a cap of `max_components`."""
    return state_layout(n_features, n_inputs, max_components).size


@functools.lru_cache(maxsize=None)
def _novelty_threshold(novelty_p: float, n_features: int) -> float:
    return float(chi2.ppf(1.0 - novelty_p, n_features))


@dataclass
class IGMMParams:
    """The hyper-parameters of IncrementalGMM and their defaults (`controller.igmm` of a scenario).

    `initial_std` is the forward model's (its features are scaled by forward_model.FEATURE_SCALE);
    IncrementalGMM's own default is None (a tenth of the first batch's magnitude).
    """

    novelty_p: float = 0.001        # chi-square tail probability of the novelty test
    initial_std: float = 0.5        # of a new component, in scaled units
    v_min: float = 5.0              # prune components older than v_min updates ...
    sp_min: float = 2.5             # ... whose accumulated posterior is below sp_min
    max_components: int = 12
    forgetting_rows: float = 1000.0  # sp decays by 1 - 1/forgetting_rows a row (0: never)
    split_every: int = 150          # rows between split tests (0: no splitting) ...
    split_threshold: float = 2.5    # ... where a curvature statistic above this splits a component


@dataclass(frozen=True)
class RowParams:
    """What one row's update or query needs of a model: its shape and hyper-parameters."""

    n_features: int
    n_inputs: int
    max_components: int
    exact: bool                 # covariance_update == "exact"
    covariance_floor: float
    v_min: float
    sp_min: float
    decay: float                # of sp per row: 1 - 1/forgetting_rows (1: none)
    split_every: int

    @classmethod
    def of(cls, model: "IncrementalGMM", n_features: int | None = None) -> "RowParams":
        """A bound model's (or, with `n_features`, any model's)."""
        return cls(int(model._d if n_features is None else n_features), int(model.n_inputs),
                   int(model.max_components), model.covariance_update == "exact", float(model.covariance_floor),
                   float(model.v_min), float(model.sp_min), _decay(model.forgetting_rows), int(model.split_every))


def _decay(forgetting_rows: float) -> float:
    return 1.0 - 1.0 / float(forgetting_rows) if forgetting_rows else 1.0


def learn_state_row(buffer: np.ndarray, row: RowParams, params: dict, x: np.ndarray) -> None:
    """`partial_fit` of one finite row x into the state `buffer` of a model with `params`
    (and `row`, their `RowParams`), unchecked. The control tick's update: the compiled kernel on
    the buffer, a model bound to it only for the rare steps (the first row, a new component, a
    cache rebuild, pruning), since binding one costs more than the kernel."""
    def model() -> "IncrementalGMM":
        return IncrementalGMM.from_state(params, buffer, row.n_features)

    if not buffer[0]:
        model().partial_fit(x)
    else:
        _learn_row(buffer, row, x, model)


def regress_state_row(buffer: np.ndarray, row: RowParams, s: np.ndarray) -> np.ndarray | None:
    """`predict` of one finite input row s from the state `buffer`, unchecked (None: no component)."""
    k = int(buffer[1])
    if not buffer[0] or k == 0:
        return None
    out = np.empty(row.n_features - row.n_inputs)
    regress_row_flat(buffer, _flat_starts(row.n_features, row.n_inputs, row.max_components),
                     row.max_components, row.n_features, s, k, out)
    return out


#: `finish_state_row`'s status for a state without components (the compiled step was not taken).
UNFITTED = -1


def learn_and_regress_state_row(buffer: np.ndarray, row: RowParams, params: dict, x: np.ndarray,
                                s: np.ndarray) -> np.ndarray | None:
    """`learn_state_row` of x, then `regress_state_row` of s: one compiled call unless a rare step
    is due."""
    k = int(buffer[1])
    if not buffer[0] or k == 0:
        return finish_state_row(buffer, row, params, x, s, UNFITTED, None)
    bad, out = np.zeros(k, dtype=np.bool_), np.empty(row.n_features - row.n_inputs)
    starts, step = step_kernel_args(row)
    status = learn_and_regress_step(buffer, starts, x, bad, s, out, *step)
    return out if status == 0 else finish_state_row(buffer, row, params, x, s, status, bad)


def step_kernel_args(row: RowParams) -> tuple[np.ndarray, tuple]:
    """What `learn_and_regress_step` takes besides the row: where the state's parts begin and the
    hyper-parameters, for a caller that compiles its own step around it."""
    return _flat_starts(row.n_features, row.n_inputs, row.max_components), _step_params(row)


def finish_state_row(buffer: np.ndarray, row: RowParams, params: dict, x: np.ndarray, s: np.ndarray, status: int,
                     bad: np.ndarray | None) -> np.ndarray | None:
    """What the compiled step left of x, then `regress_state_row` of s: with `status` UNFITTED
    (the state has no component, the step was not taken) x is learned by `learn_state_row`;
    else `learn_and_regress_step` returned these flags and its `bad`, and a model bound to the
    state takes the rare steps."""
    if status == UNFITTED:
        learn_state_row(buffer, row, params, x)
    else:
        _rare_steps(buffer, row, x, lambda: IncrementalGMM.from_state(params, buffer, row.n_features), status, bad)
    return regress_state_row(buffer, row, s)


def _learn_row(buffer: np.ndarray, row: RowParams, x: np.ndarray, model) -> None:
    """One row into a fitted state; model() binds an IncrementalGMM to it for the rare steps."""
    k = int(buffer[1])
    if k == 0:
        buffer[2] += 1.0
        bound = model()
        track_spread(x, buffer[2], bound._all_data_mean, bound._all_data_m2)
        bound._create(x)
        return
    bad = np.zeros(k, dtype=np.bool_)
    status = learn_row_step(buffer, _flat_starts(row.n_features, row.n_inputs, row.max_components), x, bad,
                            *_step_params(row))
    if status:
        _rare_steps(buffer, row, x, model, status, bad)


def _step_params(row: RowParams) -> tuple:
    """`learn_row_step`'s hyper-parameters for `row`, in its order."""
    return (row.max_components, row.n_inputs, row.exact, row.covariance_floor, _GAMMA_MIN, row.decay, _REFRESH_EVERY,
            row.v_min, row.sp_min, row.split_every)


def _rare_steps(buffer: np.ndarray, row: RowParams, x: np.ndarray, model, status: int, bad: np.ndarray) -> None:
    """What `learn_row_step` left to a bound model (its flags `status`), in order."""
    if status & (NOVEL | REFRESH | BAD):
        bound = model()
        if status & REFRESH:
            bound._recompute(np.arange(int(buffer[1])))
            buffer[3] = 0.0
        elif status & BAD:
            bound._recompute(np.flatnonzero(bad))
        if status & NOVEL:
            bound._create(x)
        status = finish_row(buffer, _flat_starts(row.n_features, row.n_inputs, row.max_components),
                            row.v_min, row.sp_min, row.split_every)
    if status & PRUNE:
        slices = state_layout(row.n_features, row.n_inputs, row.max_components).slices
        k = int(buffer[1])
        prune = (buffer[slices["v"]][:k] > row.v_min) & (buffer[slices["sp"]][:k] < row.sp_min)
        model()._remove(np.flatnonzero(prune))
    if status & SPLIT:
        model()._split_test()


class IncrementalGMM(BaseEstimator):
    """Engel & Heinen (2010) incremental GMM with Gaussian mixture regression.

    Parameters
    ----------
    n_inputs : int
        Number of leading columns that are the inputs S; the remaining columns
        are the outputs D (rows are X_t = [S_{t-1}, D_t]).
    novelty_p : float
        Tail probability of the chi-square novelty test (D degrees of freedom).
    initial_std : None, float or array of shape (n_features,)
        Standard deviation of a new component (C = diag(initial_std^2)); also
        the unit of the covariance floor. None: see the module docstring.
    v_min, sp_min : float
        Components with age v > v_min and accumulated posterior sp < sp_min are
        removed.
    max_components : int
        Cap on the number of components (the smallest-sp one is replaced).
    covariance_floor : float
        Floor on the eigenvalues of the covariance in initial_std units.
    covariance_update : {"exact", "engel_heinen"}
        Covariance recursion (see the module docstring).
    forgetting_rows : float
        Every row multiplies every sp by 1 - 1/forgetting_rows (0: no forgetting), so that a
        component's learning rate stays above about 1/forgetting_rows and it can still move.
    split_every, split_threshold : int, float
        Every `split_every` rows (0: never) the component whose linear regression misses a
        curvature the most (the statistic in the module docstring) is split in two, when that
        statistic exceeds `split_threshold` and there is room below `max_components`.

    Attributes
    ----------
    weights_ (K,), means_ (K, D), covariances_ (K, D, D), precisions_ (K, D, D),
    n_components_, sp_ (K,), v_ (K,), n_samples_seen_, initial_std_ (D,),
    n_features_in_, n_outputs_, novelty_threshold_, state_ (the whole state vector).
    """

    def __init__(self, n_inputs, novelty_p=IGMMParams.novelty_p, initial_std=None, v_min=IGMMParams.v_min,
                 sp_min=IGMMParams.sp_min, max_components=IGMMParams.max_components, covariance_floor=1e-6,
                 covariance_update="exact", forgetting_rows=IGMMParams.forgetting_rows,
                 split_every=IGMMParams.split_every, split_threshold=IGMMParams.split_threshold):
        self.n_inputs = n_inputs
        self.novelty_p = novelty_p
        self.initial_std = initial_std
        self.v_min = v_min
        self.sp_min = sp_min
        self.max_components = max_components
        self.covariance_floor = covariance_floor
        self.covariance_update = covariance_update
        self.forgetting_rows = forgetting_rows
        self.split_every = split_every
        self.split_threshold = split_threshold

    # ------------------------------------------------------------------ state
    @classmethod
    def from_state(cls, params: dict, buffer: np.ndarray, n_features: int) -> "IncrementalGMM":
        """A model with `params` whose state is `buffer` (updated in place; zeros: not fitted)."""
        model = cls(**params)
        model._bind(buffer, int(n_features))
        return model

    def _bind(self, buffer: np.ndarray, n_features: int) -> None:
        layout = state_layout(n_features, self.n_inputs, self.max_components)
        if buffer.shape != (layout.size,) or buffer.dtype != np.float64:
            raise ValueError(f"IncrementalGMM state: expected {layout.size} doubles, got {buffer.shape}")
        if "_layout" in vars(self):                       # forget the views of the buffer bound before
            for name in [key for key in vars(self) if key.startswith("_all_")]:
                del vars(self)[name]
        self._buf, self._d, self._layout = buffer, n_features, layout
        self._starts = _flat_starts(n_features, self.n_inputs, self.max_components)
        self._hdr = buffer[:7]              # initialized .. init_logdet_ss, in the layout's order
        if self._hdr[0]:
            self.n_features_in_ = n_features
            self.n_outputs_ = n_features - int(self.n_inputs)

    def __getstate__(self) -> dict:
        # pickle / deepcopy: the buffer, without the views of it (they would become copies)
        state = dict(super().__getstate__())
        for name in [key for key in state if key.startswith("_all_") or key in ("_hdr", "_layout", "_starts")]:
            del state[name]
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        buf, d = state.pop("_buf", None), state.pop("_d", None)
        super().__setstate__(state)
        if buf is not None:
            self._bind(buf, d)

    def __getattr__(self, name: str) -> np.ndarray:
        # `_all_<part>`: the whole part of the bound buffer, made on first use (a model is
        # bound once per control tick, whose hot path reads the buffer in the kernels).
        if name.startswith("_all_") and "_layout" in vars(self) and name[5:] in _BOUND_PARTS:
            view = vars(self)[name] = self._layout.view(self._buf, name[5:])
            return view
        raise AttributeError(name)

    def _fitted(self) -> bool:
        return "_buf" in vars(self) and bool(self._hdr[0])

    def _part(self, name: str, active: bool = True) -> np.ndarray:
        """A state part: its active rows (`active`) or the whole part; unfitted: AttributeError."""
        if not self._fitted():
            raise AttributeError(name)
        part = getattr(self, "_all_" + name)
        return part[: int(self._hdr[1])] if active else part

    def _count(self, i: int, name: str) -> float:
        if not self._fitted():
            raise AttributeError(name)
        return float(self._hdr[i])

    state_ = property(lambda self: self._buf if self._fitted() else self._part("state_"))
    n_components_ = property(lambda self: int(self._count(1, "n_components_")))
    n_samples_seen_ = property(lambda self: int(self._count(2, "n_samples_seen_")))
    novelty_threshold_ = property(lambda self: self._count(4, "novelty_threshold_"))
    initial_std_ = property(lambda self: self._part("initial_std", active=False))
    weights_ = property(lambda self: self._part("weights"))
    means_ = property(lambda self: self._part("means"))
    covariances_ = property(lambda self: self._part("covariances"))
    precisions_ = property(lambda self: self._part("precisions"))
    sp_ = property(lambda self: self._part("sp"))
    v_ = property(lambda self: self._part("v"))
    _log_weights = property(lambda self: self._part("log_weights"))
    _logdet = property(lambda self: self._part("logdet"))
    _logdet_ss = property(lambda self: self._part("logdet_ss"))
    _lam_lb = property(lambda self: self._part("lam_lb"))
    _prec_ss = property(lambda self: self._part("prec_ss"))
    _reg = property(lambda self: self._part("reg"))

    # ------------------------------------------------------------------ setup
    def _check_params(self, n_features: int) -> None:
        if not isinstance(self.n_inputs, numbers.Integral) or not 1 <= self.n_inputs < n_features:
            raise ValueError(f"n_inputs must be an integer in [1, {n_features - 1}], got {self.n_inputs!r}")
        if not 0.0 < self.novelty_p < 1.0:
            raise ValueError(f"novelty_p must be in (0, 1), got {self.novelty_p!r}")
        if int(self.max_components) < 1:
            raise ValueError("max_components must be >= 1")
        if not self.covariance_floor > 0.0:
            raise ValueError("covariance_floor must be > 0")
        if self.covariance_update not in ("exact", "engel_heinen"):
            raise ValueError("covariance_update must be 'exact' or 'engel_heinen'")
        if not (self.forgetting_rows == 0 or self.forgetting_rows > 1):
            raise ValueError(f"forgetting_rows must be 0 (no forgetting) or > 1, got {self.forgetting_rows!r}")
        if not isinstance(self.split_every, numbers.Integral) or self.split_every < 0:
            raise ValueError(f"split_every must be an integer >= 0, got {self.split_every!r}")
        if not self.split_threshold > 0.0:
            raise ValueError(f"split_threshold must be > 0, got {self.split_threshold!r}")

    def _resolve_initial_std(self, X: np.ndarray) -> np.ndarray:
        d = X.shape[1]
        if self.initial_std is None:
            return 0.1 * np.maximum(np.abs(X).max(axis=0), 1.0)
        std = np.broadcast_to(np.asarray(self.initial_std, dtype=float), (d,)).copy()
        if not (np.all(np.isfinite(std)) and np.all(std > 0)):
            raise ValueError("initial_std must be finite and > 0")
        return std

    def _initialize(self, n_features: int, initial_std: np.ndarray) -> None:
        """Start an empty mixture over `n_features` columns (in the bound buffer, or a new one)."""
        self._check_params(n_features)
        ns = int(self.n_inputs)
        if "_buf" not in vars(self) or self._d != n_features:
            self._bind(np.zeros(state_size(n_features, ns, self.max_components)), n_features)
        self._buf[:] = 0.0
        std = np.asarray(initial_std, dtype=float)
        self._all_initial_std[:] = std
        self._all_inv_std[:] = 1.0 / std
        self._all_std_outer[:] = np.outer(std, std)
        self._hdr[:] = (1.0, 0.0, 0.0, 0.0, _novelty_threshold(self.novelty_p, n_features),
                        float(2.0 * np.log(std).sum()), float(2.0 * np.log(std[:ns]).sum()))
        self.n_features_in_ = n_features
        self.n_outputs_ = n_features - ns

    def _reset(self) -> None:
        """Forget what was learned (a bound buffer stays bound, zeroed)."""
        if "_buf" in vars(self):
            self._buf[:] = 0.0
        for name in ("n_features_in_", "n_outputs_"):
            vars(self).pop(name, None)

    def _check_fitted(self) -> None:
        if not self._fitted() or self._hdr[1] == 0:
            raise NotFittedError("IncrementalGMM has no component yet: call fit or partial_fit first")

    @staticmethod
    def _as_rows(X, width: int | None, what: str) -> tuple[np.ndarray, bool]:
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        if single:
            X = X[None, :]
        if X.ndim != 2:
            raise ValueError(f"{what} must be 1-D or 2-D, got shape {X.shape}")
        if width is not None and X.shape[1] != width:
            raise ValueError(f"{what} must have {width} columns, got {X.shape[1]}")
        if not np.isfinite(X).all():
            raise ValueError(f"{what} contains NaN or inf")
        return X, single

    # --------------------------------------------------------------- learning
    def fit(self, X: np.ndarray, y: None = None) -> "IncrementalGMM":
        """Forget everything, then `partial_fit(X)`."""
        self._reset()
        return self.partial_fit(X)

    def partial_fit(self, X: np.ndarray, y: None = None) -> "IncrementalGMM":
        """Process the rows of X (shape (n, D) or (D,)) in order; returns self."""
        width = self._d if "_buf" in vars(self) else None
        X, _ = self._as_rows(X, width, "X")
        if not self._fitted():
            self._initialize(X.shape[1], self._resolve_initial_std(X))
        for x in X:
            self._learn_one(x)
        return self

    def _learn_one(self, x: np.ndarray) -> None:
        _learn_row(self._buf, RowParams.of(self), x, lambda: self)

    def _create(self, x: np.ndarray) -> None:
        if self._hdr[1] >= int(self.max_components):
            self._remove(np.array([int(np.argmin(self.sp_))]))
        k, ns = int(self._hdr[1]), self.n_inputs
        std = self._creation_std()
        var = std * std
        self._all_means[k] = x
        self._all_covariances[k] = np.diag(var)
        self._all_precisions[k] = np.diag(1.0 / var)
        self._all_logdet[k] = np.log(var).sum()
        self._all_prec_ss[k] = np.diag(1.0 / var[:ns])
        self._all_logdet_ss[k] = np.log(var[:ns]).sum()
        self._all_reg[k] = 0.0
        self._all_lam_lb[k] = (var * self._all_inv_std ** 2).min()
        self._all_sp[k] = 1.0
        self._all_v[k] = 1.0
        for name in _SPLIT_STATS:
            getattr(self, "_all_" + name)[k] = 0.0
        self._hdr[1] = k + 1
        self.weights_[:] = self.sp_ / self.sp_.sum()
        self._log_weights[:] = np.log(self.weights_)

    def _split_test(self) -> None:
        """The split test over the rows since the last one, then a fresh window (module docstring)."""
        k, t_best, best = int(self._hdr[1]), float(self.split_threshold), None
        r, r2, e2 = self._all_split_r[:k], self._all_split_r2[:k], self._all_split_e2[:k]
        # Components with support in this window and a residual. Young ones are tested too:
        # their moving mean and C can read as curvature, and splitting them early measured better
        # (regimes6d: median 0.47 against 0.59 nats when a component must be two windows old).
        testable = np.flatnonzero((r >= _SPLIT_MIN_SUPPORT) & (r * r >= _SPLIT_MIN_SUPPORT * r2)
                                  & (e2 > 0).all(axis=1))
        if testable.size:
            rt = r[testable]
            sigma_e = np.sqrt(e2[testable] / rt[:, None])                         # (n, no)
            sd_of_mean = np.sqrt(2.0 * r2[testable] / (rt * rt))                  # sqrt(2 / n_eff)
            t = (np.abs(self._all_split_eq[testable] / rt[:, None, None])
                 / (sigma_e[:, :, None] * sd_of_mean[:, None, None]))             # (n, no, ns)
            j, o, i = np.unravel_index(np.argmax(t), t.shape)
            if t[j, o, i] > t_best:
                best = (int(testable[j]), int(i))
        for name in _SPLIT_STATS:
            getattr(self, "_all_" + name)[:] = 0.0
        self._all_split_rows[0] = 0.0
        if best is not None and k < int(self.max_components):
            self._split(*best)

    def _split(self, j: int, i: int) -> None:
        """Component j into two, ±_SPLIT_SHIFT stds of input i apart along its regression
        direction C[:, i] / sqrt(C_ii), each with C − δδᵀ and half the evidence."""
        k = int(self._hdr[1])
        C, mu = self.covariances_[j].copy(), self.means_[j].copy()
        delta = _SPLIT_SHIFT * C[:, i] / np.sqrt(C[i, i])
        self._create(mu + delta)                              # slot k (there is room)
        self._all_means[j] = mu - delta
        self._all_covariances[j] = self._all_covariances[k] = C - np.outer(delta, delta)
        self._all_sp[j] = self._all_sp[k] = 0.5 * self._all_sp[j]
        self._all_v[k] = self._all_v[j]
        self.weights_[:] = self.sp_ / self.sp_.sum()
        self._log_weights[:] = np.log(self.weights_)
        self._recompute(np.array([j, k]))

    def _creation_std(self) -> np.ndarray:
        """A new component's std per feature: initial_std_, or SPREAD_FRACTION x the running std of
        the rows seen so far where that is larger (scale-aware; the first rows: initial_std_)."""
        n = self._hdr[2]
        spread = np.sqrt(np.maximum(self._all_data_m2, 0.0) / max(n, 1.0))
        return np.maximum(self._all_initial_std, SPREAD_FRACTION * spread)

    def _remove(self, idx: np.ndarray) -> None:
        """Drop components `idx`; the others move up in order, the freed slots are zeroed."""
        k = int(self._hdr[1])
        keep = np.ones(k, dtype=bool)
        keep[idx] = False
        n = int(keep.sum())
        for name in _COMPONENT_PARTS:
            a = getattr(self, "_all_" + name)
            a[:n] = a[:k][keep]
            a[n:k] = 0.0
        self._hdr[1] = n
        self.weights_[:] = self.sp_ / self.sp_.sum()
        self._log_weights[:] = np.log(self.weights_)

    def _recompute(self, idx: np.ndarray) -> None:
        """Rebuild the caches of components `idx` from their covariances, flooring eigenvalues."""
        if len(idx) == 0:
            return
        ns, floor = self.n_inputs, float(self.covariance_floor)
        std_outer = self._all_std_outer
        cov = self.covariances_[idx]
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))                     # exact no-op if symmetric
        if not np.isfinite(cov).all():                                 # cannot happen; never propagate NaN
            cov = np.where(np.isfinite(cov), cov, 0.0)
        cn = cov / std_outer                                           # normalised coordinates
        lam, vec = np.linalg.eigh(cn)
        clipped = (lam < floor).any(axis=1)
        lam = np.where(lam < floor, _FLOOR_HYSTERESIS * floor, lam)
        if clipped.any():                  # rebuild C only where an eigenvalue was floored
            vc = vec[clipped]
            rebuilt = (vc * lam[clipped, None, :]) @ np.swapaxes(vc, 1, 2)
            cov[clipped] = 0.5 * (rebuilt + np.swapaxes(rebuilt, 1, 2)) * std_outer
        pn = (vec / lam[:, None, :]) @ np.swapaxes(vec, 1, 2)
        pn = 0.5 * (pn + np.swapaxes(pn, 1, 2))
        self.covariances_[idx] = cov
        self.precisions_[idx] = pn / std_outer
        self._logdet[idx] = np.log(lam).sum(axis=1) + 2.0 * np.log(self._all_initial_std).sum()
        css = cov[:, :ns, :ns]
        chol = np.linalg.cholesky(css)
        eye = np.broadcast_to(np.eye(ns), css.shape)
        linv = np.linalg.solve(chol, eye)
        pss = np.swapaxes(linv, 1, 2) @ linv
        self._prec_ss[idx] = 0.5 * (pss + np.swapaxes(pss, 1, 2))
        self._logdet_ss[idx] = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        self._reg[idx] = cov[:, ns:, :ns] @ self._prec_ss[idx]
        self._lam_lb[idx] = lam.min(axis=1)

    # -------------------------------------------------------------- inference
    def predict(self, S: np.ndarray) -> np.ndarray:
        """Gaussian mixture regression E[D | S]: (n, n_outputs), or (n_outputs,) for one row."""
        self._check_fitted()
        S, single = self._as_rows(S, self.n_inputs, "S")
        ns, k = self.n_inputs, int(self._hdr[1])
        if single:                                       # the control tick's query: compiled
            return regress_state_row(self._buf, RowParams.of(self), S[0])
        means = self._all_means[:k]
        diff = S[:, None, :] - means[None, :, :ns]                             # (n, K, ns)
        u = (self._all_prec_ss[:k][None] @ diff[..., None])[..., 0]
        d2 = (diff * u).sum(axis=2)                                              # (n, K)
        logh = self._all_log_weights[:k] - 0.5 * (self._all_logdet_ss[:k] + d2)
        h = self._normalise_log_weights(logh, d2)
        cond = means[None, :, ns:] + (self._all_reg[:k][None] @ diff[..., None])[..., 0]  # (n, K, n_out)
        out = (h[:, :, None] * cond).sum(axis=1)
        return out[0] if single else out

    @staticmethod
    def _normalise_log_weights(logh: np.ndarray, d2: np.ndarray) -> np.ndarray:
        m = logh.max(axis=1, keepdims=True)
        ok = np.isfinite(m[:, 0])
        if not ok.all():           # d2 overflowed for every component: nearest by Mahalanobis
            logh = np.where(ok[:, None], logh, -np.inf)
            nearest = np.argmin(np.where(np.isfinite(d2), d2, np.inf), axis=1)
            logh[~ok, nearest[~ok]] = 0.0
            m = logh.max(axis=1, keepdims=True)
        h = np.exp(logh - m)
        return h / h.sum(axis=1, keepdims=True)

    def score_samples(self, X: np.ndarray) -> np.ndarray:
        """Log density log p(x) of full rows: (n,)."""
        self._check_fitted()
        X, _ = self._as_rows(X, self.n_features_in_, "X")
        diff = X[:, None, :] - self.means_[None]
        u = (self.precisions_[None] @ diff[..., None])[..., 0]
        d2 = (diff * u).sum(axis=2)
        logp = self._log_weights - 0.5 * (self.n_features_in_ * _LOG_2PI + self._logdet + d2)
        m = logp.max(axis=1, keepdims=True)
        with np.errstate(invalid="ignore"):
            out = m[:, 0] + np.log(np.exp(logp - m).sum(axis=1))
        return np.where(np.isfinite(m[:, 0]), out, -np.inf)

    def score(self, X: np.ndarray, y: None = None) -> float:
        """Average log-likelihood of the rows of X."""
        return float(np.mean(self.score_samples(X)))

    # ------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """JSON-able dict: constructor parameters and learned state (no caches)."""
        params = {}
        for k, v in self.get_params().items():
            if isinstance(v, (np.ndarray, list, tuple)):
                v = np.asarray(v, dtype=float).tolist()
            elif isinstance(v, np.generic):
                v = v.item()
            params[k] = v
        d = {"class": type(self).__name__, "params": params, "state": None}
        if self._fitted():
            d["state"] = {
                "n_features_in_": int(self.n_features_in_),
                "initial_std_": self.initial_std_.tolist(),
                "means_": self.means_.tolist(),
                "covariances_": self.covariances_.tolist(),
                "sp_": self.sp_.tolist(),
                "v_": self.v_.tolist(),
                "n_samples_seen_": int(self.n_samples_seen_),
                "data_mean_": self._all_data_mean.tolist(),
                "data_m2_": self._all_data_m2.tolist(),
            }
        return d

    @classmethod
    def from_dict(cls, d: dict, buffer: np.ndarray | None = None) -> "IncrementalGMM":
        """Rebuild a model from `to_dict` output (caches recomputed from the covariances), in
        `buffer` if given (its size: `state_size`)."""
        model = cls(**d["params"])
        state = d.get("state")
        if state is None:
            if buffer is not None:
                raise ValueError("IncrementalGMM.from_dict: an unfitted model has no state to place")
            return model
        n = int(state["n_features_in_"])
        if buffer is not None:
            model._bind(buffer, n)
        model._initialize(n, np.asarray(state["initial_std_"], dtype=float))
        k = len(state["sp_"])
        if k > int(model.max_components):
            raise ValueError(f"IncrementalGMM.from_dict: {k} components exceed max_components "
                             f"= {model.max_components}")
        model._hdr[1], model._hdr[2] = k, int(state["n_samples_seen_"])
        model.means_[:] = np.asarray(state["means_"], dtype=float).reshape(k, n)
        model.covariances_[:] = np.asarray(state["covariances_"], dtype=float).reshape(k, n, n)
        model.sp_[:] = np.asarray(state["sp_"], dtype=float).reshape(k)
        model.v_[:] = np.asarray(state["v_"], dtype=float).reshape(k)
        if k:
            model.weights_[:] = model.sp_ / model.sp_.sum()
            model._log_weights[:] = np.log(model.weights_)
        if "data_mean_" in state:
            model._all_data_mean[:] = np.asarray(state["data_mean_"], dtype=float).reshape(n)
            model._all_data_m2[:] = np.asarray(state["data_m2_"], dtype=float).reshape(n)
        else:                        # a dump from before the running spread: the mixture's moments
            model._spread_from_mixture()
        model._recompute(np.arange(k))
        return model

    def _spread_from_mixture(self) -> None:
        """The running spread of a state that has none (saved before it was kept): the mixture's
        mean and variance per feature, times the samples seen."""
        k, n = int(self._hdr[1]), self._hdr[2]
        if k == 0:
            return
        w, mu = self.weights_, self.means_
        mean = w @ mu
        var = w @ (np.diagonal(self.covariances_, axis1=1, axis2=2) + (mu - mean) ** 2)
        self._all_data_mean[:] = mean
        self._all_data_m2[:] = var * n


def check_state(vector: np.ndarray, n_features: int, n_inputs: int, max_components: int) -> None:
    """Whether a state vector read from a file (`state_layout`, today's size) is one a model
    writes: its counts whole numbers within the cap (`initialized` 0 or 1, `n_components` at
    most `max_components`, none when not initialized), the supports `sp` and `v` of the active
    components and the running `data_m2` non-negative. FieldError names the part."""
    slices = state_layout(n_features, n_inputs, max_components).slices
    header = {name: vector[slices[name].start] for name in ("initialized", "n_components", "n_samples_seen",
                                                             "updates_since_refresh")}
    initialized = flag(header["initialized"], "initialized")
    k = count(header["n_components"], "n_components", cap=int(max_components) if initialized else 0)
    count(header["n_samples_seen"], "n_samples_seen")
    count(header["updates_since_refresh"], "updates_since_refresh")
    for name in ("sp", "v"):
        non_negative(vector[slices[name]][:k], name)
    for name in ("data_m2", "split_rows"):
        non_negative(vector[slices[name]], name)


def upgrade_state(vector: np.ndarray, n_features: int, n_inputs: int, max_components: int) -> np.ndarray:
    """A state vector of `state_size(...)` doubles from one saved before the split statistics were
    part of it (they start empty), or before the running spread was too (2 x n_features doubles
    shorter still; the spread is the mixture's, see `_spread_from_mixture`); one of today's size
    is returned as is. Otherwise the layouts are the same: each part was added at the end."""
    vector = np.asarray(vector, dtype=float)
    size = state_size(n_features, n_inputs, max_components)
    if vector.shape == (size,):
        return vector
    without_split = state_layout(n_features, n_inputs, max_components).slices["split_r"].start
    out = np.zeros(size)
    if vector.shape == (without_split,):         # before the split statistics: they start empty
        out[: vector.size] = vector
        return out
    if vector.shape != (without_split - _SPREAD_PARTS * n_features,):
        raise ValueError(f"IncrementalGMM state: expected {size} doubles, got {vector.shape}")
    out[: vector.size] = vector
    if out[0]:
        model = IncrementalGMM(n_inputs=n_inputs, max_components=max_components)
        model._bind(out, n_features)
        model._spread_from_mixture()
    return out

