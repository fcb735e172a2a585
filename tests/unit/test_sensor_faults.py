"""The `faults:` section: the faults as functions of time, read from YAML, checked by name."""
import numpy as np
import pytest

from drake_avic.config import ScenarioError, load_scenario
from drake_avic.core.sensor_faults import FaultWindow, NoiseBurst, SensorFaults
from drake_avic.io.resources import builtin_diagrams

PRESS = builtin_diagrams()["multi_collision"]


def test_no_fault_by_default():
    faults = SensorFaults()
    assert not faults.any and not faults.noisy
    assert np.array_equal(faults.offset(3.0), np.zeros(6)) and np.array_equal(faults.burst_std(3.0), np.zeros(6))
    assert not any(faults.held(k * 1e-3, k) for k in range(100)) and faults.delay_samples(1e-3) == 0


def test_offsets_bursts_and_lost_samples_follow_time():
    faults = SensorFaults(force_bias_N=[1.0, 0.0, 0.0], force_drift_N_s=[0.0, 0.0, -2.0],
                          noise_bursts=[NoiseBurst(1.0, 0.5, force_std_N=2.0), NoiseBurst(1.2, 1.0, torque_std_Nm=0.1)],
                          stale=[FaultWindow(2.0, 0.1)], drop_every=10, delay_s=0.004)
    assert faults.any and faults.noisy
    np.testing.assert_allclose(faults.offset(1.5), [1.0, 0.0, -3.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(faults.burst_std(0.99), np.zeros(6))
    np.testing.assert_allclose(faults.burst_std(1.3), [2.0] * 3 + [0.1] * 3)
    np.testing.assert_allclose(faults.burst_std(1.5), [0.0] * 3 + [0.1] * 3)     # the window is half-open
    assert [k for k in range(25) if faults.held(k * 1e-3, k)] == [10, 20]
    assert faults.held(2.05, 2050) and faults.held(2.0, 2001) and not faults.held(2.1, 2101)
    assert faults.delay_samples(1e-3) == 4


def test_the_section_reads_from_yaml_and_bad_values_are_named(tmp_path):
    text = PRESS.read_text() + """
faults:
  force_bias_N: [0.5, 0.0, 0.0]
  noise_bursts: [{start_s: 2.0, duration_s: 0.5, force_std_N: 2.0}]
  stale: [{start_s: 3.0, duration_s: 0.01}]
  drop_every: 7
  delay_s: 0.002
"""
    path = tmp_path / "faulty.yaml"
    path.write_text(text)
    faults = load_scenario(path).faults
    assert faults.noise_bursts == [NoiseBurst(2.0, 0.5, force_std_N=2.0)] and faults.stale == [FaultWindow(3.0, 0.01)]
    assert faults.drop_every == 7 and faults.delay_samples(1e-3) == 2
    for override, field in (("faults.drop_every=1", "faults.drop_every"), ("faults.delay_s=0.0005", "faults.delay_s"),
                            ("faults.force_bias_N=[1.0]", "faults.force_bias_N"),
                            ("faults.noise_bursts[0].force_std_N=-1", "faults.noise_bursts[0].force_std_N")):
        with pytest.raises(ScenarioError, match=field.replace("[", r"\[").replace("]", r"\]")):
            load_scenario(path, [override])
