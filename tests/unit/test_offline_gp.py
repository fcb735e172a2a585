"""The offline hybrid GP baseline (Khader et al. 2020) on a synthetic two-mode sliding point.

A point on a line is pushed by u (m/s²) against Coulomb friction that switches
when the position crosses x = 0.5 m: μ = 0.1 before, 0.6 after (0.9 for the
unseen environment, the paper's H3 test), dt = 0.01 s,

    Δx = v dt + n_x,   Δv = (u − μ(x) g sign v) dt + n_v.

Demonstrations differ in start state and push level, so the guard cannot be
learned from time or speed alone. No Drake here (the conftest imports it, this
module does not).
"""
from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone

from drake_avic.experiments.offline_gp import OfflineHybridGPModel, as_state_action

G, DT, X_SWITCH = 9.81, 0.01, 0.5
SIGMA_X, SIGMA_V = 1e-4, 2e-3


def slide(seed, mu_after=0.6, mu_before=0.1, T=100):
    """One noisy demonstration: dict(X (T, 2) = [x, v], U (T, 1)) and the true mode per transition."""
    rng = np.random.default_rng(seed)
    u_base, v0 = rng.uniform(5.0, 7.0), rng.uniform(0.0, 1.2)
    phase = rng.uniform(0, 2 * np.pi)
    U = u_base + 0.4 * np.sin(2 * np.pi * 1.5 * DT * np.arange(T) + phase)
    X = np.zeros((T, 2))
    X[0] = [rng.uniform(-0.2, 0.1), v0]
    modes = np.zeros(T - 1, dtype=int)
    for t in range(T - 1):
        x, v = X[t]
        modes[t] = int(x >= X_SWITCH)
        mu = mu_after if modes[t] else mu_before
        v_next = v + (U[t] - mu * G * np.sign(v)) * DT + SIGMA_V * rng.standard_normal()
        X[t + 1] = [x + v * DT + SIGMA_X * rng.standard_normal(), max(v_next, 0.0)]
    return {"X": X, "U": U[:, None]}, modes


TRAIN_SEEDS = range(10)
HELD_OUT_SEEDS = range(100, 105)


@pytest.fixture(scope="module")
def data():
    return [slide(s) for s in TRAIN_SEEDS]


@pytest.fixture(scope="module")
def model(data):
    return OfflineHybridGPModel(max_points_per_mode=250, random_state=0).fit([d for d, _ in data])


def _switch_positions(model, traj):
    X, U = traj["X"], traj["U"]
    z = model.predict_mode(X[:-1], U[:-1])
    flips = np.flatnonzero(np.diff(z) != 0)
    return z, 0.5 * (X[flips, 0] + X[flips + 1, 0])


def test_dp_gmm_recovers_the_two_friction_modes(model, data):
    true = np.concatenate([z for _, z in data])
    assert model.n_modes_ == 2
    agreement = max(np.mean(model.labels_ == true), np.mean(model.labels_ != true))
    assert agreement >= 0.9
    # relabelled by time: mode 0 is the low-friction mode the task starts in
    assert np.mean(model.labels_ == true) >= 0.9
    assert len(model.trajectory_labels_) == len(data)
    assert model.mode_weights_.sum() == pytest.approx(1.0)
    assert set(model.component_modes_) <= {-1, 0, 1}
    assert model.fit_time_s_ > 0 and model.fit_time_s_ >= model.gp_time_s_


def test_without_merging_the_dp_gmm_over_segments(data):
    # documents why merge_modes exists: the mixture tiles the curved trajectories
    raw = OfflineHybridGPModel(merge_modes=False, max_points_per_mode=60, random_state=0)
    raw.fit([d for d, _ in data])
    assert raw.n_modes_ > 2


def test_guard_switches_near_the_friction_boundary(model):
    errors = []
    for seed in HELD_OUT_SEEDS:
        traj, true = slide(seed)
        z, switch_x = _switch_positions(model, traj)
        assert z[0] == 0 and z[-1] == 1 and len(switch_x) == 1  # one clean 0 -> 1 transition
        errors.append(abs(switch_x[0] - X_SWITCH))
        assert np.mean(z == true) >= 0.97
    # the point moves ≈ 0.02-0.03 m per step near the switch: within about one step
    assert max(errors) < 0.05
    assert np.median(errors) < 0.025
    assert model.guard_params_ is not None  # C, gamma from leave-trajectories-out CV


def test_state_only_guard_is_sharper_and_gives_probabilities(data):
    m = OfflineHybridGPModel(guard_inputs="state", guard_probability=True, max_points_per_mode=100,
                             random_state=0).fit([d for d, _ in data])
    assert list(m.guard_columns_) == [0, 1]
    for seed in HELD_OUT_SEEDS:
        traj, _ = slide(seed)
        _, switch_x = _switch_positions(m, traj)
        assert len(switch_x) == 1 and abs(switch_x[0] - X_SWITCH) < 0.03
        p = m.predict_mode_proba(traj["X"][:-1], traj["U"][:-1])
        assert p.shape == (len(traj["X"]) - 1, 2) and np.allclose(p.sum(axis=1), 1.0)
        assert p[0, 0] > 0.5 and p[-1, 1] > 0.5
        assert np.mean(p.argmax(axis=1) == m.predict_mode(traj["X"][:-1], traj["U"][:-1])) > 0.95


def test_one_step_prediction_with_feedback_is_accurate(model):
    for seed in HELD_OUT_SEEDS:
        traj, true = slide(seed)
        X, U = traj["X"], traj["U"]
        pred, var, modes = model.predict_one_step(X[:-1], U[:-1], return_var=True, return_mode=True)
        assert pred.shape == var.shape == (len(X) - 1, 2) and modes.shape == (len(X) - 1,)
        err = pred - X[1:]
        rms = np.sqrt(np.mean(err**2, axis=0))
        scale = np.sqrt(np.mean(np.diff(X, axis=0) ** 2, axis=0))
        assert np.all(rms < 0.3 * scale), (rms, scale)
        # away from guard errors the velocity error is at the process-noise level
        ok = modes == true
        assert np.median(np.abs(err[ok, 1])) < 2 * SIGMA_V
        assert np.all(var > 0)
    assert model.last_prediction_time_s_ > 0
    # single sample in, single sample out
    x1 = model.predict_one_step(X[0], U[0])
    assert x1.shape == (2,) and np.allclose(x1, pred[0])


def _long_term(model, traj):
    X, U = traj["X"], traj["U"]
    means, variances, modes = model.predict_long_term(X[0], U[:-1])
    err = np.abs(means - X[1:])
    return err, variances, modes


def test_long_term_prediction_on_a_seen_environment(model):
    max_pos_err, z_max = [], []
    for seed in HELD_OUT_SEEDS:
        traj, true = slide(seed)
        err, var, modes = _long_term(model, traj)
        H = len(traj["X"]) - 1
        assert err.shape == var.shape == (H, 2) and modes.shape == (H,)
        max_pos_err.append(err[:, 0].max())
        z_max.append(np.max(err / np.sqrt(var)))
        # the predicted mode sequence switches once, from the start mode to the second
        assert modes[0] == 0 and modes[-1] == 1 and np.count_nonzero(np.diff(modes)) == 1
        # variance grows along the horizon (open loop: no feedback shrinks it); it may dip
        # for a few steps at the switch, where the leading sigma points brake first
        assert np.all(var[-1] > 10 * var[0])
        assert np.all(np.mean(np.diff(var, axis=0) >= 0, axis=0) > 0.9)
        assert np.all(var[-1] >= var.max(axis=0) * 0.999)
        probs = model.last_mode_probabilities_
        assert probs.shape == (H, 2) and np.allclose(probs.sum(axis=1), 1.0)
    # ~1 m travelled over 99 steps; the mean stays within a few cm
    assert np.median(max_pos_err) < 0.02 and max(max_pos_err) < 0.06
    assert np.median(z_max) < 4.0  # the measured path stays mostly inside the predicted band
    assert model.last_prediction_time_s_ > 0


def test_unseen_friction_breaks_the_offline_long_term_prediction(model):
    """H3: trained on μ = 0.6 after the switch, tested on μ = 0.9 (same starts and pushes)."""
    seen_err, unseen_err, outside, one_step_seen, one_step_unseen = [], [], [], [], []
    for seed in HELD_OUT_SEEDS:
        seen, _ = slide(seed)
        unseen, _ = slide(seed, mu_after=0.9)
        e_seen, _, _ = _long_term(model, seen)
        e_unseen, var, _ = _long_term(model, unseen)
        seen_err.append(e_seen[:, 0].max())
        unseen_err.append(e_unseen[:, 0].max())
        outside.append(np.mean(e_unseen[:, 0] > 3 * np.sqrt(var[:, 0])))
        for traj, out in ((seen, one_step_seen), (unseen, one_step_unseen)):
            X, U = traj["X"], traj["U"]
            out.append(np.sqrt(np.mean((model.predict_one_step(X[:-1], U[:-1])[:, 1] - X[1:, 1]) ** 2)))
    seen_err, unseen_err = np.array(seen_err), np.array(unseen_err)
    assert np.median(unseen_err) > 5 * np.median(seen_err)
    assert np.all(unseen_err > 0.1)  # the model lets the point slide as freely as in training
    assert np.median(outside) > 0.3  # the true path leaves the predicted ±3σ band
    # with measured-state feedback the error is bounded, yet still worse than on the seen surface
    assert np.median(one_step_unseen) > 2 * np.median(one_step_seen)
    assert np.median(one_step_unseen) < 0.2 * np.median(unseen_err)


def test_task_space_style_single_mode_and_input_formats():
    """p(F_{t+1} | F_t, v_t): 1-D state, 1-D action, one mode; tuples, dicts and T-1 actions."""
    rng = np.random.default_rng(3)
    trajs = []
    for i in range(3):
        v = 0.1 * np.sin(np.linspace(0, 4, 80) + i)
        F = np.zeros(81)
        for t in range(80):
            F[t + 1] = 0.9 * F[t] - 5.0 * v[t] + 0.01 * rng.standard_normal()
        trajs.append((F, v) if i == 0 else {"states": F[:, None], "actions": v[:, None]})
    X0, U0 = as_state_action(trajs[0])
    assert X0.shape == (81, 1) and U0.shape == (80, 1)
    m = OfflineHybridGPModel(max_points_per_mode=100, random_state=0).fit(trajs)
    assert (m.n_state_, m.n_action_, m.n_modes_) == (1, 1, 1)
    assert np.all(m.predict_mode(X0[:-1], U0) == 0)
    pred = m.predict_one_step(X0[:-1], U0)
    assert pred.shape == (80, 1) and np.sqrt(np.mean((pred - X0[1:]) ** 2)) < 0.02
    means, var, modes = m.predict_long_term(X0[0], U0[:, 0], P0=[1e-4])
    assert means.shape == (80, 1) and np.all(modes == 0) and var[0, 0] > 0
    # a single (X, U) tuple of arrays is one trajectory; clone/get_params follow scikit-learn
    single = clone(m).set_params(max_points_per_mode=50).fit((X0, U0))
    assert single.n_modes_ == 1 and single.get_params()["max_points_per_mode"] == 50


def test_errors():
    m = OfflineHybridGPModel()
    with pytest.raises(RuntimeError):
        m.predict_one_step(np.zeros(2), np.zeros(1))
    with pytest.raises(ValueError):
        as_state_action((np.zeros((5, 2)), np.zeros((2, 1))))
    with pytest.raises(KeyError):
        as_state_action({"X": np.zeros((5, 2))})


def test_transition_stride_keeps_the_one_row_step(data):
    """Every 4th transition, Δx still x_{t+1} − x_t: the same dynamics from a quarter of the samples."""
    trajs = [d for d, _ in data]
    m = OfflineHybridGPModel(transition_stride=4, max_points_per_mode=250, random_state=0).fit(trajs)
    T = len(trajs[0]["X"]) - 1
    assert [len(lab) for lab in m.trajectory_labels_] == [len(range(0, T, 4))] * len(trajs)
    held_out, _ = slide(HELD_OUT_SEEDS[0])
    X, U = held_out["X"], held_out["U"]
    err = m.predict_one_step(X[:-1], U[:-1]) - X[1:]
    assert np.sqrt(np.mean(err[:, 1] ** 2)) < 5 * SIGMA_V
    with pytest.raises(ValueError, match="transition_stride"):
        OfflineHybridGPModel(transition_stride=0).fit(trajs)


def test_kernel_bounds_are_respected(data):
    m = OfflineHybridGPModel(max_points_per_mode=100, amplitude_bounds=(1e-2, 4.0), length_scale_bounds=(0.3, 1e3),
                             random_state=0).fit([d for d, _ in data])
    for mode in m.gps_:
        for gp in mode:
            params = gp.kernel_.get_params()
            assert 1e-2 - 1e-9 <= params["k1__k1__constant_value"] <= 4.0 + 1e-9
            assert np.all(np.asarray(params["k1__k2__length_scale"]) >= 0.3 - 1e-9)
