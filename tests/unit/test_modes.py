"""ModeLibrary (BIRCH mode recognition, Algorithm 1 lines 4-7) and friction_feature (eq:mu_f_R)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.cluster import Birch

from drake_avic.core.estimators.modes import FREE_SPACE_FEATURE, ModeLibrary, friction_feature

S1, TABLE, S2, S3 = 0.24, 0.40, 0.514, 0.574
FREE = None                                    # free space: sentinel feature


def batch(rng, mu, n=100, noise=0.008):
    if mu is FREE:                             # no contact: R ~ 0 -> sentinel
        return friction_feature(rng.normal(0, 0.05, n), np.abs(rng.normal(0, 0.2, n)))
    return mu + noise * rng.standard_normal(n)


def visit(lib, rng, surfaces, truth, current, noise=0.008):
    """Decide one batch per surface in order; check new / recognised; return the current mode."""
    for s in surfaces:
        d = lib.decide(batch(rng, s, noise=noise), current)
        if s in truth:
            assert not d.new and d.mode == truth[s], (s, d)
            assert d.confidence >= 0.8 and d.runner_up_confidence <= 0.5, (s, d)
            assert d.transition == (d.mode != current)
        else:
            assert d.new and d.mode == len(truth) and d.transition, (s, d)
            truth[s] = d.mode
        current = d.mode
    return current


def test_two_modes_created_then_recognised():
    rng = np.random.default_rng(1)
    lib = ModeLibrary()
    d0 = lib.decide(batch(rng, S1), None)
    assert (d0.mode, d0.new, d0.confidence) == (0, True, 0.0)
    d1 = lib.decide(batch(rng, 0.57), 0)
    assert (d1.mode, d1.new, d1.transition) == (1, True, True)
    truth = {S1: 0, 0.57: 1}
    visit(lib, rng, [S1, 0.57] * 8 + [0.57, S1, S1], truth, 1)
    assert lib.mode_count == 2
    assert [m.visits for m in lib.modes] == [11, 10]
    assert lib.modes[0].mean == pytest.approx(S1, abs=0.003)
    assert lib.modes[1].std == pytest.approx(0.008, rel=0.2)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("noise", [0.005, 0.01])
def test_close_frictions_and_free_space_four_modes(seed, noise):
    rng = np.random.default_rng(seed)
    lib = ModeLibrary()
    truth, current = {}, None
    surfaces = [TABLE, S2, S3, FREE]
    for _ in range(5):
        current = visit(lib, rng, [surfaces[i] for i in rng.permutation(4)], truth, current, noise)
    assert lib.mode_count == 4 and len(set(truth.values())) == 4


def test_close_mode_found_after_many_visits_of_its_neighbour():
    """Raw BIRCH lets a heavy S2 subcluster swallow a first S3 batch; the library does not."""
    rng = np.random.default_rng(3)
    raw = Birch(threshold=0.02, n_clusters=None)
    for _ in range(10):
        raw.partial_fit(batch(rng, S2)[:, None])
    raw.partial_fit(batch(rng, S3)[:, None])
    assert raw.subcluster_centers_.shape[0] == 1            # the BIRCH absorption effect

    lib, truth = ModeLibrary(), {}
    current = visit(lib, rng, [S2] * 20, truth, None)
    current = visit(lib, rng, [S3, S2, S3, S3, S2], truth, current)
    assert lib.mode_count == 2
    assert lib.modes[0].mean == pytest.approx(S2, abs=0.003)


def test_node_splits_do_not_confuse_modes():
    rng = np.random.default_rng(4)
    lib, truth = ModeLibrary(branching_factor=3), {}
    surfaces = [S1, TABLE, S2, S3, FREE, 0.75, 0.95]
    current = None
    for _ in range(3):
        current = visit(lib, rng, [surfaces[i] for i in rng.permutation(len(surfaces))],
                        truth, current, noise=0.01)
    assert lib.mode_count == len(surfaces)


def test_normal_force_does_not_create_modes():
    rng = np.random.default_rng(5)
    lib = ModeLibrary()
    decisions = []
    for R in [5.0, 10.0, 15.0, 5.0, 15.0, 10.0]:
        ft = TABLE * R + rng.normal(0, 0.04, 100)            # N
        decisions.append(lib.decide(friction_feature(ft, R), decisions[-1].mode if decisions else None))
    # vectors (direction of motion changes) and a per-sample R give the same mode
    R = rng.uniform(5, 15, 100)
    angle = rng.uniform(0, 2 * np.pi)
    ft = (TABLE * R + rng.normal(0, 0.04, 100))[:, None] * [np.cos(angle), np.sin(angle), 0.0]
    decisions.append(lib.decide(friction_feature(ft, R, axis=-1), 0))
    assert decisions[0].new and lib.mode_count == 1
    assert all(d.mode == 0 and not d.new and not d.transition and d.confidence >= 0.8
               for d in decisions[1:])


def test_spikes_keep_the_current_mode_and_stay_out_of_the_library():
    rng = np.random.default_rng(6)
    lib = ModeLibrary()
    lib.decide(batch(rng, S1), None)
    lib.decide(batch(rng, S2), 0)
    spiky = batch(rng, S1)
    spiky[rng.choice(100, 5, replace=False)] = [0.9, 1.4, 0.0, 0.9, 2.5]
    d = lib.decide(spiky, 0)
    assert (d.mode, d.new, d.transition) == (0, False, False) and d.confidence >= 0.9
    assert lib.mode_count == 2
    assert lib.decide(batch(rng, 0.9), 0).new                 # the spike did not become S1


def test_ambiguous_mixture_and_input_checks():
    rng = np.random.default_rng(7)
    lib = ModeLibrary()
    lib.decide(batch(rng, S1), None)
    lib.decide(batch(rng, S3), 0)
    mixed = np.concatenate([batch(rng, S1, 60), batch(rng, S3, 40)])
    before = lib.to_dict()
    d = lib.decide(mixed, 1)
    assert d.ambiguous and not d.new and d.mode == 0 and d.confidence == pytest.approx(0.6, abs=0.02)
    assert lib.to_dict() == before                            # nothing learned from a mixture
    with pytest.raises(ValueError):
        lib.decide(batch(rng, S1, 19), 0)                     # < min_batch
    with pytest.raises(ValueError):
        lib.decide(np.full(50, np.nan), 0)
    x = batch(rng, S3)
    shares = lib.peek(x)
    assert shares == lib.peek(x) and shares[1] >= 0.8 and shares[0] == 0.0
    assert lib.modes[1].visits == 1                           # peek does not update
    assert lib.decide(x, 1).shares == shares



def test_under_noise_a_batch_mostly_of_a_known_mode_founds_no_mode_from_its_tails():
    # A touch-down on the table under noise: 61 % of the batch within tolerance of the table's
    # mode, 39 % beyond it (the transient, the tails). Without noise that is a mixture with a
    # new surface, founded from the novel samples; under noise it is the table still.
    rng = np.random.default_rng(3)
    lib = ModeLibrary()
    lib.decide(batch(rng, TABLE), None)
    touch_down = np.concatenate([batch(rng, TABLE, 61), batch(rng, TABLE + 0.05, 39)])
    before = lib.to_dict()
    d = lib.decide(touch_down, 0, noisy=True)
    assert d.ambiguous and not d.new and d.mode == 0 and d.confidence == pytest.approx(0.61, abs=0.03)
    assert lib.to_dict() == before                                    # nothing learned from it
    assert lib.decide(touch_down.copy(), 0).new                       # the clean rule founds a mode
    lib = ModeLibrary()
    lib.decide(batch(rng, TABLE), None)
    onto_new = np.concatenate([batch(rng, TABLE, 35), batch(rng, S2, 65)])   # mostly a new surface
    d = lib.decide(onto_new, 0, noisy=True)
    assert d.new and d.mode == 1 and d.novel_share == pytest.approx(0.65, abs=0.03)

def test_free_space_feature_is_finite():
    assert friction_feature(3.0, 0.0) == FREE_SPACE_FEATURE
    assert friction_feature(3.0, 1e-12) == FREE_SPACE_FEATURE
    assert friction_feature(3.0, -2.0) == FREE_SPACE_FEATURE
    assert friction_feature(3.0, 10.0) == pytest.approx(0.3)
    out = friction_feature(np.array([[3.0, 4.0], [1.0, 0.0], [0.5, 0.5]]),
                           np.array([10.0, 0.0, 1e-12]), axis=-1)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, [0.5, FREE_SPACE_FEATURE, FREE_SPACE_FEATURE])
    with pytest.raises(ValueError):
        friction_feature(1.0, 1.0, min_normal_force_N=0.0)


def test_json_round_trip_preserves_modes_and_decisions():
    rng = np.random.default_rng(8)
    lib, truth = ModeLibrary(), {}
    current = None
    for _ in range(3):
        current = visit(lib, rng, [S1, S2, S3, FREE, TABLE], truth, current)
    copy = ModeLibrary.from_dict(json.loads(json.dumps(lib.to_dict())))
    assert copy.mode_count == lib.mode_count == 5
    assert copy.modes == lib.modes
    assert copy.get_params() == lib.get_params()
    assert np.array_equal(copy.state_, lib.state_)
    fresh = [batch(rng, s) for s in [S3, S2, TABLE, 0.8, FREE, S1, 0.8, S2, S3]]
    cur_a = cur_b = current
    for x in fresh:                # BIRCH is rebuilt from the state for every batch: exactly the same
        a, b = lib.decide(x, cur_a), copy.decide(x, cur_b)
        assert a == b
        cur_a, cur_b = a.mode, b.mode
    assert copy.mode_count == lib.mode_count == 6
    assert np.array_equal(copy.state_, lib.state_)


def test_the_state_is_one_fixed_size_array_with_named_parts():
    rng = np.random.default_rng(9)
    lib = ModeLibrary(max_modes=3, max_subclusters=4)
    assert lib.state_size == 1 + 3 * 5 + 2 * 3 * 4
    visit(lib, rng, [S1, S3, S1], {}, None)
    assert lib.mode_count == 2 and lib.centroids_.shape == (3, 4)
    on_a_view = ModeLibrary(max_modes=3, max_subclusters=4).set_state(lib.state_.copy(), copy=False)
    x = batch(rng, S3)
    assert on_a_view.decide(x, 0) == lib.decide(x, 0) and np.array_equal(on_a_view.state_, lib.state_)
    lib.decide(batch(rng, TABLE), 1)
    with pytest.raises(ValueError, match="max_modes=3"):
        lib.decide(batch(rng, 0.9), 2)
    with pytest.raises(ValueError, match="do not fit max_modes=2"):
        ModeLibrary(max_modes=2).state_from_dict(lib.to_dict())
    with pytest.raises(ValueError, match="has 8 values"):
        ModeLibrary(max_modes=1, max_subclusters=1).set_state(np.zeros(3))
    with pytest.raises(ValueError, match="version 7"):
        ModeLibrary.from_dict({**lib.to_dict(), "version": 7})


def test_a_mode_with_more_centroids_than_its_slots_keeps_a_merged_summary():
    """More subclusters than `max_subclusters` (a long contact phase) merge the closest ones
    (weights summed, the weighted mean kept) instead of failing the trial."""
    from drake_avic.core.estimators.modes import _merged
    c = np.array([0.10, 0.50, 0.11, 0.90, 0.52])
    w = np.array([1.0, 2.0, 3.0, 1.0, 2.0])
    merged_c, merged_w = _merged(c, w, 3)
    assert len(merged_c) == 3 and merged_w.sum() == w.sum()
    np.testing.assert_allclose(merged_c, [(0.10 + 3 * 0.11) / 4, 0.51, 0.90])
    assert (merged_c * merged_w).sum() == pytest.approx((c * w).sum())
    same_c, same_w = _merged(c, w, 5)
    assert same_c is c and same_w is w
