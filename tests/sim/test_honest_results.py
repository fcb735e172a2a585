"""Honest results (issue 36, item 4): a result never claims success past a physical limit, and
reports the physics' force beside the sensor's (docs/formats.md, "Honest results"). On real
simulations: a fast circle over the iiwa's joint velocity limits, a nominal built-in diagram,
and the sensor lost for a whole trial."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_avic.arm import TOOL_FRAME
from drake_avic.closed_loop import JointLimitPeaks, build_closed_loop
from drake_avic.config import load_scenario, parse_scenario
from drake_avic.io import metrics
from drake_avic.io.resources import builtin_diagrams
from drake_avic.io.results import read_log
from drake_avic.runner import RunOptions, run_trials
from drake_avic.station import TRUE_WRENCH_PORT

# A 10 cm circle in free space in 1.0 s: inside every plausibility limit of the scenario (its tool
# speed 0.63 m/s, under 1 m/s), over the iiwa's joint velocity limits.
FAST_CIRCLE = """
name: fast_circle
seed: 0
time_step: 0.001
plan:
  start: [0.62, 0.0, 0.35]
  segments:
    - {to: [0.62, 0.0, 0.35], duration: 1.0, circle_center: [0.52, 0.0, 0.35], circle_turns: 1.0}
"""
SENSOR_LOST = "faults.stale=[{start_s: 0.0, duration_s: 100.0}]"     # every sample lost: it reads 0


def _trial(tmp_path, scenario, name):
    summary = run_trials(scenario, tmp_path / name, RunOptions(progress=False))
    return summary["trials"][0], read_log(tmp_path / name / "trial_1" / "log.npz")


def _limits(scenario):
    plant = build_closed_loop(scenario, log=False).station.plant
    return plant.GetVelocityUpperLimits(), np.array([plant.get_joint_actuator(i).effort_limit()
                                                      for i in plant.GetJointActuatorIndices()])


@pytest.fixture(scope="module")
def fast_circle(tmp_path_factory):
    scenario = parse_scenario(FAST_CIRCLE)
    return (*_trial(tmp_path_factory.mktemp("circle"), scenario, "out"), _limits(scenario))


@pytest.fixture(scope="module")
def wall_friction(tmp_path_factory):
    return _trial(tmp_path_factory.mktemp("wall"), load_scenario(builtin_diagrams()["wall_friction"]), "out")


def test_a_circle_over_the_joint_velocity_limits_is_not_succeeded_and_names_them(fast_circle):
    trial, log, (v_max, tau_max) = fast_circle
    assert trial["completed"] and not trial["succeeded"]
    [velocity] = [c for c in trial["failed_criteria"] if c.startswith("joint_velocity_limit: ")]
    assert velocity.startswith("joint_velocity_limit: joint 4 at 2.1"), velocity      # the worst first
    assert "joint 2 at 1.1" in velocity and "1.309 rad/s" in velocity and " at t = 0." in velocity
    peaks = {p["joint"]: p for p in trial["joint_limit_peaks"]["velocity"]}
    assert 2.0 < peaks[4]["ratio"] < 2.3 and 1.1 < peaks[2]["ratio"] < 1.3          # measured 2.14, 1.18
    assert trial["peak_joint_velocity_ratio"] == peaks[4]["ratio"]
    assert [peaks[j]["limit"] for j in range(1, 8)] == pytest.approx(v_max)
    # The monitor sees every step; the log every control tick (here every step): the same worst.
    logged = np.max(np.abs(log["joint_velocities"]) / v_max, axis=0)
    assert [peaks[j]["ratio"] for j in range(1, 8)] == pytest.approx(logged, rel=1e-6)
    assert log["t"][np.argmax(np.abs(log["joint_velocities"][:, 3]))] == pytest.approx(peaks[4]["t"])
    # The torque the plant is given stays under the effort limits (the controller's saturation
    # is not reached): no torque criterion.
    torque = np.max(np.abs(log["joint_torques"]) / tau_max)
    assert trial["peak_joint_torque_ratio"] == pytest.approx(torque, rel=1e-6) and torque < 1.0
    assert not any(c.startswith("joint_torque_limit") for c in trial["failed_criteria"])
    # Free space: no contact, and no tool weight read as one at t = 0 before the first step.
    assert trial["peak_contact_force_N"] < 1e-3 and log["contact_force"][0].tolist() == [0.0, 0.0, 0.0]


def test_a_nominal_builtin_diagram_stays_succeeded_inside_every_limit(wall_friction):
    trial, log = wall_friction
    assert trial["succeeded"] and trial["failed_criteria"] == []
    assert 0.0 < trial["peak_joint_velocity_ratio"] < 1.0 and 0.0 < trial["peak_joint_torque_ratio"] < 1.0
    assert all(p["ratio"] < 1.0 for kind in ("velocity", "torque") for p in trial["joint_limit_peaks"][kind])
    # A noise-free, unfiltered sensor reads the physics' wrench exactly: the two agree.
    assert trial["peak_contact_force_N"] == pytest.approx(trial["peak_force_N"], rel=1e-9)
    assert trial["contact_force_error_rms_N"] == pytest.approx(trial["force_error_rms_N"], rel=1e-9)
    assert trial["peak_contact_force_N"] > 30.0              # it presses the wall with 30 N


def test_with_the_sensor_lost_the_summary_reports_the_physics_force(tmp_path, wall_friction):
    scenario = load_scenario(builtin_diagrams()["wall_friction"], [SENSOR_LOST])
    trial, log = _trial(tmp_path, scenario, "lost")
    assert trial["peak_force_N"] == 0.0                       # the sensor's, as the contract has it
    assert trial["peak_contact_force_N"] > 60.0               # measured 107 N (blind, it presses on)
    assert trial["peak_contact_force_N"] == pytest.approx(np.max(np.linalg.norm(log["contact_force"], axis=1)))
    assert not trial["succeeded"] and any(c.startswith("force_error_rms_N: ") for c in trial["failed_criteria"])
    assert trial["contact_force_error_rms_N"] > trial["force_error_rms_N"] > 2.0     # 35.9 N, 25.3 N
    # the press into the table: about 35 N where the sensor said 0 (the nominal run's 10 N target)
    press = log["contact_force"][(log["t"] > 2.5) & (log["t"] < 4.5), 2]
    assert 25.0 < np.median(press) < 45.0 and np.all(log["measured_force"] == 0.0)


def test_a_sensor_reading_its_target_does_not_make_a_success_where_the_physics_misses_it(tmp_path):
    """A 5 N bias: the controller brings the biased reading to its target (the sensor's force
    error within 2 N, `succeeded: true` before), the tool presses 5 N off it."""
    scenario = load_scenario(builtin_diagrams()["wall_friction"], ["faults.force_bias_N=[0, 0, 5]"])
    trial, _ = _trial(tmp_path, scenario, "bias")
    assert trial["completed"] and trial["force_error_rms_N"] < 2.0          # measured 1.93 N
    assert 4.0 < trial["contact_force_error_rms_N"] < 6.0                    # measured 5.19 N
    [criterion] = trial["failed_criteria"]
    assert criterion.startswith("contact_force_error_rms_N: 5.") and "the sensor's 1.9" in criterion
    assert not trial["succeeded"]


def test_the_true_wrench_is_the_plants_contact_force_on_the_tool():
    """The station's `tool.wrench_true` against an independent reading of the physics: the sum of
    the plant's contact results on the tool (hydroelastic and point contacts), while pressing."""
    scenario = load_scenario(builtin_diagrams()["wall_friction"], [SENSOR_LOST])
    loop = build_closed_loop(scenario, log=False)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.begin_trial(context)
    simulator.Initialize()
    station, plant = loop.station.diagram, loop.station.plant
    tool = plant.GetBodyByName(TOOL_FRAME).index()
    inspector = loop.station.scene_graph.model_inspector()

    def body(geometry):
        return plant.GetBodyFromFrameId(inspector.GetFrameId(geometry)).index()

    def contact_force_on_tool() -> np.ndarray:
        results = plant.get_contact_results_output_port().Eval(plant.GetMyContextFromRoot(context))
        f = np.zeros(3)
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            F = info.F_Ac_W().translational()           # on the body of the surface's M geometry
            f += F * (body(info.contact_surface().id_M()) == tool) - F * (body(info.contact_surface().id_N()) == tool)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)   # contact_force: on body B
            f += info.contact_force() * (info.bodyB_index() == tool) - info.contact_force() * (info.bodyA_index() == tool)
        return f

    for t in (1.5, 3.0, 4.5):
        simulator.AdvanceTo(t)
        true = station.GetOutputPort(TRUE_WRENCH_PORT).Eval(station.GetMyContextFromRoot(context))[:3]
        assert np.linalg.norm(true) > 20.0
        assert true == pytest.approx(contact_force_on_tool(), abs=0.01), t      # measured within 1e-3 N


def test_the_joint_limit_criteria_name_each_joint_over_worst_first_and_hold_unwatched():
    peaks = JointLimitPeaks([2.0, 1.0], [100.0, 40.0])
    peaks.update(0.1, np.array([1.0, 1.5]), np.array([10.0, 40.0]))     # joint 2 over; joint 2 saturated
    peaks.update(0.2, np.array([3.2, 0.5]), np.array([-20.0, 0.0]))     # joint 1 worse, later
    fields = peaks.fields()
    assert fields["peak_joint_velocity_ratio"] == 1.6 and fields["peak_joint_torque_ratio"] == 1.0
    assert metrics.joint_limit_criteria(fields["joint_limit_peaks"]) == [
        "joint_velocity_limit: joint 1 at 1.60x its limit (2 rad/s) at t = 0.200 s, "
        "joint 2 at 1.50x its limit (1 rad/s) at t = 0.100 s",
        "joint_torque_limit: joint 2 at 1.00x its limit (40 N·m) at t = 0.100 s"]
    assert metrics.joint_limit_criteria(None) == []           # not watched (over LCM): holds
    inside = JointLimitPeaks([2.0], [100.0])
    inside.update(0.1, np.array([2.0]), np.array([99.0]))     # at the velocity limit is within it
    assert metrics.joint_limit_criteria(inside.fields()["joint_limit_peaks"]) == []


def test_every_entry_has_the_added_fields_null_where_not_measured():
    t = np.arange(3) * 1e-3
    log = {"t": t, "desired_pose": np.zeros((3, 6)), "tool_pose": np.zeros((3, 6)), "force_axes": np.zeros((3, 3)),
           "force_target": np.zeros((3, 3)), "measured_force": np.zeros((3, 3)), "tool_velocity": np.zeros((3, 6)),
           "stiffness": np.zeros((3, 6))}
    added = ("peak_contact_force_N", "contact_force_error_rms_N", "peak_joint_velocity_ratio",
             "peak_joint_torque_ratio", "joint_limit_peaks")
    assert all(metrics.trial_metrics(log, 1.0)[k] is None for k in added)      # an LCM log
    with_physics = metrics.trial_metrics({**log, "contact_force": np.array([[0, 0, 3.0], [4.0, 0, 0], [0, 0, 0]])}, 1.0)
    assert with_physics["peak_contact_force_N"] == 4.0 and with_physics["contact_force_error_rms_N"] is None
