"""Offline hybrid GP model with long-term prediction, the H3 baseline (sec:exp-hyb-sys).

The paper's Section "Need for online learning for hybrid systems" compares its
incremental hybrid model with the offline, data-efficient long-term predictor of
Khader, Yin, Falco, Smith & Kragic (2020), "Data-efficient model learning and
prediction for contact-rich manipulation tasks", IEEE RA-L 5(3). That method
learns a hybrid model from repeated demonstrations and then predicts the state
distribution far ahead *without feedback*; the paper shows that such a model
cannot follow an environment it has not seen (wall friction 0.9 after training
on 0.6, or on 0.1-0.7), which is the H3 effect. This module is a compact
re-implementation with scikit-learn (no Drake, no GPy), agnostic to what the
state x and the action u are: the paper uses it with x = joint positions and
velocities (u = commanded torques or targets), and with x = end-effector force
F and u = end-effector velocity ẋ, i.e. p(F_{t+1} | F_t, ẋ_t).

Pipeline (`OfflineHybridGPModel.fit`)
-------------------------------------
Data: trajectories of states X (T, n) and actions U (T, m) (or (T-1, m)); every
transition t = 0..T-2 gives the sample (x_t, u_t, Δx_t = x_{t+1} - x_t). With
``transition_stride=k`` only every k-th transition of each trajectory is used
(t = 0, k, 2k, ...), while Δx stays the one-row step: a model of the 1 ms
dynamics trained on a sample every 10 ms (H3's task-space model).

1. Mode discovery. A Dirichlet-process Gaussian mixture
   (``BayesianGaussianMixture(weight_concentration_prior_type="dirichlet_process",
   n_components=max_modes)``, full covariances) clusters the standardised
   transition features [x_t, u_t, Δx_t] (``cluster_features="state_action_delta"``,
   the default). Khader et al. cluster the *dynamics*: a full-covariance
   Gaussian over the joint (x, u, Δx) is a local affine model Δx ≈ A[x; u] + b
   (its conditional mean), so a component collects transitions that obey the
   same local dynamics, and the state/action part keeps apart modes that occupy
   different regions; clustering on Δx alone (``cluster_features="delta"``)
   separates modes only when the state changes themselves differ. Components
   that win less than ``min_mode_weight`` of the samples, or fewer than
   ``min_mode_samples`` (hard assignment), are dropped (the DP leaves most of the ``max_modes`` truncation components
   nearly empty) and their samples go to the most probable kept component.
   A mixture component is only *locally* affine, so one mode whose dynamics are
   nonlinear in the state, or spread over a curved path in (x, u), is tiled by
   several components (on the tests' two-mode system the DP-GMM alone returns
   5-8 of them). With ``merge_modes=True`` (default; our addition, needed for a
   stable mode count) clusters are merged greedily while a single affine
   least-squares model Δx ≈ W[x; u; 1] fitted on their union explains each of
   them within a factor 1 + ``merge_tol`` of its own residual variance (sum
   over the standardised Δx outputs); components with different dynamics
   (e.g. another friction coefficient) differ by far more than the noise and
   stay apart. The resulting modes are relabelled 0..K-1 in the order of
   their mean position in time (normalised per trajectory), so "mode 0" is
   the one the task starts in. Per-trajectory labels can be cleaned by a
   sliding majority vote (``label_smoothing``, off by default).
   ``component_modes_`` maps every mixture component to its mode (-1: dropped).

2. Guards. The label z_t of transition t is the mode that produced x_{t+1}
   ("the mode at t+1"). A multi-class ``SVC(kernel="rbf")`` on the standardised
   (x_t, u_t) learns z_t, i.e. the guard regions of the hybrid automaton:
   given the current state and action it says which mode's dynamics generate
   the next state (with ``guard_probability=True`` it also gives Platt-scaled
   class probabilities, `predict_mode_proba`). With a single mode the guard is
   a constant. ``guard_inputs`` selects the guard's inputs: "state_action"
   (default, as in Khader et al.), "state", or column indices into [x, u]
   (e.g. only positions when contacts depend on the configuration alone). An
   action that varies without affecting the mode is a nuisance input for the
   RBF-SVM: with too few demonstrations it learns spurious dependence on u
   (on the tests' system, with 8 demonstrations, up to ≈ 0.1 m off the true
   guard with (x, u) against one step, ≈ 0.02 m, with x only; with 10 both are
   within about one step).
   C and gamma are chosen by leave-trajectories-out cross-validation over a
   small grid (``guard_C``, ``guard_gamma``): scikit-learn's gamma="scale"
   gave wiggly boundaries with spurious extra switches on held-out runs.

3. Dynamics. Per mode and *per output dimension* an independent
   ``GaussianProcessRegressor`` (kernel C·RBF(ARD) + White, ``normalize_y=True``)
   maps the standardised (x_t, u_t) to Δx_t[i] — independent GPs with their own
   hyperparameters per output, the usual choice for GP dynamics models (PILCO);
   a multi-output GP with one shared kernel would force the same length scales
   on, e.g., positions and velocities. The kernel's bounds are parameters
   (``amplitude_bounds``, ``length_scale_bounds``): in H3's joint-space model a
   mode whose output barely changes (joint 1 while the tool goes down) reached the
   default bounds (signal variance 1e3, length scales 0.05), so far from its data
   its predictive σ was ~30× its targets' spread and blew up the unscented rollout
   within a few steps; H3 bounds them to ≤ 4 and ≥ 0.3. The predictive variance includes the
   learned White noise. Each mode's data is randomly subsampled to at most
   ``max_points_per_mode`` points (exact GP cost is cubic in them).

Prediction
----------
* `predict_one_step(x, u)` (single or batched): the guard picks the mode at the
  *measured* state, the mode's GPs give the mean Δx, returns x + Δx (and its
  predictive variance with ``return_var=True``). This is the paper's "one step
  prediction using real-time feedback" variant.
* `predict_long_term(x0, U)`: open-loop propagation of a Gaussian over the
  state through the hybrid model with the unscented transform: at every step
  2n+1 sigma points of N(m_t, P_t) go through guard → mode → GP mean, giving
  m_{t+1} = Σ w_i y_i and P_{t+1} = Σ w_i (y_i - m)(y_i - m)ᵀ + Σ w_i diag(σ²_GP(χ_i)),
  i.e. the spread of the propagated points plus the expected GP predictive
  variance (which contains the learned noise). Because each sigma point is routed
  through the guard, a distribution straddling a guard is split between modes.
  The default UT parameters (α = 1, β = 0, κ = 1) keep every weight positive so
  Σ_{i: z_i = k} w_i is a probability of mode k (``last_mode_probabilities_``)
  and the points sample the actual ±√(n+1)σ spread, which suits the
  discontinuous guard better than a tightly scaled (α ≪ 1) set. Khader et al.
  propagate with moment matching or the UT; the UT needs only the GP means and
  variances, and routes sigma points through the (non-differentiable) guard.
  Returns means (H, n), variances (H, n) (diagonal of P) and modes (H,), where
  row h is the state after applying U[h] (x0 itself is not included) and
  modes[h] is the most probable mode of that transition.

Timing: `fit` stores ``fit_time_s_`` (and the split ``mode_discovery_time_s_``,
``guard_time_s_``, ``gp_time_s_``); every prediction call stores its wall time
in ``last_prediction_time_s_``. `fit` and `predict_long_term` run with BLAS limited
to ``n_blas_threads`` (default 1): the matrices are small, and on a loaded 2-core
machine multi-threaded BLAS made the fit ~10x slower. On the tests' data (10
demonstrations × 99 transitions, 2 states, 1 action, 250 GP points per mode)
the fit takes ≈ 1.2 s and a 99-step long-term prediction ≈ 0.1 s.
"""
from __future__ import annotations

import contextlib
import time
import warnings
from collections.abc import Mapping, Sequence

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.calibration import CalibratedClassifierCV
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.mixture import BayesianGaussianMixture
from sklearn.model_selection import GridSearchCV, GroupKFold
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from threadpoolctl import ThreadpoolController

__all__ = ["OfflineHybridGPModel", "as_state_action"]

_STATE_KEYS = ("X", "x", "states", "state")
_ACTION_KEYS = ("U", "u", "actions", "action")


def as_state_action(trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(X (T, n), U (T', m)) from a dict with keys X/U (or states/actions) or a pair.

    1-D arrays are treated as one column. U may have T or T-1 rows (the action
    after the last state is never used).
    """
    if isinstance(trajectory, Mapping):
        X = next((trajectory[k] for k in _STATE_KEYS if k in trajectory), None)
        U = next((trajectory[k] for k in _ACTION_KEYS if k in trajectory), None)
        if X is None or U is None:
            raise KeyError("a trajectory dict needs states ('X' or 'states') and actions ('U' or 'actions')")
    else:
        X, U = trajectory
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    X = X[:, None] if X.ndim == 1 else X
    U = U[:, None] if U.ndim == 1 else U
    if X.ndim != 2 or U.ndim != 2:
        raise ValueError("states and actions must be 1-D or 2-D arrays")
    if U.shape[0] not in (X.shape[0], X.shape[0] - 1):
        raise ValueError(f"actions have {U.shape[0]} rows for {X.shape[0]} states (need T or T-1)")
    return X, U


class _ConstantGuard:
    """Stand-in for the SVC when only one mode was found."""

    def __init__(self, label: int = 0) -> None:
        self.label = label

    def predict(self, Z: np.ndarray) -> np.ndarray:
        return np.full(len(Z), self.label, dtype=int)

    def predict_proba(self, Z: np.ndarray) -> np.ndarray:
        return np.ones((len(Z), 1))


class OfflineHybridGPModel(BaseEstimator):
    """Offline hybrid model: DP-GMM modes, SVM guards, per-mode GPs, UT long-term prediction.

    Parameters
    ----------
    max_modes : truncation level of the Dirichlet-process mixture.
    weight_concentration_prior : DP concentration (None: scikit-learn's 1/max_modes);
        smaller values favour fewer modes.
    min_mode_weight, min_mode_samples : fraction and number of samples a mixture
        component must win (hard assignment) to be kept.
    cluster_features : "state_action_delta" ([x, u, Δx], default) or "delta" (Δx only).
    merge_modes, merge_tol : merge mixture components that one affine model explains
        (pooled residual ≤ (1 + merge_tol) × each cluster's own; see module doc).
    label_smoothing : odd window (in steps) of a per-trajectory majority filter on the
        mode labels before the guard and GPs are trained; 0/1 disables it.
    gmm_max_iter, gmm_n_init : variational inference budget of the DP-GMM.
    guard_inputs : "state_action" (default), "state" or column indices into [x, u].
    guard_C, guard_gamma : SVC(kernel="rbf") C and gamma (gamma on the standardised inputs);
        sequences are grid-searched by leave-trajectories-out CV (``guard_cv_folds``
        GroupKFold folds over the demonstrations), the choice is in ``guard_params_``.
    guard_class_weight : SVC class weights.
    guard_probability : also fit Platt-scaled class probabilities (`predict_mode_proba`).
    max_points_per_mode : subsample each mode to at most this many GP training points.
    transition_stride : use every k-th transition of each trajectory (Δx still over one row).
    length_scale_bounds : bounds of the GPs' ARD length scales (standardised inputs); a
        larger lower bound gives smoother models that extrapolate less wildly in a rollout.
    amplitude_bounds : bounds of the GPs' signal variance (of the normalised targets); with an
        upper bound of a few, a GP far from its data predicts about its targets' own spread.
    gp_restarts : extra random restarts of the GP hyperparameter optimiser.
    initial_noise_level : initial (normalised) White-kernel noise level.
    ut_alpha, ut_beta, ut_kappa : unscented-transform parameters (see module doc).
    n_blas_threads : BLAS threads during fit / predict_long_term (None: unchanged).
    random_state : seed for the DP-GMM, the subsampling and the GP restarts.

    Attributes (after fit)
    ----------------------
    n_state_, n_action_, n_modes_ : dimensions and number of discovered modes.
    gmm_, cluster_scaler_ : the fitted BayesianGaussianMixture and its feature scaler;
        ``component_modes_`` (max_modes,) the mode of each component (-1: dropped),
        ``mode_weights_`` the modes' sample fractions.
    labels_ : mode of every training transition (concatenated, in trajectory order);
        ``trajectory_labels_`` the same split per trajectory.
    guard_ : the SVC (CalibratedClassifierCV with guard_probability, or a constant guard);
        ``guard_columns_`` its input columns in [x, u]; ``input_scaler_`` the (x, u) scaler.
    gps_ : gps_[k][i] is the GP of mode k for output dimension i.
    mode_n_samples_, mode_n_gp_points_ : per-mode sample counts (all / used by the GP).
    fit_time_s_, mode_discovery_time_s_, guard_time_s_, gp_time_s_ : wall-clock seconds.
    last_prediction_time_s_ : seconds of the latest prediction call.
    last_mode_probabilities_ : (H, K) mode probabilities of the latest `predict_long_term`.
    """

    def __init__(
        self,
        max_modes: int = 10,
        weight_concentration_prior: float | None = None,
        min_mode_weight: float = 0.05,
        min_mode_samples: int = 10,
        cluster_features: str = "state_action_delta",
        merge_modes: bool = True,
        merge_tol: float = 1.0,
        label_smoothing: int = 0,
        gmm_max_iter: int = 500,
        gmm_n_init: int = 1,
        guard_inputs="state_action",
        guard_C=(10.0, 100.0, 1000.0),
        guard_gamma=(0.01, 0.03, 0.1, 0.3),
        guard_cv_folds: int = 4,
        guard_class_weight=None,
        guard_probability: bool = False,
        max_points_per_mode: int = 400,
        transition_stride: int = 1,
        length_scale_bounds: tuple[float, float] = (1e-2, 1e3),
        amplitude_bounds: tuple[float, float] = (1e-3, 1e3),
        gp_restarts: int = 0,
        initial_noise_level: float = 1e-2,
        ut_alpha: float = 1.0,
        ut_beta: float = 0.0,
        ut_kappa: float = 1.0,
        n_blas_threads: int | None = 1,
        random_state=None,
    ):
        self.max_modes = max_modes
        self.weight_concentration_prior = weight_concentration_prior
        self.min_mode_weight = min_mode_weight
        self.min_mode_samples = min_mode_samples
        self.cluster_features = cluster_features
        self.merge_modes = merge_modes
        self.merge_tol = merge_tol
        self.label_smoothing = label_smoothing
        self.gmm_max_iter = gmm_max_iter
        self.gmm_n_init = gmm_n_init
        self.guard_inputs = guard_inputs
        self.guard_C = guard_C
        self.guard_gamma = guard_gamma
        self.guard_cv_folds = guard_cv_folds
        self.guard_class_weight = guard_class_weight
        self.guard_probability = guard_probability
        self.max_points_per_mode = max_points_per_mode
        self.transition_stride = transition_stride
        self.length_scale_bounds = length_scale_bounds
        self.amplitude_bounds = amplitude_bounds
        self.gp_restarts = gp_restarts
        self.initial_noise_level = initial_noise_level
        self.ut_alpha = ut_alpha
        self.ut_beta = ut_beta
        self.ut_kappa = ut_kappa
        self.n_blas_threads = n_blas_threads
        self.random_state = random_state

    # ------------------------------------------------------------------ fit
    def fit(self, trajectories: Sequence, y=None) -> "OfflineHybridGPModel":
        """Learn modes, guards and per-mode GPs from demonstrations (see module doc).

        `trajectories`: a list of trajectories, each a dict with states "X" (or
        "states") (T, n) and actions "U" (or "actions") (T, m) / (T-1, m), or a pair
        (X, U); a single dict or (X, U) tuple of arrays is accepted as one trajectory.
        `y` is ignored (scikit-learn signature).
        """
        with warnings.catch_warnings(), _blas_threads(self.n_blas_threads):
            warnings.simplefilter("ignore", ConvergenceWarning)  # GP length scales at their bounds: flat directions
            return self._fit(trajectories)

    def _fit(self, trajectories):
        t_start = time.perf_counter()
        rng = np.random.default_rng(self.random_state)
        seed = lambda: int(rng.integers(2**31 - 1))  # noqa: E731

        if isinstance(trajectories, Mapping) or (
            isinstance(trajectories, tuple) and len(trajectories) == 2
            and all(isinstance(a, np.ndarray) for a in trajectories)
        ):
            trajectories = [trajectories]  # a single trajectory: a dict, or a tuple of two arrays
        stride = int(self.transition_stride)
        if stride < 1:
            raise ValueError(f"transition_stride must be >= 1, got {self.transition_stride!r}")
        xs, us, ds, taus, lengths = [], [], [], [], []
        for traj in trajectories:
            X, U = as_state_action(traj)
            T = X.shape[0] - 1
            if T < 1:
                continue
            keep = slice(0, T, stride)
            xs.append(X[:-1][keep])
            us.append(U[:T][keep])
            ds.append(np.diff(X, axis=0)[keep])
            taus.append((np.linspace(0.0, 1.0, T) if T > 1 else np.zeros(1))[keep])
            lengths.append(len(xs[-1]))
        if not xs:
            raise ValueError("no transitions: every trajectory needs at least two states")
        n_state, n_action = xs[0].shape[1], us[0].shape[1]
        if any(x.shape[1] != n_state for x in xs) or any(u.shape[1] != n_action for u in us):
            raise ValueError("all trajectories must share the state and action dimensions")
        Xs, Us, D, tau = np.vstack(xs), np.vstack(us), np.vstack(ds), np.concatenate(taus)
        self.n_state_, self.n_action_ = n_state, n_action
        Z = np.hstack([Xs, Us])

        # 1. modes
        t0 = time.perf_counter()
        if self.cluster_features == "state_action_delta":
            F = np.hstack([Xs, Us, D])
        elif self.cluster_features == "delta":
            F = D
        else:
            raise ValueError(f"cluster_features must be 'state_action_delta' or 'delta', not {self.cluster_features!r}")
        self.cluster_scaler_ = StandardScaler().fit(F)
        Fs = self.cluster_scaler_.transform(F)
        n_comp = int(max(1, min(self.max_modes, len(Fs))))
        self.gmm_ = BayesianGaussianMixture(
            n_components=n_comp,
            weight_concentration_prior_type="dirichlet_process",
            weight_concentration_prior=self.weight_concentration_prior,
            covariance_type="full",
            max_iter=self.gmm_max_iter,
            n_init=self.gmm_n_init,
            random_state=seed(),
        ).fit(Fs)
        resp = self.gmm_.predict_proba(Fs)
        hard = resp.argmax(axis=1)
        frac = np.bincount(hard, minlength=n_comp) / len(hard)
        counts = np.bincount(hard, minlength=n_comp)
        kept = np.flatnonzero((frac >= self.min_mode_weight) & (counts >= self.min_mode_samples))
        if kept.size == 0:
            kept = np.array([int(frac.argmax())])
        raw = kept[resp[:, kept].argmax(axis=1)]  # dropped components' samples to the best kept one
        groups = {int(k): [int(k)] for k in kept}  # mode -> the mixture components it is made of
        if self.merge_modes and len(kept) > 1:
            raw, groups = self._merge_affine(raw, groups, np.hstack([Xs, Us]), D)
        order = sorted(groups, key=lambda k: float(tau[raw == k].mean()))
        remap = {k: i for i, k in enumerate(order)}
        labels = np.array([remap[int(k)] for k in raw], dtype=int)
        if self.label_smoothing and self.label_smoothing > 1:
            labels = self._smooth(labels, lengths, len(order))
        present = np.unique(labels)  # smoothing can empty a mode: keep the labels contiguous
        relabel = {int(k): i for i, k in enumerate(present)}
        labels = np.array([relabel[int(k)] for k in labels], dtype=int)
        self.component_modes_ = np.full(n_comp, -1, dtype=int)
        for k in order:
            if remap[k] in relabel:
                self.component_modes_[groups[k]] = relabel[remap[k]]
        self.n_modes_ = int(labels.max()) + 1
        self.labels_ = labels
        self.trajectory_labels_ = np.split(labels, np.cumsum(lengths)[:-1])
        self.mode_weights_ = np.bincount(labels, minlength=self.n_modes_) / len(labels)
        self.mode_n_samples_ = np.bincount(labels, minlength=self.n_modes_)
        self.mode_discovery_time_s_ = time.perf_counter() - t0

        # 2. guards
        t0 = time.perf_counter()
        self.input_scaler_ = StandardScaler().fit(Z)
        Zs = self.input_scaler_.transform(Z)
        if isinstance(self.guard_inputs, str):
            if self.guard_inputs == "state_action":
                cols = np.arange(n_state + n_action)
            elif self.guard_inputs == "state":
                cols = np.arange(n_state)
            else:
                raise ValueError(f"guard_inputs must be 'state_action', 'state' or column indices, not {self.guard_inputs!r}")
        else:
            cols = np.asarray(self.guard_inputs, dtype=int).reshape(-1)
            if cols.size == 0 or cols.min() < 0 or cols.max() >= n_state + n_action:
                raise ValueError(f"guard_inputs indices must lie in [0, {n_state + n_action})")
        self.guard_columns_ = cols
        self.guard_params_ = None
        if self.n_modes_ == 1:
            self.guard_ = _ConstantGuard(0)
        else:
            Cs = [float(c) for c in np.atleast_1d(self.guard_C)]
            gammas = [self.guard_gamma] if isinstance(self.guard_gamma, str) else list(np.atleast_1d(self.guard_gamma))
            groups = np.repeat(np.arange(len(lengths)), lengths)
            folds = min(int(self.guard_cv_folds), len(lengths))
            C, gamma = Cs[0], gammas[0]
            if (len(Cs) > 1 or len(gammas) > 1) and folds >= 2:
                # leave-trajectories-out CV: the guard must generalise to a new demonstration
                search = GridSearchCV(
                    SVC(kernel="rbf", class_weight=self.guard_class_weight), {"C": Cs, "gamma": gammas},
                    cv=GroupKFold(folds),
                ).fit(Zs[:, cols], labels, groups=groups)
                C, gamma = search.best_params_["C"], search.best_params_["gamma"]
            gamma = gamma if isinstance(gamma, str) else float(gamma)
            self.guard_params_ = {"C": C, "gamma": gamma}
            svc = SVC(kernel="rbf", C=C, gamma=gamma, class_weight=self.guard_class_weight)
            if self.guard_probability:  # Platt scaling (SVC(probability=True) is deprecated in 1.9)
                svc = CalibratedClassifierCV(svc, method="sigmoid", cv=3, ensemble=False)
            self.guard_ = svc.fit(Zs[:, cols], labels)
        self.guard_time_s_ = time.perf_counter() - t0

        # 3. per-mode, per-output GPs on Δx
        t0 = time.perf_counter()
        d_in = Zs.shape[1]
        self.gps_, n_gp = [], []
        for k in range(self.n_modes_):
            idx = np.flatnonzero(labels == k)
            if len(idx) > self.max_points_per_mode:
                idx = np.sort(rng.choice(idx, size=self.max_points_per_mode, replace=False))
            n_gp.append(len(idx))
            mode_gps = []
            for i in range(n_state):
                kernel = (
                    ConstantKernel(1.0, self.amplitude_bounds) * RBF(np.ones(d_in), self.length_scale_bounds)
                    + WhiteKernel(self.initial_noise_level, (1e-9, 1e1))
                )
                gp = GaussianProcessRegressor(
                    kernel=kernel, normalize_y=True, n_restarts_optimizer=self.gp_restarts,
                    random_state=seed(),
                )
                mode_gps.append(gp.fit(Zs[idx], D[idx, i]))
            self.gps_.append(mode_gps)
        self.mode_n_gp_points_ = np.array(n_gp)
        self.gp_time_s_ = time.perf_counter() - t0

        self.last_prediction_time_s_ = None
        self.last_mode_probabilities_ = None
        self.fit_time_s_ = time.perf_counter() - t_start
        return self

    def _merge_affine(self, raw, groups, Z, D):
        """Greedily merge clusters whose transitions one affine model Δx ≈ W[x; u; 1] explains.

        For clusters a, b the pooled least-squares fit is compared with each cluster's
        own fit: r_c = (mean pooled residual on c) / (own residual variance of c, with
        degrees-of-freedom correction), summed over the standardised Δx outputs; the
        pair with the smallest max(r_a, r_b) is merged while it is ≤ 1 + merge_tol.
        """
        Zs = StandardScaler().fit_transform(Z)
        Ds = StandardScaler().fit_transform(D)
        A = np.hstack([Zs, np.ones((len(Zs), 1))])
        p = A.shape[1]
        ridge = 1e-6 * len(A) * np.eye(p)

        def fit(idx):
            W = np.linalg.solve(A[idx].T @ A[idx] + ridge, A[idx].T @ Ds[idx])
            return W

        def own_var(idx):
            R = Ds[idx] - A[idx] @ fit(idx)
            dof = max(len(idx) - p, 1)
            return np.maximum((R**2).sum(axis=0) / dof, 1e-8)

        raw = raw.copy()
        while len(groups) > 1:
            keys = sorted(groups)
            idx = {k: np.flatnonzero(raw == k) for k in keys}
            var = {k: own_var(idx[k]) for k in keys}
            best, best_score = None, np.inf
            for i, a in enumerate(keys):
                for b in keys[i + 1:]:
                    both = np.concatenate([idx[a], idx[b]])
                    W = fit(both)
                    score = 0.0
                    for c in (a, b):
                        R = Ds[idx[c]] - A[idx[c]] @ W
                        score = max(score, (R**2).mean(axis=0).sum() / var[c].sum())
                    if score < best_score:
                        best, best_score = (a, b), score
            if best is None or best_score > 1.0 + self.merge_tol:
                break
            a, b = best
            raw[raw == b] = a
            groups[a] = groups[a] + groups.pop(b)
        return raw, groups

    def _smooth(self, labels, lengths, n_modes):
        """Per-trajectory sliding-window majority vote (window = label_smoothing)."""
        return _majority_smooth(labels, lengths, n_modes, int(self.label_smoothing))

    # ------------------------------------------------------------ helpers
    def _check_fitted(self):
        if not hasattr(self, "gps_"):
            raise RuntimeError("OfflineHybridGPModel is not fitted; call fit(trajectories) first")

    def _inputs(self, x, u):
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        if self.n_state_ == 1 and x.shape[1] != 1 and x.shape[0] == 1:
            x = x.T
        if self.n_action_ == 1 and u.shape[1] != 1 and u.shape[0] == 1:
            u = u.T
        if u.shape[0] == 1 and x.shape[0] > 1:
            u = np.repeat(u, x.shape[0], axis=0)
        if x.shape[1] != self.n_state_ or u.shape[1] != self.n_action_ or x.shape[0] != u.shape[0]:
            raise ValueError(
                f"expected states (N, {self.n_state_}) and actions (N, {self.n_action_}), "
                f"got {x.shape} and {u.shape}"
            )
        return x, u, self.input_scaler_.transform(np.hstack([x, u]))

    def _delta(self, Zs, modes):
        """GP mean and variance of Δx for standardised inputs Zs routed to `modes`."""
        mean = np.zeros((len(Zs), self.n_state_))
        var = np.zeros((len(Zs), self.n_state_))
        for k in np.unique(modes):
            sel = modes == k
            for i, gp in enumerate(self.gps_[int(k)]):
                m, s = gp.predict(Zs[sel], return_std=True)
                mean[sel, i], var[sel, i] = m, s**2
        return mean, var

    # --------------------------------------------------------- prediction
    def predict_mode(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Guard: the mode producing the next state from (x, u); shape (N,)."""
        self._check_fitted()
        _, _, Zs = self._inputs(x, u)
        return np.asarray(self.guard_.predict(Zs[:, self.guard_columns_]), dtype=int)

    def predict_mode_proba(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Guard class probabilities (N, K); needs guard_probability=True (or one mode)."""
        self._check_fitted()
        _, _, Zs = self._inputs(x, u)
        if not hasattr(self.guard_, "predict_proba"):
            raise AttributeError("fit with guard_probability=True for class probabilities")
        return self.guard_.predict_proba(Zs[:, self.guard_columns_])

    def predict_one_step(self, x: np.ndarray, u: np.ndarray, return_var: bool = False,
                         return_mode: bool = False) -> np.ndarray | tuple[np.ndarray, ...]:
        """Next state x + E[Δx] from the measured (x, u); mode chosen by the guard.

        x (n,) / u (m,) give (n,); batches x (N, n), u (N, m) give (N, n). Optionally
        also the predictive variance of the next state and the mode used.
        """
        self._check_fitted()
        t0 = time.perf_counter()
        single = np.ndim(x) <= 1 and (np.ndim(x) == 0 or np.size(x) == self.n_state_)
        X, _, Zs = self._inputs(x, u)
        modes = np.asarray(self.guard_.predict(Zs[:, self.guard_columns_]), dtype=int)
        dm, dv = self._delta(Zs, modes)
        nxt = X + dm
        if single:
            nxt, dv, modes = nxt[0], dv[0], modes[0]
        self.last_prediction_time_s_ = time.perf_counter() - t0
        out = (nxt,)
        if return_var:
            out += (dv,)
        if return_mode:
            out += (modes,)
        return out[0] if len(out) == 1 else out

    def _sigma_weights(self, n):
        a, b, k = self.ut_alpha, self.ut_beta, self.ut_kappa
        lam = a**2 * (n + k) - n
        c = n + lam
        if c <= 0:
            raise ValueError("ut_alpha**2 * (n + ut_kappa) must be positive")
        wm = np.full(2 * n + 1, 1.0 / (2.0 * c))
        wc = wm.copy()
        wm[0] = lam / c
        wc[0] = lam / c + (1.0 - a**2 + b)
        return c, wm, wc

    def predict_long_term(self, x0: np.ndarray, U: np.ndarray,
                          P0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Open-loop UT propagation of N(x0, P0) through the hybrid model under actions U.

        x0 (n,), U (H, m) (or (H,) for m = 1), P0 (n, n) or (n,) variances (default 0).
        Returns means (H, n), variances (H, n) and modes (H,); row h is the state after
        applying U[h], modes[h] the most probable mode of that transition
        (probabilities in ``last_mode_probabilities_``).
        """
        with _blas_threads(self.n_blas_threads):
            return self._predict_long_term(x0, U, P0)

    def _predict_long_term(self, x0, U, P0=None):
        self._check_fitted()
        t0 = time.perf_counter()
        n = self.n_state_
        m = np.asarray(x0, dtype=float).reshape(n)
        U = np.asarray(U, dtype=float)
        U = U.reshape(-1, self.n_action_) if U.ndim <= 1 else U
        if U.shape[1] != self.n_action_:
            raise ValueError(f"actions must have {self.n_action_} columns, got {U.shape}")
        if P0 is None:
            P = np.zeros((n, n))
        else:
            P0 = np.asarray(P0, dtype=float)
            P = np.diag(P0.reshape(n)) if P0.ndim <= 1 else P0.reshape(n, n).copy()
        c, wm, wc = self._sigma_weights(n)
        H = U.shape[0]
        means, variances = np.zeros((H, n)), np.zeros((H, n))
        modes = np.zeros(H, dtype=int)
        probs = np.zeros((H, self.n_modes_))
        jitter = 1e-12 * np.eye(n)
        for h in range(H):
            S = self._sqrt_psd(c * (P + P.T) / 2.0 + jitter)
            chi = np.vstack([m, m + S.T, m - S.T])  # (2n+1, n): columns of S as offsets
            _, _, Zs = self._inputs(chi, U[h])
            z = np.asarray(self.guard_.predict(Zs[:, self.guard_columns_]), dtype=int)
            dm, dv = self._delta(Zs, z)
            Y = chi + dm
            m = wm @ Y
            E = Y - m
            P = (wc[:, None] * E).T @ E + np.diag(np.clip(wm, 0, None) @ dv)
            P = (P + P.T) / 2.0
            means[h], variances[h] = m, np.clip(np.diag(P), 0.0, None)
            pk = np.bincount(z, weights=np.clip(wm, 0, None), minlength=self.n_modes_)
            probs[h] = pk / pk.sum() if pk.sum() > 0 else pk
            modes[h] = int(probs[h].argmax())
        self.last_mode_probabilities_ = probs
        self.last_prediction_time_s_ = time.perf_counter() - t0
        return means, variances, modes

    @staticmethod
    def _sqrt_psd(A):
        """A matrix square root S (S Sᵀ = A) of a symmetric PSD matrix (Cholesky, eigh fallback)."""
        try:
            return np.linalg.cholesky(A)
        except np.linalg.LinAlgError:
            w, V = np.linalg.eigh(A)
            return V * np.sqrt(np.clip(w, 0.0, None))


_THREADPOOL = None


@contextlib.contextmanager
def _blas_threads(n):
    """Limit BLAS/OpenMP threads to n inside the block (None: leave them alone).

    The matrices here are small (a few hundred rows); multi-threaded BLAS only adds
    synchronisation, and on a loaded machine it was ~10x slower than one thread.
    """
    global _THREADPOOL
    if n is None:
        yield
        return
    if _THREADPOOL is None:
        _THREADPOOL = ThreadpoolController()
    with _THREADPOOL.limit(limits=int(n)):
        yield


def _majority_smooth(labels, lengths, n_modes, window):
    out = labels.copy()
    half = window // 2
    start = 0
    for T in lengths:
        seg = labels[start:start + T]
        onehot = np.eye(n_modes)[seg]
        csum = np.vstack([np.zeros(n_modes), np.cumsum(onehot, axis=0)])
        lo = np.clip(np.arange(T) - half, 0, T)
        hi = np.clip(np.arange(T) + half + 1, 0, T)
        out[start:start + T] = (csum[hi] - csum[lo]).argmax(axis=1)
        start += T
    return out
