"""Collision detection on synthetic impacts: force against the motion and the loss of velocity."""
import numpy as np
import pytest

from drake_avic.core.events.collision_detection import CollisionDetector, CollisionParams
from drake_avic.core.events.force_conditioning import ForceConditioner

DT = 1e-3


def _impact(speed=0.05, k=30000.0, mass=20.0, preload=np.zeros(3), direction=(0, 1, 0), duration=0.4):
    """A mass moving at `speed` along `direction` into a spring wall met after 0.1 s, with a constant
    extra load (friction) `preload`; returns t, p, v, F (force on the tool)."""
    d = np.asarray(direction, float)
    wall_at = 0.1 * speed
    x, v, rows = 0.0, speed, []
    for i in range(int(duration / DT)):
        f_wall = -k * max(x - wall_at, 0.0)
        a = f_wall / mass
        F = f_wall * d + preload
        rows.append((i * DT, x * d, v * d, F))
        v += a * DT
        x += v * DT
    t, p, vv, F = (np.array(c) for c in zip(*rows))
    return t, p, vv, F


def _run(detector, t, p, v, F):
    for row in zip(t, p, v, F):
        detector.step(*row)
    return detector.events


def test_an_impact_is_detected_at_its_onset_with_its_peak_force_along_the_normal():
    t, p, v, F = _impact(speed=0.05)
    (e,) = _run(CollisionDetector(), t, p, v, F)
    assert e.position[1] == pytest.approx(0.005, abs=1e-4)       # where the wall is
    assert np.allclose(e.normal, [0, -1, 0], atol=1e-6)
    peak = np.max(-F[:, 1])
    assert e.impact_force_N == pytest.approx(peak, rel=1e-6)
    assert e.impact_force_N == pytest.approx(0.05 * np.sqrt(30000 * 20), rel=0.05)   # v·sqrt(k m)
    assert e.approach_speed_m_s == pytest.approx(0.05, rel=1e-6)


def test_the_pre_impact_load_is_taken_out():
    friction = np.array([0.0, -4.0, 10.0])            # sliding friction and the pressing force
    t, p, v, F = _impact(speed=0.02, preload=friction)
    (e,) = _run(CollisionDetector(), t, p, v, F)
    assert np.allclose(e.pre_impact_force, friction, atol=1e-9)
    assert e.impact_force_N == pytest.approx(np.max(-(F[:, 1] - friction[1])), rel=1e-6)


def test_a_force_rise_without_loss_of_velocity_is_no_collision():
    t = np.arange(0, 0.5, DT)
    v = np.tile([0.0, 0.05, 0.0], (len(t), 1))
    p = np.cumsum(v, axis=0) * DT
    F = np.zeros((len(t), 3))
    F[t > 0.2, 1] = -6.0                              # friction steps up (a surface change), speed kept
    assert _run(CollisionDetector(), t, p, v, F) == []


def test_backing_slowly_out_of_a_press_is_no_collision_and_a_slow_rise_confirms_within_150_ms():
    """Both resist the motion by 6 N over 80 ms while the tool, at 4 mm/s, loses 70 % of its speed
    117 ms after the onset (multi_collision's block met where the tool overlaps part of its face:
    110-114 ms, logged). Leaving a 20 N press the force is released (the load falls): no collision;
    meeting the block the load grows."""
    t = np.arange(0, 0.6, DT)
    rise = np.clip((t - 0.3) / 0.08, 0.0, 1.0)
    speed = 0.004 * (1.0 - 0.9 * np.clip((t - 0.3) / 0.15, 0.0, 1.0))
    for sign, press, felt in ((-1.0, 20.0, False), (1.0, 8.0, True)):
        v = np.outer(speed, [sign, 0.0, 0.0])
        p = np.cumsum(v, axis=0) * DT
        F = np.zeros((len(t), 3))
        F[:, 0] = -press - sign * 6.0 * rise
        assert len(_run(CollisionDetector(), t, p, v, F)) == int(felt), sign
    assert _run(CollisionDetector(CollisionParams(confirm_window_s=0.1)), t, p, v, F) == []   # outlasts 100 ms


def test_no_detection_at_rest_and_bad_parameters_are_named():
    t = np.arange(0, 0.3, DT)
    zeros = np.zeros((len(t), 3))
    F = zeros.copy()
    F[t > 0.1, 2] = 20.0
    assert _run(CollisionDetector(), t, zeros, zeros, F) == []
    with pytest.raises(ValueError, match="velocity_loss"):
        CollisionParams(velocity_loss=1.5)
    with pytest.raises(ValueError, match="onset_force_N"):
        CollisionParams(onset_force_N=5.0, force_threshold_N=3.0)


def test_update_is_a_pure_function_of_a_fixed_size_memory():
    t, p, v, F = _impact(speed=0.05)
    detector = CollisionDetector()
    memory = detector.initial_memory()
    for row in zip(t, p, v, F):
        before = memory.copy()
        after = detector.update(memory, *row)
        assert np.array_equal(memory, before, equal_nan=True) and after.shape == memory.shape
        assert np.array_equal(detector.update(memory, *row), after, equal_nan=True)   # same in, same out
        memory = after
    (e,) = detector.events_of(memory)
    (streamed,) = _run(CollisionDetector(), t, p, v, F)
    assert e.to_dict() == streamed.to_dict()


def test_more_collisions_than_the_event_buffer_holds_is_an_error():
    t, p, v, F = _impact(speed=0.05, duration=0.4)
    detector = CollisionDetector(CollisionParams(refractory_s=0.01), max_events=1)
    late = t + t[-1] + DT                     # a second impact, after a fresh approach
    with pytest.raises(RuntimeError, match="more than 1 collisions in one trial"):
        _run(detector, np.concatenate([t, late]), np.concatenate([p, p]), np.concatenate([v, v]),
             np.concatenate([F, F]))


def _under_noise(detector, t, p, v, F, noise_N: float, seed: int):
    """Feed the detector as the controller stack does: the samples plus white noise, through the
    ForceConditioner (its low-passed force and noise floor)."""
    conditioner = ForceConditioner(DT)
    c, x = conditioner.initial_memory(), detector.initial_memory()
    noisy = F + np.random.default_rng(seed).normal(0.0, noise_N, F.shape)
    for k in range(len(t)):
        conditioner.update_in_place(c, noisy[k])
        detector.update_in_place(x, t[k], p[k], v[k], conditioner.filtered(c), conditioner.noise_std(c))
    return detector.events_of(x)


def _slow_contact(rise_N: float = 5.0, speed: float = 0.0073, lead_s: float = 2.0):
    """The learned approach meeting multi_collision's block (trial 3, no noise: 7.3 mm/s, the force
    against the motion rising ~5 N over ~100 ms while the tool stops), sliding along the wall with
    8 N of friction and pressing 10 N into wall and table: t, p, v, F and the contact's x."""
    t = np.arange(0.0, lead_s + 0.5, DT)
    tau = np.clip(t - lead_s, 0.0, None)
    v = np.zeros((len(t), 3))
    v[:, 0] = speed * np.exp(-(tau / 0.08) ** 2)
    p = np.cumsum(v, axis=0) * DT
    F = np.tile([-8.0, 10.0, -10.0], (len(t), 1))
    F[:, 0] -= rise_N * (1 - np.exp(-(tau / 0.06) ** 2))
    return t, p, v, F, p[np.searchsorted(t, lead_s), 0]


@pytest.mark.parametrize("seed", range(6))
def test_a_slow_contact_under_2_N_of_noise_is_felt_where_it_is(seed):
    # The force rises slower than the sliding reference window follows it by the 2.5 N onset
    # that 2 N of noise needs (the detector before the frozen reference missed all six seeds);
    # the reference frozen at half the onset level sees it.
    t, p, v, F, x_contact = _slow_contact()
    events = _under_noise(CollisionDetector(), t, p, v, F, 2.0, seed)
    assert len(events) == 1, [e.to_dict() for e in events]
    assert abs(events[0].position[0] - x_contact) < 1e-3
    # the peak of a noisy force reads high by up to ~2σ of the filtered noise (0.63 N)
    assert 4.0 < events[0].impact_force_N < 8.0
    assert events[0].approach_speed_m_s == pytest.approx(0.0073, rel=0.2)   # 6.3-7.3 mm/s over the seeds


@pytest.mark.parametrize("seed", range(3))
def test_noise_and_a_slow_load_change_are_no_collision_and_do_not_blind_the_detector(seed):
    # 6 s of 2 N noise, the friction rising 7 N over 60 ms at 4 s with the speed kept (a frozen
    # reference then times out), and then the slow contact: felt once, where it is
    t, p, v, F, x_contact = _slow_contact(lead_s=6.0)
    F[:, 0] -= np.clip((t - 4.0) / 0.06, 0.0, 1.0) * 7.0
    (event,) = _under_noise(CollisionDetector(), t, p, v, F, 2.0, seed)
    assert event.t > 6.0 and abs(event.position[0] - x_contact) < 1e-3
