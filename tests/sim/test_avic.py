"""AVIC: the law's bounds, and its adaptation in a closed-loop porridge simulation."""
import math

import numpy as np
import pytest

from conftest import simulate, window
from drake_avic.law_factory import make_control_law
from drake_avic.core.laws.avic import AVICLaw, logistic_lambda
from drake_avic.core.laws.hybrid import TaskSpaceState
from drake_avic.config import CONTROLLER_KINDS, Controller

K_FREE = np.array([300.0] * 3 + [30.0] * 3)
K_MAX = np.array([2000.0] * 3 + [150.0] * 3)


def test_logistic_lambda_is_eq_logistic_func():
    r, e0 = 4.0, 1.0
    for e in (0.0, 0.5, 1.0, 2.0, 10.0, 1e9, math.inf):
        expected = 1.0 - 1.0 / (1.0 + math.exp(-r * (e - e0))) if e < 1e3 else 0.0
        assert logistic_lambda(e, r, e0) == pytest.approx(expected, abs=1e-12)
    assert logistic_lambda(e0, r, e0) == pytest.approx(0.5)


def _state(rng, t):
    v = rng.normal(size=6) * rng.choice([0.0, 0.1, 1.0])
    return TaskSpaceState(t=t, dt=1e-3, pose_error=rng.normal(size=6) * 0.01, velocity_error=rng.normal(size=6) * 0.01,
                          tool_velocity=v, inertia=np.diag(rng.uniform(0.5, 50, 6)),
                          measured_force=rng.normal(size=3) * rng.choice([0.0, 1.0, 30.0]),
                          measured_torque=rng.normal(size=3), force_target=np.zeros(3),
                          force_axes=np.zeros(3), desired_velocity=v,
                          inputs={"mode": np.array([float(rng.integers(0, 3))]),
                                  "force_max_stiffness": np.array([float(rng.random() < 0.1)])})


def test_stiffness_and_lambda_stay_within_their_bounds():
    rng = np.random.default_rng(3)
    law = AVICLaw(K_FREE, K_MAX)
    memory, learned = law.initial_memory(), law.initial_learned()
    previous = law.MEMORY.view(memory, "lambda")[0]
    for k in range(3000):
        s = _state(rng, k * 1e-3)
        out, memory, learned = law.compute(s, memory, learned)
        lam = out.extras["lambda"][0]
        assert 0.0 <= lam <= 1.0
        if s.inputs["force_max_stiffness"][0] < 0.5:      # eq:kp_update uses the previous tick's λ
            assert out.stiffness == pytest.approx(K_FREE + (1.0 - previous) * (K_MAX - K_FREE), rel=1e-12)
        previous = lam
        assert np.all(out.stiffness >= K_FREE - 1e-9) and np.all(out.stiffness <= K_MAX + 1e-9)
        assert np.isfinite(out.wrench).all()
    assert sorted(law.models(learned)) == [0, 1, 2]


def test_forced_high_stiffness_holds_kmax():
    rng = np.random.default_rng(0)
    law = AVICLaw(K_FREE, K_MAX)
    memory, learned = law.initial_memory(), law.initial_learned()
    for k in range(200):
        s = _state(rng, k * 1e-3)
        s.inputs["force_max_stiffness"] = np.array([1.0])
        out, memory, learned = law.compute(s, memory, learned)
        assert np.array_equal(out.stiffness, K_MAX)


def test_a_mode_beyond_max_modes_is_a_clear_error():
    law = AVICLaw(K_FREE, K_MAX, max_modes=2)
    s = _state(np.random.default_rng(0), 0.0)
    s.inputs["mode"] = np.array([2.0])
    with pytest.raises(ValueError, match="mode 2 is beyond max_modes = 2"):
        law.compute(s, law.initial_memory(), law.initial_learned())


PORRIDGE_JUMP = """
name: porridge_jump
force_field: {kind: viscous, damping_start_N_s_m: 40.0, damping_end_N_s_m: 40.0,
              damping_jump_at_s: 4.0, damping_jump_N_s_m: 80.0}
plan:
  start: [0.62, 0.0, 0.35]
  segments:
    - {to: [0.62, 0.0, 0.35], duration: 7.0, circle_center: [0.52, 0.0, 0.35], circle_turns: 1.0}
controller: {kind: avic}
"""


def test_closed_loop_stiffness_falls_when_the_model_predicts_and_rises_at_a_viscosity_jump():
    log = simulate(PORRIDGE_JUMP)
    k = log["stiffness"][:, 0]
    assert k[0] == pytest.approx(2000.0)                              # no model yet: stiff
    learned = window(log, 2.0, 3.9)
    assert k[learned].mean() < 0.25 * 2000.0                          # the model predicts: compliant
    jump = window(log, 4.0, 4.1)
    assert k[jump].max() > 0.8 * 2000.0                               # the surprise: stiff again
    after = window(log, 5.0, 6.0)
    assert k[after].mean() < 0.25 * 2000.0                            # relearned
    err = np.linalg.norm(log["desired_pose"][:, :3] - log["tool_pose"][:, :3], axis=1)
    assert err.max() < 0.01
    assert np.all((log["lambda"] >= 0) & (log["lambda"] <= 1))


def test_learned_models_carry_over_through_json():
    import json
    rng = np.random.default_rng(1)
    law = AVICLaw(K_FREE, K_MAX)
    memory, learned = law.initial_memory(), law.initial_learned()
    for k in range(500):
        _, memory, learned = law.compute(_state(rng, k * 1e-3), memory, learned)
    back = law.import_learned_state(json.loads(json.dumps(law.export_learned_state(learned))))
    assert np.array_equal(back, learned)                 # the named dump is the state, exactly
    # today's format, {"models": {mode: IncrementalForwardModel.to_dict()}}, loads too
    old = {"models": {str(m): model.to_dict() for m, model in law.models(learned).items()}}
    other = law.import_learned_state(json.loads(json.dumps(old)))
    S = np.array([0.1, 0.0, 3.0, 0.2])
    assert sorted(law.models(other)) == sorted(law.models(learned)) == [0, 1, 2]
    for mode, model in law.models(learned).items():
        assert np.allclose(model.predict(S), law.models(other)[mode].predict(S))


def test_the_controller_stack_hosts_avic_in_an_avic_controller_with_its_ports():
    from drake_avic.io.resources import builtin_diagrams
    from drake_avic.config import load_scenario
    from drake_avic.closed_loop import build_closed_loop
    from drake_avic.systems import AVICController

    c = build_closed_loop(load_scenario(builtin_diagrams()["porridge"])).controls.controller
    assert isinstance(c, AVICController)
    for name in ("joint_torques", "stiffness", "lambda", "predicted_wrench", "prediction_error"):
        assert c.HasOutputPort(name)
    for name in ("mode", "force_max_stiffness"):
        assert c.HasInputPort(name)
    assert c.GetOutputPort("predicted_wrench").size() == 6


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_every_law_adds_the_force_damping_on_force_axes_only(kind):
    rng = np.random.default_rng(1)
    s = _state(rng, 0.0)
    s.force_axes, s.force_target = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -10.0])
    s.velocity_error = np.array([0.01, 0.02, -0.03, 0.0, 0.0, 0.0])
    s.tool_velocity = s.desired_velocity - s.velocity_error          # MRAC damps its own error

    def wrench(damping):
        law = make_control_law(Controller(force_damping_N_s_m=damping), kind)
        return law.compute(s, law.initial_memory(), law.initial_learned())[0].wrench

    extra = wrench(500.0) - wrench(0.0)
    assert extra == pytest.approx([0.0, 0.0, 500.0 * -0.03, 0.0, 0.0, 0.0], abs=1e-9)
