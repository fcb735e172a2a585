"""TransitionDetector on synthetic sliding (no Drake): triggers, settling, early recognition."""
import numpy as np

import pytest

from drake_avic.core.events.mode_detection import (Decision, DetectorParams, TransitionDetector, decision_buffer,
                                                   decisions_from_buffer, record_decision, slope_std)
from drake_avic.core.estimators.modes import FREE_SPACE_FEATURE, ModeLibrary, friction_feature
from drake_avic.core.vec3 import dot3, norm3

UP = np.array([0.0, 0.0, 1.0])


def _slide(detector, surfaces, speed=0.12, R=10.0, dt=1e-3, noise=0.002, seed=0, spike_at=None, state=None):
    """Slide along y over consecutive surfaces [(length_m, mu)], the tool 8 cm long; returns the
    decisions [(y, Decision)]. `state`: (memory, library state), updated in place (default: fresh)."""
    memory, library = state if state is not None else (detector.initial_memory(), detector.library.empty_state())
    rng = np.random.default_rng(seed)
    edges = np.cumsum([0.0] + [length for length, _ in surfaces])
    mus = [mu for _, mu in surfaces]
    out, y = [], 0.0
    for k in range(int(edges[-1] / speed / dt)):
        t = k * dt
        # the friction felt is the blend of the surfaces under the tool [y − 4 cm, y + 4 cm]
        lo, hi = y - 0.04, y + 0.04
        mu = sum(m * max(0.0, min(hi, b) - max(lo, a)) for m, a, b in zip(mus, edges[:-1], edges[1:])) / 0.08
        mu += noise * rng.normal()
        f = np.array([0.0, -mu * R, R])
        if spike_at is not None and abs(t - spike_at) < 0.003:
            f = f + np.array([0.0, -8.0, 6.0])
        d = detector.step(memory, library, t, np.array([0.5, y, 0.22]), np.array([0.0, speed, 0.0]), f, UP, 0.0)
        if d is not None:
            out.append((y, d))
        y += speed * dt
    return out


def test_every_crossing_is_detected_and_revisits_are_recognised_early():
    # A linear synthetic blend: early recognition works after 2 cm (the arm's default waits 4.5 cm).
    det = TransitionDetector(ModeLibrary(threshold=0.02), DetectorParams(early_travel_m=0.02))
    # A -> B -> A -> B, boundaries at 0.3, 0.6, 0.9 (the tool's centre; its edge touches 4 cm before)
    decisions = _slide(det, [(0.34, 0.24), (0.3, 0.57), (0.3, 0.24), (0.3, 0.57)])
    modes = [d.mode for _, d in decisions]
    assert modes == [0, 1, 0, 1], [(round(y, 3), d) for y, d in decisions]
    assert [d.new for _, d in decisions] == [True, True, False, False]
    for boundary, (y, d) in zip((0.34, 0.64, 0.94), decisions[1:]):
        if not d.new:
            assert d.early and y - (boundary - 0.04) < 0.05          # recognised mid-crossing
            assert d.confidence >= 0.8 and d.runner_up_confidence <= 0.5


def test_high_to_low_friction_is_detected_by_drift():
    det = TransitionDetector(ModeLibrary(threshold=0.02))
    decisions = _slide(det, [(0.34, 0.57), (0.3, 0.24)])
    assert [d.mode for _, d in decisions] == [0, 1]
    assert decisions[1][1].trigger == "drift"


def test_an_isolated_spike_is_no_transition():
    det = TransitionDetector(ModeLibrary(threshold=0.02))
    state = (det.initial_memory(), det.library.empty_state())
    decisions = _slide(det, [(0.4, 0.4)], spike_at=2.0, state=state)
    assert det.bound_library(state[1]).mode_count == 1
    assert [d.transition for _, d in decisions][1:] == [False] * (len(decisions) - 1)
    assert len(decisions) >= 2 and decisions[1][1].trigger == "force jump"


def test_without_early_recognition_revisits_wait_for_the_settled_batch():
    det = TransitionDetector(ModeLibrary(threshold=0.02), DetectorParams(early_travel_m=0.0))
    decisions = _slide(det, [(0.34, 0.24), (0.3, 0.57), (0.3, 0.24)])
    assert [d.mode for _, d in decisions] == [0, 1, 0]
    y, revisit = decisions[2]
    assert not revisit.early and revisit.confidence >= 0.8 and y > 0.64 + 0.04 - 0.005


def test_the_memory_is_the_whole_state_a_copy_re_runs_identically():
    det = TransitionDetector(ModeLibrary(threshold=0.02), DetectorParams(early_travel_m=0.02))
    state = (det.initial_memory(), det.library.empty_state())
    first = _slide(det, [(0.34, 0.24), (0.3, 0.57)], state=state)
    again = (state[0].copy(), state[1].copy())
    rest = _slide(det, [(0.3, 0.24), (0.3, 0.57)], seed=1, state=state)
    assert len(first) == 2 and [d.mode for _, d in rest][-2:] == [0, 1]     # recognised: the library came along
    assert _slide(det, [(0.3, 0.24), (0.3, 0.57)], seed=1, state=again) == rest
    assert np.array_equal(again[0], state[0], equal_nan=True) and np.array_equal(again[1], state[1])


def test_a_long_stationary_detection_keeps_the_latest_samples():
    """The batch is a ring buffer: a detection longer than batch_capacity_s decides on its latest samples."""
    det = TransitionDetector(ModeLibrary(threshold=0.02), DetectorParams(batch_capacity_s=0.1, settle_range=1e-9))
    assert det.capacity == 100
    memory, library = det.initial_memory(), det.library.empty_state()
    rng, still = np.random.default_rng(2), np.zeros(3)
    for k in range(500):      # standing still on noisy friction: never settled at this settle_range
        f = np.array([0.0, -(0.3 + 0.002 * rng.normal()) * 10.0, 10.0])
        assert det.step(memory, library, k * 1e-3, still, still, f, UP, 0.0) is None
    s, mu = det._samples(memory)
    assert s.size == 100 and memory[det.MEMORY["sample_count"]][0] == 500
    assert np.allclose(mu, mu[-1], atol=0.01) and mu[-1] == det.feature(f, UP)   # no noise floor: the samples


def test_the_decision_buffer_gives_back_the_decisions_and_refuses_an_overflow():
    det = TransitionDetector(ModeLibrary(threshold=0.02))
    decisions = [d for _, d in _slide(det, [(0.34, 0.57), (0.3, 0.24)])]
    buffer = decision_buffer(len(decisions))
    for d in decisions:
        record_decision(buffer, d)
    back = decisions_from_buffer(buffer)
    assert [Decision(**b) for b in back] == decisions
    assert back[0]["trigger"] == "start" and back[0]["trigger_position"] == []
    assert back[1]["trigger"] == "drift" and len(back[1]["trigger_position"]) == 3
    with pytest.raises(RuntimeError, match="max_decisions=2"):
        record_decision(buffer, decisions[0])


def test_the_closed_form_trend_agrees_with_polyfit_far_inside_its_margin():
    """_maybe_decide leaves the settle test to np.polyfit only within _TREND_MARGIN of the threshold."""
    from drake_avic.core.events import mode_detection as md
    rng, worst = np.random.default_rng(0), 0.0
    for _ in range(300):
        n, cap = int(rng.integers(60, 3000)), 3000
        speed = rng.uniform(0.01, 0.3)
        s = np.cumsum(np.abs(rng.normal(speed, 0.2 * speed, n)) * 1e-3)
        mu = rng.uniform(0.1, 0.8) + rng.normal(0, rng.uniform(1e-4, 0.01), n) + rng.normal(0, 0.5) * s
        m = np.zeros(md._SAMPLES + 2 * cap)
        m[md._SAMPLE_COUNT] = n
        m[md._SAMPLES:md._SAMPLES + 2 * n:2], m[md._SAMPLES + 1:md._SAMPLES + 2 * n:2] = s, mu
        k, moving, short, _, _, trend = md._batch_window(m, cap, 60, 0.02)
        if moving and not short:
            reference = abs(np.polyfit(s[-k:], mu[-k:], 1)[0]) * (s[-1] - s[-k])
            worst = max(worst, abs(trend - reference))
    assert worst < 1e-6 * md._TREND_MARGIN


def test_the_compiled_feature_is_friction_feature_bit_for_bit():
    """The detector's per-tick μ̂ (compiled) and modes.friction_feature (eq:mu_f_R, vectorised) are
    one formula: equal on random forces and normals, free space below the minimum normal force.
    R and ‖F_t‖ by core.vec3, the order the tick sums in (numpy's BLAS dot may not, by CPU)."""
    det = TransitionDetector(ModeLibrary(), DetectorParams(min_normal_force_N=1.0))
    rng = np.random.default_rng(3)
    free = 0
    for _ in range(500):
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        force = rng.normal(0.0, 5.0, 3)
        R = dot3(force, normal)
        expected = friction_feature(norm3(force - R * normal), R, 1.0)
        assert det.feature(force, normal) == expected
        free += expected == FREE_SPACE_FEATURE
    assert 100 < free < 400                       # both branches were taken


def test_under_1_N_of_noise_free_space_stays_free_and_a_touch_down_is_its_own_mode():
    # 2 s in free space (descending), then sliding 4 cm on one surface before another (as on
    # sliding_surfaces' table before S1). Judged sample by sample, one sample in a few hundred
    # passed 3 σ of normal force: free space never settled, and the table merged with the crossing.
    det = TransitionDetector(ModeLibrary())
    memory, library = det.initial_memory(), det.library.empty_state()
    rng, dt, sigma = np.random.default_rng(0), 1e-3, 1.0
    decisions, y, z = [], 0.0, 0.3
    for k in range(5000):
        t = k * dt
        if t < 2.0:
            z, v, f = z - 0.04 * dt, np.array([0.0, 0.0, -0.04]), np.zeros(3)
        else:                      # table 0.3 until y = 0.04 under the tool's front edge, then 0.15
            mu = 0.3 - 0.15 * min(max((y - 0.04) / 0.08, 0.0), 1.0)
            v, f = np.array([0.0, 0.025, 0.0]), np.array([0.0, -mu * 10.0, 10.0])
            y += 0.025 * dt
        d = det.step(memory, library, t, np.array([0.5, y, z]), v, f + rng.normal(0, sigma, 3), UP, 0.0,
                     noise_std=sigma)
        if d is not None:
            decisions.append((t, y, d))
    assert decisions[0][0] < 0.2 and decisions[0][2].mode == 0          # free space, at once
    table = [d for t, y, d in decisions if 2.0 < t and y < 0.04]
    assert len(table) == 1 and table[0].new                               # the table, before the crossing


def test_slope_std_is_the_spread_of_slopes_fitted_to_smoothed_white_noise():
    rng, b, n, sigma = np.random.default_rng(4), 0.05, 1000, 1.0
    travel = np.linspace(0.0, 0.1, n)
    slopes = []
    for _ in range(2000):
        y, smoothed = rng.normal(0.0, sigma * np.sqrt(b / (2 - b))), np.empty(n)   # stationary start
        for k, w in enumerate(rng.normal(0.0, sigma, n)):
            y += b * (w - y)
            smoothed[k] = y
        slopes.append(np.polyfit(travel, smoothed, 1)[0])
    expected = slope_std(travel, sigma * np.sqrt(b / (2 - b)), b)
    assert np.std(slopes) == pytest.approx(expected, rel=0.1)


def _noisy_slide(detector, surfaces, state, sigma=1.0, R=10.0, speed=0.1, seed=0):
    """`_slide` under force noise of std `sigma` (N), told to the detector."""
    memory, library = state
    rng, dt = np.random.default_rng(seed), 1e-3
    edges = np.cumsum([0.0] + [length for length, _ in surfaces])
    mus, out, y = [mu for _, mu in surfaces], [], 0.0
    for k in range(int(edges[-1] / speed / dt)):
        lo, hi = y - 0.04, y + 0.04
        mu = sum(m * max(0.0, min(hi, b) - max(lo, a)) for m, a, b in zip(mus, edges[:-1], edges[1:])) / 0.08
        f = np.array([0.0, -mu * R, R]) + rng.normal(0.0, sigma, 3)
        d = detector.step(memory, library, k * dt, np.array([0.5, y, 0.22]), np.array([0.0, speed, 0.0]), f, UP,
                          0.0, noise_std=sigma)
        if d is not None:
            out.append((y, d))
        y += speed * dt
    return out


def test_under_noise_one_surface_is_never_recognised_early_as_another_nor_founds_a_mode():
    # Two known modes 0.045 apart (sliding_surfaces' S2 and S3 under noise) and a far one. On S2
    # alone a line fitted to the noise, extrapolated over a tool length, named S3 early now and
    # then, and batches with noisy tails founded modes beside S2 (0.512, 0.594); a settled batch
    # may still take S2 for S3 (docs/faults.md). The crossing from S2 onto the far surface is
    # evident, and still recognised early.
    det = TransitionDetector(ModeLibrary())
    library = det.library.empty_state()
    lib = det.bound_library(library)
    rng = np.random.default_rng(5)
    for mu in (0.539, 0.584, 0.25):
        lib.decide(mu + 0.004 * rng.standard_normal(100))
    for seed in range(3):
        decisions = _noisy_slide(det, [(1.0, 0.539)], (det.initial_memory(0), library), seed=seed)
        assert not any(d.early or d.new for _, d in decisions), [(round(y, 3), d) for y, d in decisions]
    decisions = _noisy_slide(det, [(0.34, 0.539), (0.4, 0.25)], (det.initial_memory(0), library), seed=7)
    crossing = [d for y, d in decisions if y > 0.3]
    assert crossing and crossing[0].mode == 2 and crossing[0].early, [(round(y, 3), d) for y, d in decisions]
