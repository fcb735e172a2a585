"""The real arm's systems with their own Context: ToolWrenchEstimator and TorqueSafety."""
import numpy as np
import pytest

pytest.importorskip("pydrake")

from pydrake.systems.analysis import Simulator  # noqa: E402

from drake_avic.core.safety import EXTERNAL_TORQUE, WATCHDOG, SafetyLimits  # noqa: E402
from drake_avic.arm import Tool, make_controller_plant  # noqa: E402
from drake_avic.systems.tool_wrench_estimator import ToolWrenchEstimator  # noqa: E402
from drake_avic.systems.torque_safety import TorqueSafety  # noqa: E402

Q = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def plant():
    return make_controller_plant(Tool())


def _advance(system, inputs: dict, t: float):
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    for name, value in inputs.items():
        system.GetInputPort(name).FixValue(context, value)
    simulator.AdvanceTo(t)
    return simulator, context


def test_external_torques_give_back_the_wrench_that_made_them_after_the_tare(plant):
    from pydrake.multibody.tree import JacobianWrtVariable

    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, Q)
    S, W = plant.GetFrameByName("ft_sensor"), plant.world_frame()
    J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, S, np.zeros(3), W, W)
    wrench = np.array([1.0, -2.0, 10.0, 0.1, 0.2, -0.3])             # [force; torque], world
    bias = np.array([0.5, 0.0, -1.0, 0.0, 0.05, 0.0])                 # a payload model error
    tau = J.T @ np.concatenate([wrench[3:], wrench[:3]])
    tau_bias = J.T @ np.concatenate([bias[3:], bias[:3]])
    estimator = ToolWrenchEstimator(plant, "external_torque", tare_s=0.05)
    state = np.concatenate([Q, np.zeros(7)])
    simulator, context = _advance(estimator, {"robot_state": state, "torque_external": tau_bias}, 0.04)
    np.testing.assert_array_equal(estimator.GetOutputPort("wrench").Eval(context), np.zeros(6))  # taring
    simulator.AdvanceTo(0.06)
    estimator.GetInputPort("torque_external").FixValue(context, tau + tau_bias)
    simulator.AdvanceTo(0.07)
    np.testing.assert_allclose(estimator.GetOutputPort("wrench").Eval(context), wrench, atol=1e-9)


def test_a_force_torque_sensor_is_rotated_into_the_world(plant):
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, Q)
    R_WS = plant.GetFrameByName("ft_sensor").CalcPoseInWorld(ctx).rotation().matrix()
    in_sensor = np.array([0.0, 0.0, -10.0, 0.0, 0.5, 0.0])
    estimator = ToolWrenchEstimator(plant, "ft_sensor", tare_s=0.0)
    _, context = _advance(estimator, {"robot_state": np.concatenate([Q, np.zeros(7)]),
                                      "sensor_wrench": in_sensor}, 0.01)
    np.testing.assert_allclose(estimator.GetOutputPort("wrench").Eval(context),
                               np.concatenate([R_WS @ in_sensor[:3], R_WS @ in_sensor[3:]]), atol=1e-12)


def _safety(plant, limits=SafetyLimits(), dry_run=False):
    box = (np.array([-2.0, -2.0, -2.0]), np.array([2.0, 2.0, 2.0]))
    return TorqueSafety(plant, limits, box, dry_run=dry_run)


def _safety_inputs(tau=np.full(7, 5.0), v=np.zeros(7), tau_ext=np.zeros(7), status_t=0.0):
    return {"torque_desired": tau, "robot_state": np.concatenate([Q, v]), "torque_external": tau_ext,
            "status_time": [status_t]}


def test_commands_ramp_at_the_rate_limit_and_stop_on_a_guard(plant):
    safety = _safety(plant)
    simulator, context = _advance(safety, _safety_inputs(), 0.0025)
    # Ticks at 0, 1, 2 ms stored 1, 2, 3 N·m; the output of this tick (t = 2.5 ms) goes on to 4.
    np.testing.assert_allclose(safety.GetOutputPort("torque").Eval(context), np.full(7, 4.0))
    assert safety.stopped(context)[0] == 0
    tau_ext = np.zeros(7)
    tau_ext[0] = 50.0
    safety.GetInputPort("torque_external").FixValue(context, tau_ext)
    safety.GetInputPort("status_time").FixValue(context, [0.003])
    v = np.full(7, 0.2)
    safety.GetInputPort("robot_state").FixValue(context, np.concatenate([Q, v]))
    simulator.AdvanceTo(0.0105)
    reason, t = safety.stopped(context)
    assert reason == EXTERNAL_TORQUE and t == pytest.approx(0.003)
    np.testing.assert_allclose(safety.GetOutputPort("torque").Eval(context), -5.0 * v)   # the damped hold


def test_watchdog_trips_when_the_status_timestamp_stops_changing(plant):
    safety = _safety(plant)
    simulator, context = _advance(safety, _safety_inputs(status_t=0.0), 0.0195)
    assert safety.stopped(context)[0] == 0
    simulator.AdvanceTo(0.0205)
    assert safety.stopped(context) == (WATCHDOG, pytest.approx(0.020))


def test_dry_run_publishes_zero_torque(plant):
    safety = _safety(plant, dry_run=True)
    _, context = _advance(safety, _safety_inputs(), 0.005)
    np.testing.assert_array_equal(safety.GetOutputPort("torque").Eval(context), np.zeros(7))


def test_outputs_are_pure(plant):
    safety = _safety(plant)
    _, context = _advance(safety, _safety_inputs(), 0.0025)
    port = safety.GetOutputPort("torque")
    before = {k: id(v) for k, v in vars(safety).items()}
    a = port.Eval(context).copy()
    np.testing.assert_array_equal(a, port.Eval(context))
    assert {k: id(v) for k, v in vars(safety).items()} == before
