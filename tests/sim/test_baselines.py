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
from drake_avic.core.laws.hybrid import TaskSpaceState
from drake_avic.io.metrics import trial_metrics
from drake_avic.config import load_scenario
from drake_avic.learned import Learned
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


class Run:
    """A law and its memory and learned state, advanced one tick per call; `new_trial()` resets
    the memory and keeps what was learned (what the runner does with a new Context)."""

    def __init__(self, law):
        self.law, self.memory, self.learned = law, law.initial_memory(), law.initial_learned()

    def __call__(self, s: TaskSpaceState):
        out, self.memory, self.learned = self.law.compute(s, self.memory, self.learned)
        return out

    def new_trial(self) -> None:
        self.memory = self.law.initial_memory()

    def mem(self, name: str) -> np.ndarray:
        return self.law.MEMORY.view(self.memory, name)

    def lrn(self, name: str) -> np.ndarray:
        return self.law.LEARNED.view(self.learned, name)


# --- MRAC -----------------------------------------------------------------------------------
@pytest.mark.parametrize("omega", [1.0, 1.5, 5.0])
def test_mrac_reference_model_step_response_has_its_natural_frequency(omega):
    law = MRACLaw(omega=omega, zeta=1.0)
    memory = law.initial_memory()                          # v_m = 0, x_m = 0
    t = np.arange(1, int(6.0 / omega / DT) + 1) * DT
    xs = []
    for _ in t:
        law.step_reference_model(memory, np.ones(3), DT)
        xs.append(law.MEMORY.view(memory, "x_m")[0])
    xs = np.array(xs)
    exact = 1.0 - (1.0 + omega * t) * np.exp(-omega * t)      # critically damped step response
    assert np.max(np.abs(xs - exact)) < 5e-3
    # time to 1 − 2/e is the time constant 1/ω
    t_c = t[np.argmax(xs >= 1.0 - 2.0 / np.e)]
    assert t_c == pytest.approx(1.0 / omega, rel=0.02)


def test_mrac_lower_natural_frequency_lags_more_on_a_ramp():
    lags = []
    for omega in (1.0, 1.5):
        run = Run(MRACLaw(omega=omega))
        v = np.array([0.05, 0, 0, 0, 0, 0])
        for k in range(5000):
            run(state(k * DT, desired_velocity=v, tool_velocity=v))
        lags.append(run.mem("x_d")[0] - run.mem("x_m")[0])
    assert lags[0] > lags[1] > 0
    assert lags[1] == pytest.approx(2 * 0.05 / 1.5, rel=0.05)    # 2ζv/ω for a ramp


def test_mrac_gains_adapt_in_the_direction_of_a_persistent_error():
    run = Run(MRACLaw(stiffness=[300] * 3 + [30] * 3))
    # the tool 1 cm short of a target at rest on x: e = x_m − x = +1 cm
    outs = [run(state(k * DT, pose_error=[0.01, 0, 0, 0, 0, 0])) for k in range(1000)]
    assert run.mem("kp")[0] > 300.0 and run.mem("kp")[1] == pytest.approx(300.0)
    assert run.mem("f")[0] > 0 and run.mem("f")[1] == 0
    assert outs[-1].wrench[0] > outs[1].wrench[0] > 0
    assert outs[-1].stiffness[0] == pytest.approx(run.mem("kp")[0])
    run.new_trial()
    assert run.mem("kp")[0] == pytest.approx(300.0) and run.mem("f")[0] == 0.0


# --- AIC ------------------------------------------------------------------------------------
def test_aic_action_integrates_toward_cancelling_a_constant_error():
    run = Run(AICLaw())
    u = []
    for k in range(2000):
        out = run(state(k * DT, pose_error=[0.01, -0.02, 0, 0, 0, 0]))
        u.append(run.mem("u").copy())
    u = np.array(u)
    assert u[-1, 0] > u[500, 0] > 0                       # pushes +x toward the target
    assert u[-1, 1] < u[500, 1] < 0                       # and −y
    assert u[-1, 2] == 0.0
    assert np.all(np.diff(u[1:, 0]) >= -1e-9)            # monotone while the error persists
    assert out.wrench[0] > 0 and out.wrench[1] < 0
    assert 0 < out.stiffness[0] <= 2000


def test_aic_belief_descends_the_free_energy_toward_the_target():
    law = AICLaw()
    memory = law.initial_memory()
    y, dy, target = np.array([-0.01, 0, 0]), np.zeros(3), np.zeros(3)
    law.step(memory, y, dy, target, 0.0)
    f0 = law.free_energy(memory, y, dy, target)
    for _ in range(200):
        law.step(memory, y, dy, target, DT)
    assert law.free_energy(memory, y, dy, target) < f0
    assert y[0] < law.MEMORY.view(memory, "mu")[0] < 0                           # belief between sensation and target


def test_aic_is_stable_on_a_point_mass():
    """Closed loop with a 5 kg inertia-compensated point mass: converges to a fixed target."""
    run = Run(AICLaw())
    x, v = np.zeros(3), np.zeros(3)
    target = np.array([0.05, 0, 0])
    for k in range(20000):
        # the law's frame starts at the target's position: Δx = target − x
        out = run(state(k * DT, pose_error=np.r_[target - x, 0, 0, 0],
                                velocity_error=np.r_[-v, 0, 0, 0], tool_velocity=np.r_[v, 0, 0, 0]))
        v = v + DT * out.wrench[:3] / 5.0
        x = x + DT * v
    assert np.linalg.norm(target - x) < 1e-3


# --- BAC ------------------------------------------------------------------------------------
def run_bac_trial(run: Run, e, n: int = 100, de=(0, 0, 0, 0, 0, 0)) -> None:
    """One trial of n ticks from a new memory; the learned F, K, D carry over."""
    run.new_trial()
    e, de = np.asarray(e, float), np.asarray(de, float)
    for k in range(n):
        run(state(k * DT, pose_error=-e, velocity_error=-de))


def test_bac_feed_forward_and_stiffness_grow_along_the_error():
    run = Run(BACLaw(stiffness=[300] * 3 + [30] * 3, max_ticks=300))
    run_bac_trial(run, [0.01, 0, 0, 0, 0, 0])
    eps = run.law.kappa * 0.01
    F, K = run.lrn("F"), run.lrn("K")
    assert run.lrn("ticks_learned")[0] == 100 and np.all(F[100:] == 0)
    assert np.allclose(F[:100, 0], run.law.q_force[0] * eps)   # F moves along ε
    assert np.all(F[:, 1:] == 0)
    assert np.allclose(K[:100, 0], run.law.q_stiffness[0] * eps * 0.01)
    run.new_trial()                                         # the next trial uses them
    out = run(state(0.0))
    assert out.stiffness[0] > 300 and out.stiffness[1] == 300
    assert out.wrench[0] < 0                               # −F pushes back against e = x − x_d > 0

    small, large = Run(BACLaw(max_ticks=300)), Run(BACLaw(max_ticks=300))
    run_bac_trial(small, [0.01, 0, 0, 0, 0, 0])
    run_bac_trial(large, [0.02, 0, 0, 0, 0, 0])
    assert large.lrn("K")[0, 0] > small.lrn("K")[0, 0] > 0   # grows with |ε e|


def test_bac_learned_state_round_trips_through_json():
    run = Run(BACLaw(max_ticks=300))
    run_bac_trial(run, [0.01, -0.005, 0.002, 0.001, 0, 0], de=[0.01, 0, 0, 0, 0, 0])
    exported = json.loads(json.dumps(run.law.export_learned_state(run.learned)))
    assert len(exported["F"]) == 100 and exported["trials_learned"] == 1
    back = run.law.import_learned_state(exported)
    np.testing.assert_array_equal(back, run.learned)
    with pytest.raises(ValueError, match="exceed max_ticks = 50"):
        BACLaw(max_ticks=50).import_learned_state(exported)


def test_bac_forgets_toward_base_with_zero_error():
    run = Run(BACLaw(stiffness=[300] * 3 + [30] * 3, max_ticks=300))
    run_bac_trial(run, [0.01, 0, 0, 0, 0, 0])
    F0, K0 = run.lrn("F")[:100].copy(), run.lrn("K")[:100].copy()
    for _ in range(3):
        run_bac_trial(run, [0, 0, 0, 0, 0, 0])
    F, K = run.lrn("F")[:100], run.lrn("K")[:100]
    assert np.all(np.abs(F[:, 0]) < np.abs(F0[:, 0]))
    assert np.all(K[:, 0] < K0[:, 0]) and np.all(K[:, 0] > 0)
    assert np.allclose(F[:, 0], F0[:, 0] * (1 - run.law.q_force[0] * run.law.a_force) ** 3)
    assert run.lrn("trials_learned")[0] == 4


def test_bac_indexes_by_ticks_since_the_trial_start_and_skips_force_axes():
    run = Run(BACLaw(max_ticks=2))
    run.new_trial()
    run(state(0.5, pose_error=[-0.01, 0, 0, 0, 0, 0]))
    run(state(0.5 + DT, pose_error=[-0.01, -0.01, -0.01, 0, 0, 0], force_axes=[0, 0, 1]))
    F = run.lrn("F")
    assert run.lrn("ticks_learned")[0] == 2
    assert F[1, 1] > 0 and F[1, 2] == 0                   # no learning on a force-controlled axis
    with pytest.raises(ValueError, match="beyond max_ticks = 2"):
        run(state(0.5 + 2 * DT))


# --- closed loop on the station ------------------------------------------------------------
# porridge, shortened: one 6 s turn (to = start), the viscous field rising over it
SHORT = ["plan.segments[0].duration=6.0"]


def simulate_with(kind: str, overrides=(), trials: int = 1) -> list[dict]:
    """Build porridge (6 s) with `kind`, run `trials` trials (each a new Context starting from the
    learned state of the last one), return their metrics."""
    loop = build_closed_loop(load_scenario(ROOT / "diagrams" / "porridge.yaml", [*SHORT, *overrides]),
                             controller_kind=kind)
    results, learned = [], Learned()
    for _ in range(trials):
        simulator = Simulator(loop.diagram)
        context = simulator.get_mutable_context()
        loop.begin_trial(context, 1, learned)
        simulator.Initialize()
        simulator.AdvanceTo(loop.controls.plan.duration_s)
        log = loop.logs(context)
        _, learned = loop.end_trial(context)
        assert np.all(np.isfinite(log["tool_pose"])) and np.all(np.isfinite(log["joint_torques"]))
        results.append(trial_metrics(log, loop.controls.plan.duration_s))
    return results


def test_baselines_track_the_porridge_circle_without_diverging():
    laws = {
        "impedance@2000": ("impedance", ["controller.impedance_gains=max"]),
        "impedance@300": ("impedance", ["controller.impedance_gains=free"]),
        "mrac(w=1.5)": ("mrac", ["controller.mrac_omega=1.5"]),
        "mrac(w=1.0)": ("mrac", ["controller.mrac_omega=1.0"]),
        "aic": ("aic", []),
    }
    rms = {}
    for name, (kind, overrides) in laws.items():
        (m,) = simulate_with(kind, overrides)
        rms[name] = m["tracking_error_rms_m"]
        print(f"porridge 6 s  {name:15s} RMS {1000 * m['tracking_error_rms_m']:6.1f} mm  "
              f"max {1000 * m['tracking_error_max_m']:6.1f} mm  mean K {m['stiffness_mean_N_m']:7.1f} N/m")
        assert np.isfinite(m["tracking_error_rms_m"])
        assert m["tracking_error_max_m"] < 0.2                  # no divergence
        assert m["stiffness_mean_N_m"] <= 2000 + 1e-6
    assert rms["mrac(w=1.0)"] > rms["mrac(w=1.5)"]              # the model lags more
    assert rms["impedance@300"] > rms["impedance@2000"]
    assert rms["aic"] > rms["impedance@2000"]                   # AIC lags behind the target


def test_bac_improves_over_trials_on_porridge():
    ms = simulate_with("bac", trials=3)
    for k, m in enumerate(ms, 1):
        print(f"porridge 6 s  bac trial {k}     RMS {1000 * m['tracking_error_rms_m']:6.1f} mm  "
              f"mean K {m['stiffness_mean_N_m']:7.1f} N/m")
        assert m["tracking_error_max_m"] < 0.2
    assert ms[2]["tracking_error_rms_m"] < ms[0]["tracking_error_rms_m"]
