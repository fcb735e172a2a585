"""Approach velocity for a desired impact force (paper, `eq:vel_update`, `sec:exp-smooth_motion`)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from drake_avic.core.estimators.approach_velocity import ApproachVelocityModel

F_D = 8.0  # N, the H4 experiment's desired impact force


def linear(v: float) -> float:
    return 60.0 * v + 2.0


def mildly_nonlinear(v: float) -> float:
    return 50.0 * v + 100.0 * v**2


def saturating(v: float) -> float:
    return 80.0 * v / (1.0 + 3.0 * v) + 0.5


def _run(model: ApproachVelocityModel, law, trials: int, noise_N: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(trials):
        v = model.velocity_
        F = law(v) + rng.normal(0.0, noise_N)
        out.append((v, F))
        model.update(v, F)
    return out


def test_initial_state():
    m = ApproachVelocityModel(desired_force_N=F_D)
    assert m.velocity_ == 0.05 and m.history_ == [] and m.coef_ is None and m.step_ == "initial"
    assert not m.is_converged() and m.predict_force(0.1) is None


def test_one_record_uses_beta_step():
    m = ApproachVelocityModel(desired_force_N=F_D, beta=0.004, v_nominal=0.3)
    F = linear(0.05)  # 5 N
    v_next = m.update(0.05, F)
    assert v_next == pytest.approx(0.05 + 0.004 * (F_D - F)) and m.velocity_ == v_next
    assert m.step_ == "beta" and m.coef_ is None and m.history_ == [(0.05, 5.0)]


def test_one_record_too_strong_steps_at_least_by_the_inverse_secant():
    # multi_collision's block in trial 1: 16 N at 0.030 m/s; beta = 0.001 would only reach 0.022
    m = ApproachVelocityModel(desired_force_N=F_D, beta=0.001, v_nominal=0.3)
    assert m.update(0.030, 16.0) == pytest.approx(0.030 * F_D / 16.0) and m.step_ == "beta"
    # a beta above v / F is kept: the secant only lengthens a step that slows down
    m = ApproachVelocityModel(desired_force_N=F_D, beta=0.01, v_nominal=0.3)
    assert m.update(0.05, 10.0) == pytest.approx(0.05 + 0.01 * (F_D - 10.0))


@pytest.mark.parametrize("v1", [0.12, 0.2, 0.3])
def test_the_secant_step_does_not_overshoot_a_law_with_a_nonnegative_intercept(v1):
    # linear(v) = 60 v + 2 reaches F_d at 0.1 m/s; from above, the step lands between it and v1
    m = ApproachVelocityModel(desired_force_N=F_D, beta=0.001, v_nominal=0.3)
    v2 = m.update(v1, linear(v1))
    assert 0.1 <= v2 < v1 + 0.001 * (F_D - linear(v1))


@pytest.mark.parametrize("law", [linear, mildly_nonlinear, saturating])
def test_converges_within_10_percent_in_5_trials(law):
    m = ApproachVelocityModel(desired_force_N=F_D, beta=0.005, v_min=0.005, v_nominal=0.3)
    recs = _run(m, law, 5)
    hit = [k for k, (_, F) in enumerate(recs) if abs(F - F_D) <= 0.1 * F_D]
    assert hit, recs
    assert all(abs(F - F_D) <= 0.1 * F_D for _, F in recs[hit[0]:])  # and stays there
    assert abs(law(m.velocity_) - F_D) <= 0.1 * F_D
    assert m.is_converged(0.1)


def test_linear_law_regression_is_exact():
    m = ApproachVelocityModel(desired_force_N=F_D, v_nominal=0.3)
    recs = _run(m, linear, 3)
    assert m.step_ == "regression"
    assert m.coef_ == pytest.approx(60.0) and m.intercept_ == pytest.approx(2.0)
    assert recs[2][0] == pytest.approx(0.1) and recs[2][1] == pytest.approx(F_D)  # the jump, trial 3
    assert m.predict_force(0.2) == pytest.approx(14.0)


def test_noisy_forces_still_converge():
    m = ApproachVelocityModel(desired_force_N=F_D, v_nominal=0.3)
    recs = _run(m, linear, 8, noise_N=0.2, seed=3)
    assert abs(linear(m.velocity_) - F_D) <= 0.1 * F_D
    assert all(abs(linear(v) - F_D) <= 0.1 * F_D for v, _ in recs[3:])


def test_clamped_to_nominal_and_min():
    # the plan's speed is too slow for F_d: never faster than v_nominal
    m = ApproachVelocityModel(desired_force_N=F_D, v_nominal=0.08)
    for v, _ in _run(m, linear, 6):
        assert 0.005 <= v <= 0.08
    assert m.velocity_ == 0.08
    # a very stiff contact: the beta step would go negative -> v_min
    m = ApproachVelocityModel(desired_force_N=F_D, beta=0.01, v_min=0.01, v_nominal=0.2)
    assert m.update(0.05, 40.0) == 0.01
    assert ApproachVelocityModel(initial_velocity=1.0, v_nominal=0.2).velocity_ == 0.2


def test_regression_fallbacks_use_beta():
    # non-positive slope (e.g. noisy readings): beta step from the latest record
    m = ApproachVelocityModel(desired_force_N=F_D, beta=0.005, v_nominal=0.3)
    m.update(0.05, 6.0)
    v = m.update(0.06, 5.0)
    assert m.coef_ < 0 and m.step_ == "beta" and v == pytest.approx(0.06 + 0.005 * 3.0)
    # identical velocities (e.g. clamped twice): no regression possible
    m = ApproachVelocityModel(desired_force_N=F_D, beta=0.005, v_nominal=0.3)
    m.update(0.05, 5.0)
    v = m.update(0.05, 5.2)
    assert m.step_ == "beta" and m.coef_ is None and v == pytest.approx(0.05 + 0.005 * 2.8)


def test_window_uses_recent_records():
    m = ApproachVelocityModel(desired_force_N=F_D, v_nominal=0.3, window=2)
    m.update(0.02, 100.0)  # an outlier, dropped from the 2-record window later
    m.update(0.05, linear(0.05))
    m.update(0.07, linear(0.07))
    assert m.coef_ == pytest.approx(60.0) and m.velocity_ == pytest.approx(0.1)


def test_invalid_parameters():
    for kw in ({"desired_force_N": 0.0}, {"beta": 0.0}, {"v_min": 0.0}, {"v_min": 0.3, "v_nominal": 0.2},
               {"window": 1}):
        with pytest.raises(ValueError):
            ApproachVelocityModel(**kw)
    with pytest.raises(ValueError):
        ApproachVelocityModel().update(float("nan"), 1.0)


def test_json_round_trip():
    m = ApproachVelocityModel(desired_force_N=6.0, beta=0.003, v_min=0.01, v_nominal=0.25,
                              initial_velocity=0.04, window=4)
    _run(m, mildly_nonlinear, 3)
    again = ApproachVelocityModel.from_dict(json.loads(json.dumps(m.to_dict())))
    assert again.to_dict() == m.to_dict()
    assert again.update(0.1, 7.0) == pytest.approx(m.update(0.1, 7.0))


def test_the_fixed_size_array_round_trips_through_a_regression():
    from drake_avic.core.estimators.approach_velocity import approach_layout

    model = ApproachVelocityModel(8.0, 0.005, 0.005, 0.2, 0.05)
    arrays = [model.to_array()]
    for v, F in ((0.05, 20.0), (0.03, 12.0), (0.02, 9.0)):
        model.update(v, F)
        arrays.append(model.to_array())
    assert model.step_ == "regression" and arrays[-1].shape == (approach_layout().size,)
    again = ApproachVelocityModel.from_array(arrays[-1], 8.0, 0.005, 0.005, 0.05)
    assert again.to_dict() == model.to_dict()
    assert ApproachVelocityModel.from_array(arrays[0], 8.0, 0.005, 0.005, 0.05).coef_ is None
