"""Contact anticipation beliefs (paper, Section `sec:probform-kf-pred`, Table `tab:contact_preds`)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from drake_avic.core.estimators.contact_beliefs import (
    CONTACT_KINDS,
    ContactBelief,
    ContactBeliefs,
    measurement_covariance_from_joint_noise,
)

MM = 1e-3
R_1MM = np.full(3, (1 * MM) ** 2)  # diagonal of variances: 1 mm per axis

# The H4 task (`sec:exp-smooth_motion`): down to the table (z), along y to a wall, along x to an
# obstacle. True contact positions, and the paper's wrong initial guesses (Table tab:contact_preds):
# error 0.12 / 0.09 / 0.1 m along the contact's significant axis, std 0.3 / 0.2 / 0.2 m.
TRUE = {
    "table": np.array([0.55, 0.00, 0.10]),
    "wall": np.array([0.55, 0.30, 0.10]),
    "obstacle": np.array([0.75, 0.30, 0.10]),
}
EXPECTED = [
    {"name": "table", "kind": "collision", "position": [0.55, 0.00, 0.10 + 0.12], "std": [0.05, 0.05, 0.3]},
    {"name": "wall", "kind": "collision", "position": [0.55, 0.30 - 0.09, 0.10], "std": [0.05, 0.2, 0.05]},
    {"name": "obstacle", "kind": "collision", "position": [0.75 + 0.1, 0.30, 0.10], "std": [0.2, 0.05, 0.05]},
]


def _measure(rng: np.random.Generator, name: str, sigma: float = 1 * MM) -> np.ndarray:
    return TRUE[name] + rng.normal(0.0, sigma, 3)


# ---------------------------------------------------------------- Kalman filter
@pytest.mark.parametrize("spec, err", list(zip(EXPECTED, (0.12, 0.09, 0.1))), ids=["table", "wall", "obstacle"])
def test_belief_converges_from_paper_initial_guesses(spec, err):
    rng = np.random.default_rng(7)
    b = ContactBelief(spec["name"], spec["kind"], spec["position"], spec["std"], R=R_1MM)
    assert np.linalg.norm(b.mean - TRUE[spec["name"]]) == pytest.approx(err)
    stds = [b.std.max()]
    for _ in range(3):
        b.predict()
        b.update(_measure(rng, spec["name"]))
        stds.append(b.std.max())
    assert np.all(np.diff(stds) < 0), stds  # shrinks every trial
    assert np.linalg.norm(b.mean - TRUE[spec["name"]]) < 5 * MM
    assert np.all(b.std < 10 * MM)
    assert b.n_updates_ == 3


def test_isotropic_paper_stds_converge():
    """Isotropic initial stds 0.3 / 0.2 / 0.2 m with the paper's errors along one axis."""
    rng = np.random.default_rng(0)
    for spec, err, std in zip(EXPECTED, (0.12, 0.09, 0.1), (0.3, 0.2, 0.2)):
        b = ContactBelief(spec["name"], "collision", spec["position"], std, R=R_1MM)
        assert np.linalg.norm(b.mean - TRUE[spec["name"]]) == pytest.approx(err)
        for _ in range(3):
            b.predict().update(_measure(rng, spec["name"]))
        assert np.linalg.norm(b.mean - TRUE[spec["name"]]) < 5 * MM
        assert np.all(b.std < 10 * MM)


def test_filter_matrices_follow_the_paper():
    b = ContactBelief("c", "collision", [0, 0, 0], [0.3, 0.2, 0.1], process_std=2 * MM)
    kf = b.filter_
    np.testing.assert_array_equal(kf.F, np.eye(3))  # A = I
    np.testing.assert_array_equal(kf.B, np.zeros((3, 3)))  # B = 0
    np.testing.assert_array_equal(kf.H, np.eye(3))
    np.testing.assert_allclose(kf.P, np.diag([0.09, 0.04, 0.01]))
    P0 = b.covariance
    b.predict()
    np.testing.assert_allclose(b.covariance, P0 + (2 * MM) ** 2 * np.eye(3))
    np.testing.assert_array_equal(b.mean, np.zeros(3))  # static: the mean does not move


def test_single_update_matches_closed_form():
    P0, R = np.diag([0.09, 0.04, 0.01]), np.diag([1e-4, 4e-4, 1e-6])
    b = ContactBelief("c", "impactless", [0, 0, 0], np.sqrt(np.diag(P0)), R=np.diag(R))
    z = np.array([0.1, -0.05, 0.02])
    b.update(z)
    K = P0 @ np.linalg.inv(P0 + R)
    np.testing.assert_allclose(b.mean, K @ z)
    np.testing.assert_allclose(b.covariance, (np.eye(3) - K) @ P0, atol=1e-12)


def test_measurement_covariance_from_joint_noise():
    rng = np.random.default_rng(1)
    J = rng.normal(0, 0.5, (3, 7))
    sigma_q = np.linspace(1e-4, 7e-4, 7)
    R = measurement_covariance_from_joint_noise(J, sigma_q)
    np.testing.assert_allclose(R, J @ np.diag(sigma_q**2) @ J.T)
    assert np.allclose(R, R.T) and np.linalg.eigvalsh(R).min() >= -1e-18
    # scalar sigma_q broadcasts; Monte Carlo of the linearised kinematics agrees
    R1 = measurement_covariance_from_joint_noise(J, 1e-3)
    dq = rng.normal(0, 1e-3, (200_000, 7))
    np.testing.assert_allclose(np.cov((dq @ J.T).T), R1, rtol=0.05, atol=1e-9)
    with pytest.raises(ValueError):
        measurement_covariance_from_joint_noise(np.ones((2, 7)), 1e-3)
    # usable as the filter's R (default or per measurement)
    b = ContactBelief("c", "collision", [0, 0, 0], 0.1, R=R)
    np.testing.assert_allclose(b.filter_.R, R)
    b.update([0.01, 0, 0], R=R1)
    assert np.all(b.std < 0.1)


def test_widen_grows_std():
    b = ContactBelief("c", "collision", [0, 0, 0], [0.01, 0.02, 0.03])
    b.widen()  # default factor 4: std x 2
    np.testing.assert_allclose(b.std, [0.02, 0.04, 0.06])
    b.widen(9.0)
    np.testing.assert_allclose(b.std, [0.06, 0.12, 0.18])
    assert b.n_widened_ == 2
    for bad in (1.0, 0.5):
        with pytest.raises(ValueError):
            b.widen(bad)


def test_invalid_beliefs_rejected():
    with pytest.raises(ValueError):
        ContactBelief("c", "bump", [0, 0, 0], 0.1)
    with pytest.raises(ValueError):
        ContactBelief("c", "collision", [0, 0], 0.1)
    with pytest.raises(ValueError):
        ContactBelief("c", "collision", [0, 0, 0], [0.1, 0, 0.1])
    with pytest.raises(ValueError):
        ContactBelief("c", "collision", [0, 0, 0], 0.1, widen_factor=1.0)
    assert CONTACT_KINDS == ("collision", "impactless")


# ---------------------------------------------------------------- geometry
def test_sphere_geometry():
    c = np.array([0.1, 0.2, 0.3])
    b = ContactBelief("s", "collision", c, 0.1)
    reg = b.region(2.0)
    np.testing.assert_allclose(reg.center, c)
    np.testing.assert_allclose(reg.radii, [0.2, 0.2, 0.2])
    np.testing.assert_allclose(reg.axes.T @ reg.axes, np.eye(3), atol=1e-12)
    assert b.contains(c + [0.19, 0, 0], 2.0) and not b.contains(c + [0.21, 0, 0], 2.0)
    assert b.contains(c + [0.09, 0, 0]) and not b.contains(c + [0.11, 0, 0])  # default n_std = 1
    assert b.distance_to_region(c + [0.5, 0, 0], 2.0) == pytest.approx(0.3)
    assert b.distance_to_region(c + [0, -0.05, 0], 2.0) == pytest.approx(-0.15)
    assert b.distance_to_region(c + [0, 0, 0.2], 2.0) == pytest.approx(0.0, abs=1e-12)
    assert b.distance_to_region(c, 2.0) == pytest.approx(-0.2)
    # ray entry
    start = c + [-1.0, 0, 0]
    assert b.entry_distance(start, [1, 0, 0], 2.0) == pytest.approx(0.8)
    assert b.entry_distance(start, [5, 0, 0], 2.0) == pytest.approx(0.8)  # direction is normalised
    assert b.entry_distance(start, [-1, 0, 0], 2.0) is None  # behind
    assert b.entry_distance(start, [0, 1, 0], 2.0) is None  # misses
    assert b.entry_distance(start + [0, 0.1, 0], [1, 0, 0], 2.0) == pytest.approx(1 - math.sqrt(0.03))
    assert b.entry_distance(c + [0.05, 0, 0], [1, 0, 0], 2.0) == 0.0  # already inside


def test_ellipsoid_geometry():
    b = ContactBelief("e", "collision", [0, 0, 0], [0.1, 0.2, 0.4])
    reg = b.region(1.0)
    np.testing.assert_allclose(reg.radii, [0.1, 0.2, 0.4])
    np.testing.assert_allclose(np.abs(reg.axes), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(b.region(3.0).matrix, 9 * b.covariance)
    assert b.contains([0, 0, 0.39]) and not b.contains([0, 0.21, 0])
    assert b.contains([0, 0.39, 0], 2.0) and not b.contains([0.21, 0, 0], 2.0)
    assert b.distance_to_region([0, 0, 1.0]) == pytest.approx(0.6)
    assert b.distance_to_region([1.0, 0, 0]) == pytest.approx(0.9)
    assert b.distance_to_region([0, 0, 0]) == pytest.approx(-0.1)  # minus the smallest semi-axis
    # off-axis: the boundary point along the line to the centre lies on the ellipsoid
    p = np.array([0.3, 0.3, 0.0])
    d = b.distance_to_region(p)
    assert d == pytest.approx(np.linalg.norm(p) * (1 - 1 / math.sqrt(9 + 2.25)))
    q = p - d * p / np.linalg.norm(p)
    assert b.mahalanobis(q) == pytest.approx(1.0)
    assert b.entry_distance([0, 0, -1.0], [0, 0, 1]) == pytest.approx(0.6)


def test_rotated_ellipsoid_consistency():
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    P = Q @ np.diag([0.01**2, 0.03**2, 0.08**2]) @ Q.T
    c = np.array([0.4, -0.1, 0.2])
    b = ContactBelief("r", "impactless", c, 0.1)
    b.filter_.P = P
    n = 2.5
    reg = b.region(n)
    np.testing.assert_allclose(reg.radii, n * np.array([0.01, 0.03, 0.08]))
    for i in range(3):  # semi-axis tips lie on the boundary
        tip = reg.center + reg.radii[i] * reg.axes[:, i]
        assert b.mahalanobis(tip) == pytest.approx(n)
        assert b.distance_to_region(tip, n) == pytest.approx(0.0, abs=1e-12)
    pts = c + rng.normal(0, 0.15, (300, 3))
    for p in pts:  # contains <=> signed distance <= 0, and the boundary point is on the ellipsoid
        d = b.distance_to_region(p, n)
        assert b.contains(p, n) == (d <= 0)
        u = (p - c) / np.linalg.norm(p - c)
        assert b.mahalanobis(p - d * u) == pytest.approx(n, rel=1e-9)
        s = b.entry_distance(p, c - p, n)  # aiming at the centre: enters at max(d, 0)
        assert s == pytest.approx(max(d, 0.0), abs=1e-12)


# ---------------------------------------------------------------- the set of beliefs
class _Expected:  # an object with attributes, like scenario.ExpectedContact
    def __init__(self, **kw):
        self.__dict__.update(kw)


def test_build_from_dicts_and_objects():
    beliefs = ContactBeliefs.from_expected(EXPECTED, R=R_1MM)
    assert beliefs.names == ["table", "wall", "obstacle"] and len(beliefs) == 3
    np.testing.assert_allclose(beliefs["wall"].std, [0.05, 0.2, 0.05])
    objs = ContactBeliefs.from_expected([_Expected(**e) for e in EXPECTED])
    assert objs.names == beliefs.names and "table" in objs
    with pytest.raises(ValueError):
        ContactBeliefs.from_expected(EXPECTED + EXPECTED[:1])


def test_nearest_ahead_along_the_h4_task():
    beliefs = ContactBeliefs.from_expected(EXPECTED, region_n_std=1.0)
    start = np.array([0.55, 0.0, 0.6])
    assert beliefs.nearest_ahead(start, [0, 0, -1]).name == "table"
    assert beliefs.nearest_ahead(start, [0, 0, 1]) is None
    assert beliefs.nearest_ahead(start, [0, 0, -1], exclude=["table"]) is None
    s, b = beliefs.ahead(start, [0, 0, -1])[0]
    assert b.name == "table" and s == pytest.approx(0.6 - (0.22 + 0.3))
    assert beliefs.nearest_ahead(start, [0, 0, -1], max_distance=0.05) is None
    on_table = TRUE["table"]
    assert beliefs.nearest_ahead(on_table, [0, 1, 0], exclude=["table"]).name == "wall"
    assert beliefs.nearest_ahead(TRUE["wall"], [1, 0, 0], exclude=["table", "wall"]).name == "obstacle"
    assert beliefs.nearest_ahead(start, [0, 0, -1], kinds="impactless") is None
    path = [start, on_table, TRUE["wall"], TRUE["obstacle"]]
    hit = beliefs.next_along(path, 0)
    assert hit[0].name == "table" and hit[1] == 0
    hit = beliefs.next_along(path, 1, exclude=["table"])
    assert hit[0].name == "wall" and hit[1] == 1 and hit[2] == pytest.approx(0.21 - 0.2)
    assert beliefs.next_along(path, 2, exclude=["table", "wall"])[0].name == "obstacle"
    assert beliefs.next_along(path, 3) is None


def test_association_gating_and_discovery():
    beliefs = ContactBeliefs.from_expected(EXPECTED, R=R_1MM, gate_n_std=3.0, discovery_std=0.03)
    assert beliefs.associate(TRUE["table"], "collision").name == "table"  # 0.12 m off, std 0.3 m
    assert beliefs.associate(TRUE["table"]).name == "table"  # any kind
    assert beliefs.associate(TRUE["table"], "impactless") is None  # kind must match
    far = np.array([2.0, 2.0, 2.0])
    assert beliefs.associate(far, "collision") is None
    assert beliefs.associate(TRUE["table"], "collision", gate_n_std=0.1) is None  # tight gate
    # an impact-less surface change nobody anticipated
    change = np.array([0.55, 0.15, 0.10])
    assert beliefs.associate(change, "impactless") is None
    new = beliefs.discover(None, "impactless", change)
    assert new.name == "discovered_1" and new.kind == "impactless" and beliefs.names[-1] == new.name
    np.testing.assert_allclose(new.mean, change)
    np.testing.assert_allclose(new.std, [0.03] * 3)
    assert beliefs.associate(change + 0.01, "impactless") is new
    assert beliefs.discover(None, "impactless", far).name == "discovered_2"
    with pytest.raises(ValueError):
        beliefs.discover("table", "collision", far)


def test_a_contact_moved_a_few_cm_is_the_same_contact_and_its_estimate_follows():
    beliefs = ContactBeliefs.from_expected(
        [{"name": "wall", "kind": "collision", "position": [0.5, 0.16, 0.22], "std": 0.001, "segment": 1}],
        R=R_1MM)
    moved_to = np.array([0.5, 0.19, 0.22])                       # the wall moved 3 cm: 21 sigma off
    assert beliefs.associate(moved_to, "collision") is None
    beliefs.start_trial()
    b, new, moved = beliefs.record_contact(moved_to, "collision", segment=1)
    assert (b.name, new, moved) == ("wall", False, True)
    assert np.linalg.norm(b.mean - moved_to) < 1 * MM             # one trial: within 1 mm
    assert b.std[1] < 1.5 * MM                                    # as sure as the one measurement
    beliefs.start_trial()                                         # felt again there: a plain update
    assert beliefs.record_contact(moved_to + [0, 0.002, 0], "collision", segment=1)[1:] == (False, False)
    # beyond moved_gate_m, of another kind or segment, or already felt in the trial: not it
    beliefs.start_trial()
    assert beliefs.associate_moved(moved_to + [0, 0.06, 0], "collision", 1) is None
    assert beliefs.associate_moved(moved_to + [0, 0.03, 0], "impactless", 1) is None
    assert beliefs.associate_moved(moved_to + [0, 0.03, 0], "collision", 2) is None
    beliefs.record_contact(moved_to, "collision", segment=1)
    assert beliefs.associate_moved(moved_to + [0, 0.03, 0], "collision", 1) is None
    with pytest.raises(ValueError, match="moved_gate_m"):
        ContactBeliefs(moved_gate_m=-0.01)


def test_a_contact_met_in_a_later_segment_is_the_earlier_segment_s_unfelt_belief():
    """The wall moved beyond the reach of its segment (1) is met in segment 2, sliding along it."""
    beliefs = ContactBeliefs.from_expected(
        [{"name": "wall", "kind": "collision", "position": [0.5, 0.16, 0.22], "std": 0.001, "segment": 1},
         {"name": "block", "kind": "collision", "position": [0.66, 0.16, 0.22], "std": 0.001, "segment": 2}],
        R=R_1MM)
    met = np.array([0.53, 0.19, 0.22])                            # 4.2 cm from the wall, 13.3 from the block
    beliefs.start_trial()
    assert beliefs.associate_moved(met, "collision", 2) is None   # not the block
    b, new, moved = beliefs.record_contact(met, "collision", segment=2)
    assert (b.name, new, moved) == ("wall", False, True)
    assert np.linalg.norm(b.mean - met) < 1 * MM
    beliefs.start_trial()                                         # met there again: the same wall, not moved
    b, new, moved = beliefs.record_contact(met + [0, 0.001, 0], "collision", segment=2)
    assert (b.name, new, moved) == ("wall", False, False)
    # only a belief of an earlier segment, not felt in this trial, of the contact's kind
    beliefs.start_trial()
    assert beliefs.associate_passed(met, "collision", segment=1) is None
    assert beliefs.associate_passed(met, "impactless", segment=2) is None
    assert beliefs.associate_passed(met, "collision", segment=None) is None
    beliefs.record_contact(met, "collision", segment=2)
    assert beliefs.associate_passed(met + [0, 0.01, 0], "collision", segment=3) is None


def test_end_of_trial_widens_unfelt():
    beliefs = ContactBeliefs.from_expected(EXPECTED, R=R_1MM, process_std=0.0)
    before = {b.name: b.std.copy() for b in beliefs}
    beliefs.start_trial()
    beliefs["table"].update(TRUE["table"])
    widened = beliefs.end_of_trial(["table"])
    assert widened == ["wall", "obstacle"]
    np.testing.assert_allclose(beliefs["wall"].std, 2 * before["wall"])
    np.testing.assert_allclose(beliefs["obstacle"].std, 2 * before["obstacle"])
    assert np.all(beliefs["table"].std < before["table"])
    assert beliefs.n_trials_ == 1
    with pytest.raises(KeyError):
        beliefs.end_of_trial(["nope"])


def test_trials_protocol_h4_and_impactless_discovery():
    """Five trials of the H4 task plus an unknown impact-less change (Table tab:contact_preds)."""
    rng = np.random.default_rng(11)
    beliefs = ContactBeliefs.from_expected(EXPECTED, R=R_1MM)
    change = np.array([0.55, 0.15, 0.10])
    log = []
    for trial in range(5):
        beliefs.start_trial()
        news = []
        for name in ("table", "wall", "obstacle"):
            b, new, _ = beliefs.record_contact(_measure(rng, name), "collision")
            assert b.name == name and not new
            if name == "table":
                _, new, _ = beliefs.record_contact(change + rng.normal(0, MM, 3), "impactless")
                news.append(new)
        assert news == [trial == 0]  # discovered once, then associated
        assert beliefs.end_of_trial() == []  # everything was felt
        log.append({n: np.linalg.norm(beliefs[n].mean - TRUE.get(n, change)) for n in beliefs.names})
    assert len(beliefs) == 4
    for n in beliefs.names:
        assert log[2][n] < 5 * MM and np.all(beliefs[n].std < 10 * MM)
    # a contact the plan no longer reaches is widened, not silently kept
    beliefs.start_trial()
    beliefs.record_contact(_measure(rng, "table"), "collision")
    assert sorted(beliefs.end_of_trial()) == sorted(["wall", "obstacle", "discovered_1"])


def test_json_round_trip():
    rng = np.random.default_rng(5)
    beliefs = ContactBeliefs.from_expected(EXPECTED, R=R_1MM, gate_n_std=2.5, widen_factor=3.0)
    beliefs.start_trial()
    beliefs.record_contact(_measure(rng, "table"), "collision")
    beliefs.discover("surface_change", "impactless", [0.5, 0.1, 0.1], [0.02, 0.03, 0.04])
    beliefs.end_of_trial()
    text = json.dumps(beliefs.to_dict())
    again = ContactBeliefs.from_dict(json.loads(text))
    assert again.names == beliefs.names and again.n_trials_ == 1
    assert again.gate_n_std == 2.5 and again.widen_factor == 3.0
    for a, b in zip(again, beliefs):
        assert (a.name, a.kind, a.n_updates_, a.n_widened_) == (b.name, b.kind, b.n_updates_, b.n_widened_)
        np.testing.assert_allclose(a.mean, b.mean)
        np.testing.assert_allclose(a.covariance, b.covariance)
        np.testing.assert_allclose(a.R, b.R)
        assert a.process_std == b.process_std
    z = _measure(rng, "wall")
    again["wall"].predict().update(z)
    beliefs["wall"].predict().update(z)
    np.testing.assert_allclose(again["wall"].mean, beliefs["wall"].mean)
    single = ContactBelief.from_dict(json.loads(json.dumps(beliefs["table"].to_dict())))
    np.testing.assert_allclose(single.covariance, beliefs["table"].covariance)


def test_the_belief_array_round_trips_and_names_discoveries_by_index():
    from drake_avic.core.estimators.contact_beliefs import belief_layout, first_ahead

    beliefs = ContactBeliefs.from_expected(
        [{"name": "wall", "kind": "collision", "position": [0.5, 0.2, 0.22], "std": 0.01, "segment": 1},
         {"name": "patch", "kind": "impactless", "position": [0.5, -0.1, 0.22], "std": 0.02}])
    beliefs.start_trial()
    beliefs.record_contact([0.5, 0.203, 0.22], "collision")
    beliefs.record_contact([0.9, 0.0, 0.22], "collision")              # unexplained: discovered_1
    beliefs.end_of_trial()
    x = beliefs.to_array(["wall", "patch"], capacity=4)
    assert x.shape == (belief_layout(4).size,)
    again = ContactBeliefs.from_array(x, ["wall", "patch"], **beliefs.params())
    assert again.names == ["wall", "patch", "discovered_1"]
    for a, b in zip(beliefs, again):
        assert (a.kind, a.segment, a.n_updates_, a.n_widened_) == (b.kind, b.segment, b.n_updates_, b.n_widened_)
        assert np.array_equal(a.mean, b.mean) and np.array_equal(a.covariance, b.covariance)
    assert np.array_equal(again.to_array(["wall", "patch"], 4), x)
    p, d = np.array([0.5, 0.0, 0.22]), np.array([0.0, 1.0, 0.0])
    (s, nearest), *_ = beliefs.ahead(p, d)
    assert first_ahead(x, p, d, beliefs.region_n_std, np.zeros(4, bool)) == (0, s) and nearest.name == "wall"
    with pytest.raises(ValueError, match="exceed the capacity 2"):
        beliefs.to_array(["wall", "patch"], capacity=2)
