"""WrenchSensor with its Context: the noise input scaled by the stds, the low-pass filter, and
the RandomSource that feeds it (the stream is the Context's seed)."""
import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from drake_avic.config import Tool
from drake_avic.arm import SENSOR_FRAME, TOOL_FRAME, add_arm_and_tool
from drake_avic.core.sensor_faults import FaultWindow, NoiseBurst, SensorFaults
from drake_avic.systems.wrench_sensor import WrenchSensor, add_noise_source, seed_noise

Q = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 1.0, 0.0])
STD = np.array([0.5, 0.5, 0.5, 0.05, 0.05, 0.05])


def _sensor_context(noise: np.ndarray | None, cutoff_hz: float = 0.0, previous=np.zeros(6),
                    faults: SensorFaults | None = None):
    """A sensor whose plant inputs are fixed from an unactuated plant at Q; noise None: a quiet sensor."""
    plant = MultibodyPlant(time_step=1e-3)
    _, tool = add_arm_and_tool(plant, Tool())
    plant.Finalize()
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, Q)
    stds = STD if noise is not None else np.zeros(6)
    sensor = WrenchSensor(plant, plant.GetBodyByName(TOOL_FRAME, tool), plant.GetFrameByName(SENSOR_FRAME),
                          force_noise_std=stds[0], torque_noise_std=stds[3], cutoff_hz=cutoff_hz, faults=faults)
    context = sensor.CreateDefaultContext()
    for name, port in (("reaction_forces", plant.get_reaction_forces_output_port()),
                       ("body_poses", plant.get_body_poses_output_port()),
                       ("body_spatial_velocities", plant.get_body_spatial_velocities_output_port()),
                       ("body_spatial_accelerations", plant.get_body_spatial_accelerations_output_port())):
        sensor.GetInputPort(name).FixValue(context, port.Eval(plant_context))
    if noise is not None:
        sensor.GetInputPort("noise").FixValue(context, noise)
    context.SetDiscreteState(0, previous)
    return sensor, context


def _sample(sensor, context) -> np.ndarray:
    return sensor.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).value().copy()


def _outputs(sensor, context, ticks: int, noise=None) -> np.ndarray:
    """The sensor's output after each of `ticks` samples (1 ms apart, the first at t = 0)."""
    out = []
    for k in range(ticks):
        context.SetTime(k * 1e-3)
        if noise is not None:
            sensor.GetInputPort("noise").FixValue(context, noise[k])
        context.get_mutable_discrete_state().SetFrom(sensor.EvalUniquePeriodicDiscreteUpdate(context))
        out.append(context.get_discrete_state(0).value().copy())
    return np.array(out)


def test_the_noise_input_is_scaled_by_the_stds_and_only_a_noisy_sensor_has_one():
    quiet, quiet_context = _sensor_context(None)
    assert not quiet.noisy and not quiet.HasInputPort("noise")
    raw = _sample(quiet, quiet_context)                   # what the unactuated plant gives: not zero
    assert np.abs(raw).max() > 1.0
    noise = np.array([1.0, -2.0, 3.0, -4.0, 5.0, -6.0])
    sensor, context = _sensor_context(noise)
    assert sensor.noisy
    assert np.array_equal(_sample(sensor, context), raw + noise * STD)


def test_the_low_pass_filter_moves_a_fraction_alpha_towards_the_sample():
    noise, previous = np.full(6, 2.0), np.full(6, 0.3)
    sensor, context = _sensor_context(noise, cutoff_hz=20.0, previous=previous)
    raw = _sample(*_sensor_context(None))
    alpha = 1.0 - np.exp(-2.0 * np.pi * 20.0 * 1e-3)
    assert _sample(sensor, context) == pytest.approx(previous + alpha * (raw + noise * STD - previous), abs=1e-12)


def test_the_random_source_stream_is_the_contexts_seed():
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(time_step=1e-3))
    _, tool = add_arm_and_tool(plant, Tool())
    plant.Finalize()
    sensor = builder.AddNamedSystem("wrench_sensor", WrenchSensor(
        plant, plant.GetBodyByName(TOOL_FRAME, tool), plant.GetFrameByName(SENSOR_FRAME), force_noise_std=0.5))
    source = add_noise_source(builder, sensor)
    assert source.get_name() == "wrench_sensor_noise"
    diagram = builder.Build()

    def first_sample(seed: int) -> np.ndarray:
        context = diagram.CreateDefaultContext()
        seed_noise(source, context, seed)
        return source.get_output_port().Eval(source.GetMyContextFromRoot(context)).copy()

    a = first_sample(4)
    assert np.array_equal(a, first_sample(4)) and not np.array_equal(a, first_sample(5))
    draws = np.array([first_sample(seed) for seed in range(200)]).ravel()
    assert abs(draws.mean()) < 0.15 and 0.9 < draws.std() < 1.1      # unit Gaussian: the sensor scales it


def test_a_bias_and_a_drift_offset_every_sample():
    raw = _sample(*_sensor_context(None))
    faults = SensorFaults(force_bias_N=[1.0, -2.0, 0.5], torque_bias_Nm=[0.1, 0.0, 0.0], force_drift_N_s=[0.0, 0.0, 4.0])
    out = _outputs(*_sensor_context(None, faults=faults), ticks=501)
    expected = raw + np.array([1.0, -2.0, 0.5 + 4.0 * 0.5, 0.1, 0.0, 0.0])
    np.testing.assert_allclose(out[500], expected, atol=1e-9)
    np.testing.assert_allclose(out[0] - raw, [1.0, -2.0, 0.5, 0.1, 0.0, 0.0], atol=1e-9)


def test_a_noise_burst_adds_its_std_only_inside_its_window_and_needs_a_noise_input():
    faults = SensorFaults(noise_bursts=[NoiseBurst(start_s=0.010, duration_s=0.005, force_std_N=3.0)])
    sensor, context = _sensor_context(None, faults=faults)
    assert sensor.noisy and sensor.HasInputPort("noise")
    raw = _sample(*_sensor_context(None))
    noise = np.ones((20, 6))
    out = _outputs(sensor, context, 20, noise)
    burst = np.zeros((20, 6))
    burst[10:15, :3] = 3.0
    np.testing.assert_allclose(out - raw, burst, atol=1e-9)


def test_lost_samples_hold_the_last_one_and_a_delay_shifts_by_whole_samples():
    noise = np.arange(30, dtype=float)[:, None] * np.ones(6)      # each sample distinct
    quiet = _outputs(*_sensor_context(np.zeros(6)), 30, noise)
    held = _outputs(*_sensor_context(np.zeros(6), faults=SensorFaults(
        drop_every=4, stale=[FaultWindow(start_s=0.020, duration_s=0.003)])), 30, noise)
    for k in range(30):
        lost = (k > 0 and k % 4 == 0) or 20 <= k < 23
        assert np.array_equal(held[k], held[k - 1]) == lost or (lost and k == 0)
        if not lost:
            np.testing.assert_array_equal(held[k], quiet[k])
    delayed = _outputs(*_sensor_context(np.zeros(6), faults=SensorFaults(delay_s=0.003)), 30, noise)
    np.testing.assert_array_equal(delayed[3:], quiet[:-3])
    np.testing.assert_array_equal(delayed[:3], np.zeros((3, 6)))
