"""IncrementalGMM against scikit-learn's batch EM on stationary streams (benchmarks/bench_igmm_accuracy.py),
its adaptivity after a change of regime, and the state saved before the running spread.

The numbers are measured ones (the benchmark's table, seeds fixed); the bounds are the issue's
targets (log-likelihood within 0.5 nats/sample of EM, prediction RMSE <= 1.3 x EM's), met at
every seed 0-8 of both streams with the constructor defaults (the numbers in the comments).
"""
from __future__ import annotations

import importlib.util
import pickle
from pathlib import Path

import numpy as np
import pytest

from drake_avic.core.estimators.forward_model import IncrementalForwardModel
from drake_avic.core.estimators.igmm import IncrementalGMM, state_layout, state_size, upgrade_state

_spec = importlib.util.spec_from_file_location(
    "bench_igmm_accuracy", Path(__file__).parents[2] / "benchmarks" / "bench_igmm_accuracy.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

# EM's component counts are BIC's choice among 1..12 on these samples (the benchmark), fixed here
# so that each test fits one mixture.
CASES = [  # stream, seed, EM components, max gap (nats/sample), max RMSE ratio: the 0.5 and 1.3
    ("contact", 0, 5, 0.5, 1.3),           # measured 0.12, 1.01 (novel rows updating nothing: 0.02, 1.00)
    ("contact", 1, 8, 0.5, 1.3),           # measured 0.13, 1.01 (0.12, 1.01)
    ("regimes6d", 0, 10, 0.5, 1.3),        # measured -0.01, 0.91 (0.56, 0.87)
    ("regimes6d", 6, 12, 0.5, 1.3),        # measured 0.23, 1.00 (0.65, 1.19)
    ("regimes6d", 8, 12, 0.5, 1.3),        # measured 0.32, 1.27 (0.47, 1.16)
]


@pytest.mark.parametrize("stream, seed, k_em, max_gap, max_ratio", CASES)
def test_close_to_batch_em_on_a_stationary_stream(stream, seed, k_em, max_gap, max_ratio):
    X = bench.STREAMS[stream](10_000, seed)
    em = bench.fit_em(X[:6000], seed=seed, n_components=k_em)
    r = bench.evaluate(stream, seed, em=em)
    assert r["gap"] <= max_gap and r["ratio"] <= max_ratio, r


def test_follows_a_change_of_regime():
    """6000 rows of `contact`, then 3000 of a changed world (every force and torque 1.8 x: new
    friction and drag laws): on the new world the model comes within 0.5 nats/sample of EM fitted
    on the new rows alone (measured -0.04; 1.32 when novel rows updated nothing), 3 nats better
    than the model that stopped at the change (6.71), and predicts within 1.3 x EM's RMSE (1.01)."""
    old, new = bench.contact(6000, 3), bench.contact(9000, 13)
    new[:, 2:] *= 1.8
    em = bench.fit_em(new[:3000], seed=3, n_components=3)          # BIC's choice
    before = bench.compare(bench.fit_igmm(old), em, new[5000:])
    after = bench.compare(bench.fit_igmm(np.vstack([old, new[:3000]])), em, new[5000:])
    assert after["gap"] <= 0.5 and after["gap"] <= before["gap"] - 3.0, (before, after)
    assert after["ratio"] <= 1.3, after


def test_a_state_saved_before_the_running_spread_still_loads():
    """An old state vector (2 x n_features doubles shorter, same layout otherwise) upgrades to
    today's size with the mixture's moments as the spread; the mixture itself is unchanged."""
    X = bench.contact(3000, 4)
    model = bench.fit_igmm(X, initial_std=0.5)
    n = X.shape[1]
    before_split = state_layout(n, 4, 12).slices["split_r"].start
    old = model.state_[: before_split - 2 * n].copy()
    new = upgrade_state(old, n, 4, 12)
    np.testing.assert_array_equal(new[: old.size], old)
    layout = state_layout(n, 4, 12)
    w, mu, cov = model.weights_, model.means_, model.covariances_
    mean = w @ mu
    np.testing.assert_allclose(layout.view(new, "data_mean"), mean)
    var = w @ (np.diagonal(cov, axis1=1, axis2=2) + (mu - mean) ** 2)
    np.testing.assert_allclose(layout.view(new, "data_m2") / model.n_samples_seen_, var)
    np.testing.assert_allclose(var, X.var(axis=0), rtol=0.5)          # the data's spread, roughly
    assert upgrade_state(new, n, 4, 12) is new
    fm = IncrementalForwardModel(IncrementalForwardModel.upgrade_state(old))
    S = X[:50, :4] * bench.FEATURE_SCALE[:4]
    np.testing.assert_array_equal(fm.predict(S[0]), IncrementalForwardModel(model.state_.copy()).predict(S[0]))
    with pytest.raises(ValueError, match="expected"):
        upgrade_state(old[:-1], n, 4, 12)
    # a dump from before the spread (no data_mean_ / data_m2_) loads likewise
    d = model.to_dict()
    del d["state"]["data_mean_"], d["state"]["data_m2_"]
    back = IncrementalGMM.from_dict(d)
    np.testing.assert_allclose(back._all_data_mean, mean)


def test_pickle_and_deepcopy_keep_the_views_of_the_buffer():
    import copy

    model = bench.fit_igmm(bench.contact(500, 5))
    for clone in (pickle.loads(pickle.dumps(model)), copy.deepcopy(model)):
        x = bench.contact(10, 6)
        clone.partial_fit(x)
        model_copy = IncrementalGMM.from_state(model.get_params(), model.state_.copy(), 6).partial_fit(x)
        np.testing.assert_array_equal(clone.state_, model_copy.state_)
        assert clone._hdr.base is not None and np.shares_memory(clone._hdr, clone.state_)


def test_a_state_saved_before_the_split_statistics_still_loads():
    """A state vector without the split statistics (the end of today's) upgrades with them empty:
    the mixture is the same, and learning goes on from it."""
    X = bench.contact(3000, 5)
    model = bench.fit_igmm(X, initial_std=0.5)
    n = X.shape[1]
    old = model.state_[: state_layout(n, 4, 12).slices["split_r"].start].copy()
    new = upgrade_state(old, n, 4, 12)
    assert new.shape == (state_size(n, 4, 12),)
    np.testing.assert_array_equal(new[: old.size], old)
    assert not new[old.size:].any()
    upgraded = IncrementalGMM.from_state(model.get_params(), new, n)
    np.testing.assert_array_equal(upgraded.predict(X[:5, :4]), model.predict(X[:5, :4]))
    upgraded.partial_fit(X[:200])
    assert np.isfinite(upgraded.score(X[:50]))


def test_avic_reads_a_learned_state_of_the_old_size():
    """A learned_state.json's controller_state from before the running spread (models 17 x 1363)
    is read by AVICLaw at today's size, predicting as the model that wrote it."""
    from drake_avic.core.laws.avic import AVICLaw

    law = AVICLaw(np.full(6, 100.0), np.full(6, 1000.0))
    learned = law.initial_learned()
    model = law.model(0, learned)
    for x in bench.contact(1000, 7) * bench.FEATURE_SCALE:
        model.update(x[:4], x[4:])
    dump = law.export_learned_state(learned)
    before_split = state_layout(6, 4, 12).slices["split_r"].start
    old = {**dump, "models": [row[: before_split - 12] for row in dump["models"]]}
    back = law.import_learned_state(old)
    S = np.array([0.05, 0.08, 3.0, 0.2])
    np.testing.assert_array_equal(law.models(back)[0].predict(S), law.models(learned)[0].predict(S))
    np.testing.assert_array_equal(law.import_learned_state(dump), learned)
