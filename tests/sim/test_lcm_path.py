"""The real arm's path, offline (issue 14): the controller stack over Drake's LCM iiwa interface
against the simulated arm behind the same messages (SimIiwaDriver torque-only, status every
1 ms), one process, one DrakeLcm("memq://"), compared with the direct simulation."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import window

pytest.importorskip("pydrake")

# sliding_surfaces shortened: touch down in 1.5 s, then slide; simulated for 3 s.
OVERRIDES = ("plan.segments[0].duration=1.5",)
DURATION_S = 3.0
SLIDING = (2.0, DURATION_S)          # in contact, pressing 10 N and sliding
RMS_BOUND, FORCE_BOUND = 1.5, 0.10   # the targets: RMS within 1.5x, force within 10 %


def _scenario(*extra):
    from drake_avic.io.resources import resolve_scenario_path
    from drake_avic.config import parse_scenario

    path = resolve_scenario_path("sliding_surfaces")
    return parse_scenario(path.read_text(), str(path), list(OVERRIDES) + list(extra))


def _direct(duration_s: float) -> dict:
    from pydrake.systems.analysis import Simulator

    from drake_avic.closed_loop import build_closed_loop

    loop = build_closed_loop(_scenario())
    simulator = Simulator(loop.diagram)
    loop.begin_trial(simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(duration_s)
    return loop.logs(simulator.get_context())


def _over_lcm(duration_s: float, *extra, **options):
    from pydrake.lcm import DrakeLcm

    from drake_avic.hardware import build_lcm_closed_loop, simulate_lcm

    scenario = _scenario(*extra)
    loop = build_lcm_closed_loop(scenario, DrakeLcm("memq://"), sim_robot=True, **options)
    simulator, stop = simulate_lcm(loop, duration_s)
    return loop.logs(simulator.get_context()), stop, loop.stopped(simulator.get_context())


def _rms(log: dict, start: float, end: float) -> float:
    from drake_avic.io.metrics import motion_axis_tracking_error

    return float(np.sqrt(np.mean(motion_axis_tracking_error(log)[window(log, start, end)] ** 2)))


def _pressing_force(log: dict, key: str = "measured_force") -> float:
    return float(np.mean(log[key][window(log, *SLIDING), 2]))      # the table's push on the tool, up


def lcm_targets(direct: dict, lcm: dict, end_s: float = DURATION_S) -> dict[str, float]:
    """The issue's numbers: tracking RMS over LCM / direct, and the pressing force's relative
    difference (the true force on the simulated arm; the estimate from the external torques)."""
    f_direct = _pressing_force(direct)
    out = {"rms_ratio": _rms(lcm, 0.0, end_s) / _rms(direct, 0.0, end_s)}
    if end_s >= SLIDING[1]:
        out["force_error"] = abs(_pressing_force(lcm, "true_force") - f_direct) / f_direct
        out["estimate_error"] = abs(_pressing_force(lcm) - f_direct) / f_direct
    return out


def _met(targets: dict[str, float]) -> bool:
    return targets["rms_ratio"] <= RMS_BOUND and all(
        targets[k] <= FORCE_BOUND for k in ("force_error", "estimate_error") if k in targets)


@pytest.fixture(scope="module")
def direct():
    return _direct(DURATION_S)


def test_lcm_path_tracks_and_presses_as_the_direct_simulation(direct):
    lcm, stop, _ = _over_lcm(DURATION_S)
    assert stop is None
    targets = lcm_targets(direct, lcm)
    print("LCM path vs direct:", targets, "rms direct", _rms(direct, 0, DURATION_S), "rms lcm",
          _rms(lcm, 0, DURATION_S), "force direct", _pressing_force(direct))
    assert _pressing_force(direct) == pytest.approx(10.0, rel=0.1)   # the plan's 10 N, so the window is in contact
    assert _met(targets), targets
    # The command published is the controller's: no rate limit or guard acted on this run.
    assert np.abs(lcm["torque_commanded"][1:] - lcm["joint_torques"][1:]).max() < 1e-9
    assert not lcm["stop_reason"].any()


def test_doubled_gravity_compensation_is_caught(direct):
    """A deliberately wrong flag (the controller adds g(q) on top of the driver's) fails the targets."""
    end_s = 1.0
    doubled, _, _ = _over_lcm(end_s, compensate_gravity=True)
    targets = lcm_targets(direct, doubled, end_s)
    print("doubled gravity:", targets, "rms", _rms(doubled, 0, end_s), "direct", _rms(direct, 0, end_s))
    assert not _met(targets)
    assert targets["rms_ratio"] > 10 * RMS_BOUND


def test_watchdog_holds_within_20_ms_when_the_status_stream_stops():
    from drake_avic.core.safety import STOP_REASONS, WATCHDOG

    cut_s = 1.0
    log, stop, (reason, stopped) = _over_lcm(2.0, status_cut_s=cut_s)
    t = log["t"]
    print("watchdog: stopped", stopped - cut_s, "s after the last fresh status;", stop)
    assert reason == WATCHDOG and stop.startswith(STOP_REASONS[WATCHDOG])
    assert log["stop_reason"][-1, 0] == WATCHDOG
    # The last fresh status (sent at cut_s - 1 ms) arrives at cut_s; the hold starts 20 ms later.
    assert stopped - cut_s == pytest.approx(0.020, abs=1e-9)
    # The run ended hold_s (0.2 s) after the stop, not at 2 s.
    assert t[-1] == pytest.approx(stopped + 0.2, abs=2e-3)
    # From the stop on the command leaves the controller's for the damped hold (−D v of the
    # last status), at most 1 N·m per tick.
    after = t >= stopped
    steps = np.abs(np.diff(log["torque_commanded"][after], axis=0))
    assert steps.max() <= 1.0 + 1e-9
    v_last = log["joint_velocities"][after][-1]
    np.testing.assert_allclose(log["torque_commanded"][-1], -5.0 * v_last, atol=1e-6)


def test_the_wrench_can_come_from_a_force_torque_sensor_on_its_own_channel():
    """sensor.lcm_channel: the simulated sensor's wrench, published in the sensor frame, rotated back."""
    log, stop, _ = _over_lcm(2.2, "sensor.lcm_channel=FT_SENSOR")
    assert stop is None
    pressing = window(log, 2.0, 2.2)
    true, estimate = log["true_force"][pressing].mean(0), log["measured_force"][pressing].mean(0)
    assert true[2] == pytest.approx(10.0, rel=0.1)
    np.testing.assert_allclose(estimate, true, atol=0.01 * np.linalg.norm(true))


def test_dry_run_publishes_zero_torques_while_the_stack_runs():
    log, stop, _ = _over_lcm(0.3, dry_run=True)
    assert stop is None
    np.testing.assert_array_equal(log["torque_commanded"], 0.0)
    assert np.abs(log["joint_torques"]).max() > 1.0                  # the controller computed torques
    # The driver's gravity compensation alone holds the arm where it started.
    assert np.abs(log["true_joint_positions"] - log["true_joint_positions"][0]).max() < 1e-3


def test_cli_runs_a_scenario_over_lcm_against_the_simulated_arm(tmp_path):
    import json

    from drake_avic.cli import main

    plan = "plan.segments=[{to: [0.55, -0.38, 0.22], duration: 1.0}, {to: [0.55, -0.38, 0.30], duration: 0.5}]"
    code = main(["run", "sliding_surfaces", "--robot", "lcm", "--lcm-url", "memq://", "--sim-robot",
                 "--out", str(tmp_path), "--set", plan])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert code == 0
    assert summary["robot"] == "lcm" and summary["sim_robot"] and summary["lcm_url"] == "memq://"
    (trial,) = summary["trials"]
    assert trial["completed"] and 0 < trial["tracking_error_rms_m"] < 0.005
    assert (tmp_path / "trial_1" / "log.npz").exists()


def test_lcm_options_without_robot_lcm_are_bad_input(tmp_path, capsys):
    from drake_avic.cli import main

    assert main(["run", "sliding_surfaces", "--sim-robot", "--out", str(tmp_path / "out")]) == 2
    assert "--robot lcm" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_no_status_from_the_arm_stops_the_start_with_a_reason():
    from pydrake.lcm import DrakeLcm

    from drake_avic.hardware import StartError, build_lcm_closed_loop, simulate_lcm

    loop = build_lcm_closed_loop(_scenario(), DrakeLcm("memq://"), log=False)   # nobody publishes status
    with pytest.raises(StartError, match="no status from the arm: .*IIWA_STATUS"):
        simulate_lcm(loop, 0.1)
