"""The detectors' force (core/events/force_conditioning.py): the noise floor it estimates, an
impact that barely moves it, and a sensor's own low-pass filter undone exactly."""
import math

import numpy as np
import pytest

from drake_avic.core.events.force_conditioning import ForceConditioner
from drake_avic.core.low_pass import low_pass_alpha


def _run(conditioner: ForceConditioner, forces: np.ndarray) -> tuple[np.ndarray, list[float]]:
    x, out, sigma = conditioner.initial_memory(), [], []
    for F in forces:
        conditioner.update_in_place(x, F)
        out.append(conditioner.filtered(x).copy())
        sigma.append(conditioner.noise_std(x))
    return np.array(out), sigma


@pytest.mark.parametrize("noise_N", [0.5, 1.0, 2.0])
def test_the_noise_floor_is_the_filtered_force_s_noise(noise_N):
    c = ForceConditioner(1e-3)
    forces = np.array([0.0, 0.0, 10.0]) + np.random.default_rng(1).normal(0, noise_N, (6000, 3))
    filtered, sigma = _run(c, forces)
    measured = filtered[3000:].std(axis=0).mean()          # the filtered force's own noise
    assert sigma[-1] == pytest.approx(measured, rel=0.1)
    assert sigma[-1] == pytest.approx(noise_N * math.sqrt(c.gain / (2 - c.gain)), rel=0.1)


def test_the_noise_floor_is_right_from_the_first_tenth_of_a_second():
    # the mean of the differences until the window is full: an average started at 0 read the
    # noise 18 % low at 0.1 s and 14 % low at 1 s, and the mode detector took noise for contact
    c = ForceConditioner(1e-3)
    forces = np.random.default_rng(2).normal(0, 1.0, (1000, 3))
    _, sigma = _run(c, forces)
    expected = math.sqrt(c.gain / (2 - c.gain))
    for k in (100, 300, 999):
        assert sigma[k] == pytest.approx(expected, rel=0.1), k


def test_an_impact_barely_raises_the_noise_floor():
    t = np.arange(3000) * 1e-3
    bump = 80.0 * np.exp(-0.5 * ((t - 1.0) / 0.01) ** 2)            # 80 N within ~20 ms, no noise
    _, sigma = _run(ForceConditioner(1e-3), np.stack([np.zeros_like(t), -bump, np.zeros_like(t)], axis=1))
    assert max(sigma) < 0.05


def test_a_sensor_low_pass_is_undone_exactly_and_a_non_finite_sample_is_skipped():
    a_s = low_pass_alpha(5.0, 1e-3)
    t = np.arange(400) * 1e-3
    true = np.stack([np.zeros_like(t), np.where(t > 0.1, 20.0 * np.sin(30 * (t - 0.1)) ** 2, 0.0),
                     np.full_like(t, 10.0)], axis=1)
    read = np.empty_like(true)
    read[0] = true[0]
    for k in range(1, len(t)):
        read[k] = read[k - 1] + a_s * (true[k] - read[k - 1])
    plain, _ = _run(ForceConditioner(1e-3), true)
    undone, _ = _run(ForceConditioner(1e-3, sensor_gain=a_s), read)
    np.testing.assert_allclose(undone, plain, atol=1e-9)
    c = ForceConditioner(1e-3)
    x = c.initial_memory()
    c.update_in_place(x, [1.0, 2.0, 3.0])
    before = x.copy()
    c.update_in_place(x, [np.nan, 0.0, 0.0])
    assert np.array_equal(x, before)
    with pytest.raises(ValueError, match="sensor_gain"):
        ForceConditioner(1e-3, sensor_gain=0.0)
