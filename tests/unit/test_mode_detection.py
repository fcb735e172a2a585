"""TransitionDetector on synthetic sliding (no Drake): triggers, settling, early recognition."""
import numpy as np

from drake_avic.core.events.mode_detection import DetectorParams, TransitionDetector
from drake_avic.core.estimators.modes import ModeLibrary

UP = np.array([0.0, 0.0, 1.0])


def _slide(detector, surfaces, speed=0.12, R=10.0, dt=1e-3, noise=0.002, seed=0, spike_at=None):
    """Slide along y over consecutive surfaces [(length_m, mu)], the tool 8 cm long."""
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
        d = detector.step(t, np.array([0.5, y, 0.22]), np.array([0.0, speed, 0.0]), f, UP, 0.0)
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
    decisions = _slide(det, [(0.4, 0.4)], spike_at=2.0)
    assert det.library.mode_count == 1
    assert [d.transition for _, d in decisions][1:] == [False] * (len(decisions) - 1)
    assert len(decisions) >= 2 and decisions[1][1].trigger == "force jump"


def test_without_early_recognition_revisits_wait_for_the_settled_batch():
    det = TransitionDetector(ModeLibrary(threshold=0.02), DetectorParams(early_travel_m=0.0))
    decisions = _slide(det, [(0.34, 0.24), (0.3, 0.57), (0.3, 0.24)])
    assert [d.mode for _, d in decisions] == [0, 1, 0]
    y, revisit = decisions[2]
    assert not revisit.early and revisit.confidence >= 0.8 and y > 0.64 + 0.04 - 0.005
