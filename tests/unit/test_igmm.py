"""IncrementalGMM (Engel & Heinen 2010 IGMM + GMR): accuracy, numerics, persistence."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import chi2
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.mixture import GaussianMixture

import drake_avic.core.estimators.igmm as igmm_module
from drake_avic.core.estimators.igmm import IGMMParams, IncrementalGMM

UPDATES = ["exact", "engel_heinen"]


def three_cluster_data(rng, n):
    means = np.array([[0.0, 0.0, 0.0], [8.0, 0.0, 3.0], [0.0, 9.0, -4.0]])
    covs = [np.diag([1.0, 0.5, 0.8]),
            np.array([[1.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 0.6]]),
            np.diag([0.7, 1.2, 0.5])]
    labels = rng.integers(0, 3, n)
    X = np.empty((n, 3))
    for k in range(3):
        sel = labels == k
        X[sel] = rng.multivariate_normal(means[k], covs[k], sel.sum())
    return X                                            # i.i.d. labels: already shuffled


def assert_spd_finite(model, floor=None):
    assert np.isfinite(model.covariances_).all()
    assert np.isfinite(model.precisions_).all()
    assert np.isfinite(model.weights_).all()
    for cov in model.covariances_:
        np.testing.assert_array_equal(cov, cov.T)
        np.linalg.cholesky(cov)
        if floor is not None:
            cn = cov / np.outer(model.initial_std_, model.initial_std_)
            assert np.linalg.eigvalsh(cn).min() >= floor * (1 - 1e-9)


# ----------------------------------------------------------------- accuracy
@pytest.mark.parametrize("update", UPDATES)
def test_loglik_matches_batch_em(update):
    rng = np.random.default_rng(0)
    X_train, X_test = three_cluster_data(rng, 3000), three_cluster_data(rng, 1000)
    model = IncrementalGMM(n_inputs=2, covariance_update=update).fit(X_train)
    em = GaussianMixture(n_components=3, random_state=0).fit(X_train)
    a, b = model.score_samples(X_test).mean(), em.score(X_test)
    assert abs(a - b) <= 0.05 * abs(b), (a, b, model.n_components_)
    assert model.score(X_test) == pytest.approx(a)


def test_exact_recursion_is_sample_mean_and_covariance():
    """One component, p(j|x) = 1: mean = sample mean, C = C0/n + biased sample covariance."""
    rng = np.random.default_rng(1)
    X = rng.multivariate_normal([1.0, -2.0, 0.5], [[1.0, 0.3, 0.2], [0.3, 0.8, -0.1], [0.2, -0.1, 0.5]], 500)
    std = np.array([2.0, 1.5, 1.0])
    model = IncrementalGMM(n_inputs=2, initial_std=std, novelty_p=1e-12, forgetting_rows=0, split_every=0).fit(X)
    assert model.n_components_ == 1
    np.testing.assert_allclose(model.means_[0], X.mean(axis=0), rtol=1e-10, atol=1e-12)
    expected = np.diag(std**2) / len(X) + np.cov(X.T, bias=True)
    np.testing.assert_allclose(model.covariances_[0], expected, rtol=1e-9, atol=1e-12)
    assert model.sp_[0] == len(X) and model.v_[0] == len(X) and model.n_samples_seen_ == len(X)


def test_regression_matches_conditional_gaussian():
    rng = np.random.default_rng(2)
    mu = np.array([0.5, -1.0, 2.0])
    cov = np.array([[1.0, 0.3, 0.6], [0.3, 0.7, -0.4], [0.6, -0.4, 1.2]])
    X = rng.multivariate_normal(mu, cov, 6000)
    model = IncrementalGMM(n_inputs=2, initial_std=1.0, novelty_p=1e-9).fit(X)
    assert model.n_components_ == 1
    S = mu[:2] + rng.normal(size=(7, 2)) * 1.2
    pred = model.predict(S)
    assert pred.shape == (7, 1)
    m, c = model.means_[0], model.covariances_[0]
    own = m[2:] + (S - m[:2]) @ np.linalg.solve(c[:2, :2], c[:2, 2:])
    np.testing.assert_allclose(pred, own, rtol=1e-9, atol=1e-12)
    true = mu[2:] + (S - mu[:2]) @ np.linalg.solve(cov[:2, :2], cov[:2, 2:])
    np.testing.assert_allclose(pred, true, atol=0.12)
    one = model.predict(S[0])
    assert one.shape == (1,)
    np.testing.assert_allclose(one, pred[0])


def test_regression_two_modes_picks_the_right_branch():
    """GMR through two input-separated linear regimes follows each regime."""
    rng = np.random.default_rng(3)
    s = rng.uniform(-1, 1, (4000, 1)) + np.where(rng.random((4000, 1)) < 0.5, -5.0, 5.0)
    d = np.where(s < 0, 2.0 * s + 1.0, -s + 3.0) + 0.05 * rng.normal(size=s.shape)
    model = IncrementalGMM(n_inputs=1, initial_std=[0.5, 0.5]).fit(np.hstack([s, d]))
    q = np.array([[-5.5], [-4.5], [4.5], [5.5]])
    np.testing.assert_allclose(model.predict(q)[:, 0], [-10.0, -8.0, -1.5, -2.5], atol=0.1)


# ------------------------------------------------------------------ novelty
def test_novelty_far_point_creates_near_point_does_not():
    rng = np.random.default_rng(4)
    X = rng.normal([1.0, 2.0, 3.0], 0.1, (300, 3))
    model = IncrementalGMM(n_inputs=2, initial_std=0.2, novelty_p=1e-4, forgetting_rows=0, split_every=0).fit(X)
    assert model.n_components_ == 1
    assert model.novelty_threshold_ == pytest.approx(chi2.ppf(1 - 1e-4, 3))
    assert IncrementalGMM(2).fit(X).novelty_threshold_ == pytest.approx(chi2.ppf(1 - IGMMParams.novelty_p, 3))
    near = model.means_[0] + 0.05
    model.partial_fit(near)
    assert model.n_components_ == 1 and model.v_[0] == 301
    far = model.means_[0] + np.array([5.0, 0.0, 0.0])
    e = far - model.means_[0]
    assert e @ np.linalg.solve(model.covariances_[0], e) > 100 * model.novelty_threshold_
    model.partial_fit(far)
    assert model.n_components_ == 2
    np.testing.assert_array_equal(model.means_[1], far)
    np.testing.assert_allclose(model.covariances_[1], np.diag([0.04] * 3))
    assert model.sp_[1] == 1.0 and model.v_[1] == 1.0 and model.v_[0] == 301
    # Just past the threshold (1.5 x, within igmm_kernels.TAIL_FACTOR): component 0's tail. It
    # founds a component and updates the others, component 0 with nearly all of its posterior.
    step = np.array([np.sqrt(1.5 * model.novelty_threshold_), 0.0, 0.0])
    tail = model.means_[0] + np.linalg.cholesky(model.covariances_[0]) @ step
    mean_before, v_before = model.means_[0].copy(), model.v_.copy()
    model.partial_fit(tail)
    assert model.n_components_ == 3 and (model.v_[:2] == v_before + 1).all()
    np.testing.assert_array_equal(model.means_[2], tail)
    np.testing.assert_allclose(model.means_[0], mean_before + (tail - mean_before) / model.sp_[0], rtol=1e-9)
    np.testing.assert_allclose(model.weights_, model.sp_ / model.sp_.sum())


def test_pruning_removes_spurious_component():
    rng = np.random.default_rng(5)
    cluster = rng.normal(0.0, 0.1, (400, 2))
    model = IncrementalGMM(n_inputs=1, initial_std=0.2, novelty_p=1e-4, split_every=0).fit(cluster[:100])
    assert model.n_components_ == 1
    model.partial_fit([3.0, -3.0])
    assert model.n_components_ == 2
    model.partial_fit(cluster[100:105])          # v = 6 > v_min, sp ~ 1 < sp_min: pruned
    assert model.n_components_ == 1
    model.partial_fit(cluster[105:])
    assert model.n_components_ == 1
    assert np.linalg.norm(model.means_[0]) < 0.05


def test_forgetting_follows_a_moved_stream():
    """sp decays by 1 - 1/T a row (sp_n = (1 - 1/T)(sp_{n-1} + 1) for one component), so the
    mean follows a stream that moved; without forgetting it is the mean of all rows."""
    rng = np.random.default_rng(7)
    X = np.vstack([rng.normal(0.0, 0.3, (3000, 2)), rng.normal(0.4, 0.3, (3000, 2))])
    kept = IncrementalGMM(n_inputs=1, initial_std=1.0, novelty_p=1e-12, forgetting_rows=0, split_every=0).fit(X)
    moving = IncrementalGMM(n_inputs=1, initial_std=1.0, novelty_p=1e-12, forgetting_rows=500, split_every=0).fit(X)
    assert kept.n_components_ == moving.n_components_ == 1
    np.testing.assert_allclose(kept.means_[0], X.mean(axis=0), atol=1e-9)
    assert np.abs(moving.means_[0] - 0.4).max() < 0.05 < np.abs(kept.means_[0] - 0.4).min()
    sp = 0.0
    for _ in range(len(X)):
        sp = (1 - 1 / 500) * (sp + 1.0)
    assert moving.sp_[0] == pytest.approx(sp, rel=1e-9)


def test_splitting_follows_a_curved_map():
    """One regime whose output bends (D = S^2): the split test breaks the one broad component
    that covers it into local lines; without splitting the regression stays far off."""
    rng = np.random.default_rng(8)
    S = rng.uniform(-2.0, 2.0, 8000)
    X = np.column_stack([S, S ** 2 + rng.normal(0.0, 0.05, S.size)])
    errors = {}
    for split_every in (0, 150):
        model = IncrementalGMM(n_inputs=1, initial_std=[4.0, 4.0], novelty_p=1e-9,
                               split_every=split_every).fit(X[:6000])
        errors[split_every] = np.sqrt(np.mean((model.predict(X[6000:, :1])[:, 0] - X[6000:, 1]) ** 2))
    assert errors[150] < 0.3 * errors[0], errors


def test_max_components_replaces_smallest_sp():
    rng = np.random.default_rng(6)
    model = IncrementalGMM(n_inputs=1, initial_std=0.2, novelty_p=1e-6, max_components=3, v_min=1e9)
    model.fit(rng.normal(0.0, 0.1, (200, 2)))
    model.partial_fit(rng.normal(10.0, 0.1, (100, 2)))
    assert model.n_components_ == 2
    for far in ([50.0, 50.0], [-50.0, 50.0], [50.0, -50.0]):    # each novel, sp = 1
        model.partial_fit(far)
        assert model.n_components_ == 3
    np.testing.assert_array_equal(model.means_[-1], [50.0, -50.0])
    assert (model.sp_[:2] > 50).all()


# ---------------------------------------------------------------- numerics
@pytest.mark.parametrize("update, n", [("exact", 100_000), ("engel_heinen", 30_000)])
def test_constant_and_repeated_rows_stay_spd(update, n):
    floor = 1e-3                       # high enough that the floor engages within n updates
    row = np.array([0.3, 1.0, -2.0, 4.0])
    model = IncrementalGMM(n_inputs=2, initial_std=0.5, covariance_floor=floor, covariance_update=update)
    model.fit(np.broadcast_to(row, (n, 4)))
    assert model.n_components_ == 1 and model.n_samples_seen_ == n
    assert_spd_finite(model, floor)
    np.testing.assert_allclose(model.means_[0], row)
    assert np.isfinite(model.predict(row[:2])).all()
    assert np.isfinite(model.score_samples(row)).all()

    rows = np.array([[0.0, 0.0, 1.0, 1.0], [0.1, 0.0, 1.1, 1.0], [0.0, 0.1, 1.0, 0.9]])
    model = IncrementalGMM(n_inputs=2, initial_std=0.5, covariance_floor=floor, covariance_update=update)
    model.fit(np.tile(rows, (n // 3, 1)))
    assert_spd_finite(model, floor)
    pred = model.predict(rows[:, :2])
    assert np.isfinite(pred).all()
    # the cycle is exactly linear; the floor (2e-3 x initial variance here) acts as a ridge on C_SS
    np.testing.assert_allclose(pred, rows[:, 2:], atol=0.02)


def test_default_floor_constant_rows_stay_spd():
    model = IncrementalGMM(n_inputs=3).fit(np.ones((30_000, 5)))
    assert_spd_finite(model, model.covariance_floor)
    assert np.isfinite(model.predict([[1.0, 1.0, 1.0], [1e3, -1e3, 0.0]])).all()


@pytest.mark.filterwarnings("ignore:overflow encountered")   # d2 = inf at 1e155: the fallback path
def test_far_query_is_finite():
    rng = np.random.default_rng(7)
    model = IncrementalGMM(n_inputs=2, initial_std=1.0).fit(three_cluster_data(rng, 1500))
    for scale in (1e3, 1e6, 1e100, 1e155):
        q = np.array([[scale, -scale], [scale, scale]])
        assert np.isfinite(model.predict(q)).all(), scale
    far = model.score_samples(np.array([[1e3, 1e3, 1e3]]))
    assert far.shape == (1,) and not np.isnan(far).any()


@pytest.mark.parametrize("refresh", [True, False])
def test_incremental_caches_match_recomputation(refresh, monkeypatch):
    if not refresh:
        monkeypatch.setattr(igmm_module, "_REFRESH_EVERY", 10**12)
    rng = np.random.default_rng(8)
    n = 12_000
    t = np.arange(n) / n
    S = np.column_stack([0.05 + 0.02 * np.sin(9 * t), 0.2 + 0.1 * t, 5 + 2 * np.cos(5 * t), 0.5 + 0.2 * t])
    S += rng.normal(0.0, [0.005, 0.01, 0.3, 0.03], S.shape)
    D = np.column_stack([S[:, 2] * 1.05, S[:, 3] + 0.1 * S[:, 0]]) + rng.normal(0.0, [0.2, 0.02], (n, 2))
    model = IncrementalGMM(n_inputs=4, initial_std=[0.01, 0.02, 0.5, 0.05, 0.5, 0.05])
    model.fit(np.hstack([S, D])[: n - 777])            # stop away from a refresh boundary
    model.partial_fit(np.hstack([S, D])[n - 777:])
    assert model.n_components_ >= 2
    ns = model.n_inputs
    for k, cov in enumerate(model.covariances_):
        np.testing.assert_allclose(model.precisions_[k], np.linalg.inv(cov), rtol=1e-6,
                                   atol=1e-6 * np.abs(model.precisions_[k]).max())
        assert model._logdet[k] == pytest.approx(np.linalg.slogdet(cov)[1], rel=1e-6)
        css = cov[:ns, :ns]
        np.testing.assert_allclose(model._prec_ss[k], np.linalg.inv(css), rtol=1e-6,
                                   atol=1e-6 * np.abs(model._prec_ss[k]).max())
        assert model._logdet_ss[k] == pytest.approx(np.linalg.slogdet(css)[1], rel=1e-6)
        reg = np.linalg.solve(css, cov[:ns, ns:]).T
        np.testing.assert_allclose(model._reg[k], reg, rtol=1e-6, atol=1e-6 * np.abs(reg).max())


# -------------------------------------------------------------- interface
def test_round_trip_json():
    rng = np.random.default_rng(9)
    model = IncrementalGMM(n_inputs=2, initial_std=np.array([1.0, 0.5, 2.0])).fit(three_cluster_data(rng, 2000))
    d = json.loads(json.dumps(model.to_dict()))
    back = IncrementalGMM.from_dict(d)
    assert back.get_params() == {**model.get_params(), "initial_std": [1.0, 0.5, 2.0]}
    for name in ("weights_", "means_", "covariances_", "sp_", "v_", "initial_std_"):
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
    assert back.n_components_ == model.n_components_ and back.n_samples_seen_ == model.n_samples_seen_
    S = rng.normal(0.0, 5.0, (50, 2))
    np.testing.assert_allclose(back.predict(S), model.predict(S), rtol=1e-10, atol=1e-12)
    X = three_cluster_data(rng, 50)
    np.testing.assert_allclose(back.score_samples(X), model.score_samples(X), rtol=1e-10)
    assert back.to_dict() == d
    again = IncrementalGMM.from_dict(json.loads(json.dumps(back.to_dict())))
    np.testing.assert_array_equal(again.predict(S), back.predict(S))
    # unfitted models round-trip too, and training can continue after loading
    assert IncrementalGMM.from_dict(json.loads(json.dumps(IncrementalGMM(3).to_dict()))).get_params() \
        == IncrementalGMM(3).get_params()
    back.partial_fit(X)
    model.partial_fit(X)
    np.testing.assert_allclose(back.predict(S), model.predict(S), rtol=1e-8, atol=1e-10)


def test_estimator_conventions_and_errors():
    model = IncrementalGMM(n_inputs=2, novelty_p=0.05)
    assert clone(model).get_params() == model.get_params()
    assert not [k for k in vars(model) if k.endswith("_")]
    with pytest.raises(NotFittedError):
        model.predict([0.0, 0.0])
    rng = np.random.default_rng(10)
    X = rng.normal(size=(100, 3))
    model.partial_fit(X[0])
    assert model.n_components_ == 1 and model.means_.shape == (1, 3) and model.covariances_.shape == (1, 3, 3)
    np.testing.assert_allclose(model.initial_std_, 0.1 * np.maximum(np.abs(X[0]), 1.0))
    assert model.partial_fit(X[1:]) is model
    assert model.n_samples_seen_ == 100
    assert model.fit(X[:10]).n_samples_seen_ == 10
    np.testing.assert_allclose(model.initial_std_, 0.1 * np.maximum(np.abs(X[:10]).max(axis=0), 1.0))
    with pytest.raises(ValueError):
        model.partial_fit([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError):
        model.partial_fit(np.zeros(4))
    with pytest.raises(ValueError):
        model.predict(np.zeros((2, 3)))
    with pytest.raises(ValueError):
        IncrementalGMM(n_inputs=3).fit(np.zeros((5, 3)))


def test_a_model_bound_to_a_buffer_learns_in_place_like_one_that_owns_its_state():
    """The state is one fixed-size vector: a bound model updates it in place, bit for bit as an
    unbound one, including component creation beyond the cap (replacement)."""
    from drake_avic.core.estimators.igmm import state_layout, state_size

    rng = np.random.default_rng(11)
    X = three_cluster_data(rng, 1500)
    params = dict(n_inputs=2, initial_std=0.3, novelty_p=0.05, max_components=2)   # 3 clusters > cap
    own = IncrementalGMM(**params)
    buffer = np.zeros(state_size(3, 2, 2))
    bound = IncrementalGMM.from_state(params, buffer, 3)
    assert not hasattr(bound, "n_components_")                      # zeros: nothing learned yet
    at_cap = []
    create = own._create
    own._create = lambda x: (at_cap.append(own.n_components_ == 2), create(x))
    for x in X:
        own.partial_fit(x)
        bound.partial_fit(x)
    assert sum(at_cap) >= 5 and own.n_components_ == bound.n_components_
    np.testing.assert_array_equal(bound.state_, own.state_)
    assert bound.state_ is buffer
    np.testing.assert_array_equal(bound.means_, state_layout(3, 2, 2).view(buffer, "means")[:bound.n_components_])
    S = rng.normal(0.0, 4.0, (20, 2))
    np.testing.assert_array_equal(IncrementalGMM.from_state(params, buffer.copy(), 3).predict(S), own.predict(S))
    with pytest.raises(ValueError, match="expected"):
        IncrementalGMM.from_state(params, np.zeros(5), 3)


def test_the_control_tick_path_learns_and_predicts_bit_for_bit_as_the_estimator():
    """`learn_state_row` / `regress_state_row` (the tick's path, no bound model) on a state vector
    give the estimator's `partial_fit` / `predict` exactly, and so does `learn_and_regress_state_row`
    (both in one call) row by row: first row, new components beyond the cap, cache refreshes
    (every 2000 updates), split tests and pruning included."""
    from drake_avic.core.estimators.igmm import (RowParams, learn_and_regress_state_row, learn_state_row,
                                                 regress_state_row, state_size)

    rng = np.random.default_rng(5)
    X = three_cluster_data(rng, 4500)
    params = dict(n_inputs=2, initial_std=0.3, novelty_p=0.05, max_components=2)   # 3 clusters > cap
    own = IncrementalGMM(**params)
    buffer, fused = np.zeros(state_size(3, 2, 2)), np.zeros(state_size(3, 2, 2))
    row = RowParams.of(IncrementalGMM(**params), n_features=3)
    assert regress_state_row(buffer, row, X[0, :2]) is None                 # nothing learned yet
    for x, s in zip(X, X[::-1, :2]):
        own.partial_fit(x)
        learn_state_row(buffer, row, params, x)
        np.testing.assert_array_equal(learn_and_regress_state_row(fused, row, params, x, s), own.predict(s))
    np.testing.assert_array_equal(buffer, own.state_)
    np.testing.assert_array_equal(fused, own.state_)
    for s in rng.normal(0.0, 4.0, (20, 2)):
        np.testing.assert_array_equal(regress_state_row(buffer, row, s), own.predict(s))


def test_the_forward_models_tick_state_is_the_forward_model():
    """AVIC's tick (`ForwardModelState` on a slot of its learned vector) learns and predicts as
    `IncrementalForwardModel` does, bit for bit, on a stream of contact-like features."""
    from drake_avic.core.estimators.forward_model import ForwardModelState, IncrementalForwardModel

    rng = np.random.default_rng(8)
    speed = np.abs(0.05 + 0.01 * rng.standard_normal(3000))
    force = np.where(np.arange(3000) < 1500, 3.0, 9.0) + 0.3 * rng.standard_normal(3000)
    S = np.column_stack([speed, 0.01 * np.abs(rng.standard_normal(3000)), force, 0.1 * force])
    model = IncrementalForwardModel(np.zeros(IncrementalForwardModel.state_size()))
    tick, state = ForwardModelState(), np.zeros(IncrementalForwardModel.state_size())
    assert tick.predict(state, S[0]) is None
    fused = state.copy()
    for prev, now in zip(S[:-1], S[1:]):
        model.update(prev, now[2:])
        tick.update(state, prev, now[2:])
        np.testing.assert_array_equal(tick.predict(state, now), model.predict(now))
        np.testing.assert_array_equal(tick.learn_and_predict(fused, prev, now[2:], now), model.predict(now))
    np.testing.assert_array_equal(state, model.gmm.state_)
    np.testing.assert_array_equal(fused, model.gmm.state_)
    assert model.n_components >= 2


@pytest.mark.parametrize("params", [{"forgetting_rows": 1.0}, {"split_every": -1}, {"split_every": 1.5},
                                    {"split_threshold": 0.0}])
def test_impossible_forgetting_and_split_parameters_are_refused(params):
    with pytest.raises(ValueError, match=next(iter(params))):
        IncrementalGMM(n_inputs=1, **params).partial_fit(np.zeros(2))
