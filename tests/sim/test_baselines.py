"""The H1 baselines (MRAC, AIC, BAC): unit tests on synthetic states, closed loop on porridge."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_avic.core.laws.aic import AICLaw
from drake_avic.core.laws.bac import BACLaw
from drake_avic.core.laws.mrac import MRACLaw
from drake_avic.core.laws.hybrid import HybridForceImpedanceLaw, TaskSpaceState
from drake_avic.io.metrics import trial_metrics
from drake_avic.config import load_scenario
from drake_avic.closed_loop import build_closed_loop

ROOT = Path(__file__).resolve().parents[2]
DT = 1e-3


def state(t: float, pose_error=(0, 0, 0, 0, 0, 0), velocity_error=(0, 0, 0, 0, 0, 0),
          tool_velocity=(0, 0, 0, 0, 0, 0), desired_velocity=(0, 0, 0, 0, 0, 0), mass: float = 5.0,
          force_axes=(0, 0, 0)) -> TaskSpaceState:
    return TaskSpaceState(
        t=t, dt=DT, pose_error=np.asarray(pose_error, float), velocity_error=np.asarray(velocity_error, float),
        tool_velocity=np.asarray(tool_velocity, float), inertia=np.diag([mass] * 3 + [0.1] * 3),
        measured_force=np.zeros(3), measured_torque=np.zeros(3), force_target=np.zeros(3),
        force_axes=np.asarray(force_axes, float), desired_velocity=np.asarray(desired_velocity, float))


# --- MRAC -----------------------------------------------------------------------------------
@pytest.mark.parametrize("omega", [1.0, 1.5, 5.0])
def test_mrac_reference_model_step_response_has_its_natural_frequency(omega):
    law = MRACLaw(omega=omega, zeta=1.0)
    law.v_m = np.zeros(3)
    t = np.arange(1, int(6.0 / omega / DT) + 1) * DT
    xs = []
    for _ in t:
        law.step_reference_model(np.ones(3), DT)
        xs.append(law.x_m[0])
    xs = np.array(xs)
    exact = 1.0 - (1.0 + omega * t) * np.exp(-omega * t)      # critically damped step response
    assert np.max(np.abs(xs - exact)) < 5e-3
    # time to 1 − 2/e is the time constant 1/ω
    t_c = t[np.argmax(xs >= 1.0 - 2.0 / np.e)]
    assert t_c == pytest.approx(1.0 / omega, rel=0.02)


def test_mrac_lower_natural_frequency_lags_more_on_a_ramp():
    lags = []
    for omega in (1.0, 1.5):
        law = MRACLaw(omega=omega)
        v = np.array([0.05, 0, 0, 0, 0, 0])
        for k in range(5000):
            law.compute(state(k * DT, desired_velocity=v, tool_velocity=v))
        lags.append(law._target.x_d[0] - law.x_m[0])
    assert lags[0] > lags[1] > 0
    assert lags[1] == pytest.approx(2 * 0.05 / 1.5, rel=0.05)    # 2ζv/ω for a ramp


def test_mrac_gains_adapt_in_the_direction_of_a_persistent_error():
    law = MRACLaw(stiffness=[300] * 3 + [30] * 3)
    # the tool 1 cm short of a target at rest on x: e = x_m − x = +1 cm
    outs = [law.compute(state(k * DT, pose_error=[0.01, 0, 0, 0, 0, 0])) for k in range(1000)]
    assert law.kp[0] > 300.0 and law.kp[1] == pytest.approx(300.0)
    assert law.f[0] > 0 and law.f[1] == 0
    assert outs[-1].wrench[0] > outs[1].wrench[0] > 0
    assert outs[-1].stiffness[0] == pytest.approx(law.kp[0])
    law.reset()
    assert law.kp[0] == pytest.approx(300.0) and law.f[0] == 0.0


# --- AIC ------------------------------------------------------------------------------------
def test_aic_action_integrates_toward_cancelling_a_constant_error():
    law = AICLaw()
    u = []
    for k in range(2000):
        out = law.compute(state(k * DT, pose_error=[0.01, -0.02, 0, 0, 0, 0]))
        u.append(law.u.copy())
    u = np.array(u)
    assert u[-1, 0] > u[500, 0] > 0                       # pushes +x toward the target
    assert u[-1, 1] < u[500, 1] < 0                       # and −y
    assert u[-1, 2] == 0.0
    assert np.all(np.diff(u[1:, 0]) >= -1e-9)            # monotone while the error persists
    assert out.wrench[0] > 0 and out.wrench[1] < 0
    assert 0 < out.stiffness[0] <= 2000


def test_aic_belief_descends_the_free_energy_toward_the_target():
    law = AICLaw()
    y, dy, target = np.array([-0.01, 0, 0]), np.zeros(3), np.zeros(3)
    law.step(y, dy, target, 0.0)
    f0 = law.free_energy(y, dy, target)
    for _ in range(200):
        law.step(y, dy, target, DT)
    assert law.free_energy(y, dy, target) < f0
    assert y[0] < law.mu[0] < 0                           # belief between sensation and target


def test_aic_is_stable_on_a_point_mass():
    """Closed loop with a 5 kg inertia-compensated point mass: converges to a fixed target."""
    law = AICLaw()
    x, v = np.zeros(3), np.zeros(3)
    target = np.array([0.05, 0, 0])
    for k in range(20000):
        # the law's frame starts at the target's position: Δx = target − x
        out = law.compute(state(k * DT, pose_error=np.r_[target - x, 0, 0, 0],
                                velocity_error=np.r_[-v, 0, 0, 0], tool_velocity=np.r_[v, 0, 0, 0]))
        v = v + DT * out.wrench[:3] / 5.0
        x = x + DT * v
    assert np.linalg.norm(target - x) < 1e-3


# --- BAC ------------------------------------------------------------------------------------
def run_bac_trial(law: BACLaw, e, n: int = 100, de=(0, 0, 0, 0, 0, 0)):
    law.reset()
    e, de = np.asarray(e, float), np.asarray(de, float)
    for k in range(n):
        law.compute(state(k * DT, pose_error=-e, velocity_error=-de))


def test_bac_feed_forward_and_stiffness_grow_along_the_error():
    law = BACLaw(stiffness=[300] * 3 + [30] * 3)
    run_bac_trial(law, [0.01, 0, 0, 0, 0, 0])
    law.reset()                                            # applies the update
    eps = law.kappa * 0.01
    assert law.F.shape == (100, 6)
    assert np.allclose(law.F[:, 0], law.q_force[0] * eps)   # F moves along ε
    assert np.all(law.F[:, 1:] == 0)
    assert np.allclose(law.K[:, 0], law.q_stiffness[0] * eps * 0.01)
    s = state(0.05)
    assert law.stiffness(s)[0] > 300 and law.stiffness(s)[1] == 300
    assert law.feed_forward(s)[0] < 0                      # −F pushes back against e = x − x_d > 0

    small, large = BACLaw(), BACLaw()
    run_bac_trial(small, [0.01, 0, 0, 0, 0, 0])
    run_bac_trial(large, [0.02, 0, 0, 0, 0, 0])
    small.reset(), large.reset()
    assert large.K[0, 0] > small.K[0, 0] > 0               # grows with |ε e|


def test_bac_learned_state_round_trips_through_json():
    law = BACLaw()
    run_bac_trial(law, [0.01, -0.005, 0.002, 0.001, 0, 0], de=[0.01, 0, 0, 0, 0, 0])
    exported = json.loads(json.dumps(law.export_learned_state()))
    law.reset()                                            # in-process: the same update
    other = BACLaw()
    other.import_learned_state(exported)
    other.reset()                                          # nothing recorded: nothing more to learn
    for name in "FKD":
        assert np.allclose(getattr(other, name), getattr(law, name))
    assert other.trials_learned == law.trials_learned == 1
    s = state(0.042)
    assert np.allclose(other.stiffness(s), law.stiffness(s))
    assert np.allclose(other.feed_forward(s), law.feed_forward(s))


def test_bac_forgets_toward_base_with_zero_error():
    law = BACLaw(stiffness=[300] * 3 + [30] * 3)
    run_bac_trial(law, [0.01, 0, 0, 0, 0, 0])
    law.reset()
    F0, K0 = law.F.copy(), law.K.copy()
    for _ in range(3):
        run_bac_trial(law, [0, 0, 0, 0, 0, 0])
    law.reset()
    assert np.all(np.abs(law.F[:, 0]) < np.abs(F0[:, 0]))
    assert np.all(law.K[:, 0] < K0[:, 0]) and np.all(law.K[:, 0] > 0)
    assert np.allclose(law.F[:, 0], F0[:, 0] * (1 - law.q_force[0] * law.a_force) ** 3)


def test_bac_indexes_by_ticks_since_the_trial_start_and_skips_force_axes():
    law = BACLaw()
    law.reset()
    law.compute(state(0.0, pose_error=[-0.01, 0, 0, 0, 0, 0]))
    law.compute(state(0.0, pose_error=[-0.01, 0, 0, 0, 0, 0]))   # repeated tick: same index
    law.compute(state(DT, pose_error=[-0.01, -0.01, -0.01, 0, 0, 0], force_axes=[0, 0, 1]))
    law.reset()
    assert law.F.shape == (2, 6)
    assert law.F[1, 1] > 0 and law.F[1, 2] == 0           # no learning on a force-controlled axis


# --- closed loop on the station ------------------------------------------------------------
# porridge, shortened: one 6 s turn (to = start), the viscous field rising over it
SHORT = ["plan.segments[0].duration=6.0"]


@pytest.fixture(scope="module")
def porridge():
    scenario = load_scenario(ROOT / "diagrams" / "porridge.yaml", SHORT)
    return build_closed_loop(scenario, controller_kind="impedance")


def simulate_with(loop, law: HybridForceImpedanceLaw, trials: int = 1) -> list[dict]:
    """Swap the controller's law, run `trials` trials (learned state carried by reset()), return metrics."""
    loop.controls.controller.law = law
    results = []
    for _ in range(trials):
        loop.controls.controller.reset()
        simulator = Simulator(loop.diagram)
        context = simulator.get_mutable_context()
        loop.set_initial_state(context)
        simulator.Initialize()
        simulator.AdvanceTo(loop.controls.plan.duration_s)
        log = loop.logs(context)
        assert np.all(np.isfinite(log["tool_pose"])) and np.all(np.isfinite(log["joint_torques"]))
        results.append(trial_metrics(log, loop.controls.plan.duration_s))
    return results


def test_baselines_track_the_porridge_circle_without_diverging(porridge):
    laws = {
        "impedance@2000": HybridForceImpedanceLaw([2000] * 3 + [150] * 3),
        "impedance@300": HybridForceImpedanceLaw([300] * 3 + [30] * 3),
        "mrac(w=1.5)": MRACLaw(omega=1.5),
        "mrac(w=1.0)": MRACLaw(omega=1.0),
        "aic": AICLaw(),
    }
    rms = {}
    for name, law in laws.items():
        (m,) = simulate_with(porridge, law)
        rms[name] = m["tracking_error_rms_m"]
        print(f"porridge 6 s  {name:15s} RMS {1000 * m['tracking_error_rms_m']:6.1f} mm  "
              f"max {1000 * m['tracking_error_max_m']:6.1f} mm  mean K {m['stiffness_mean_N_m']:7.1f} N/m")
        assert np.isfinite(m["tracking_error_rms_m"])
        assert m["tracking_error_max_m"] < 0.2                  # no divergence
        assert m["stiffness_mean_N_m"] <= 2000 + 1e-6
    assert rms["mrac(w=1.0)"] > rms["mrac(w=1.5)"]              # the model lags more
    assert rms["impedance@300"] > rms["impedance@2000"]
    assert rms["aic"] > rms["impedance@2000"]                   # AIC lags behind the target


def test_bac_improves_over_trials_on_porridge(porridge):
    ms = simulate_with(porridge, BACLaw(), trials=3)
    for k, m in enumerate(ms, 1):
        print(f"porridge 6 s  bac trial {k}     RMS {1000 * m['tracking_error_rms_m']:6.1f} mm  "
              f"mean K {m['stiffness_mean_N_m']:7.1f} N/m")
        assert m["tracking_error_max_m"] < 0.2
    assert ms[2]["tracking_error_rms_m"] < ms[0]["tracking_error_rms_m"]
