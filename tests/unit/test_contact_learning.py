"""ContactLearner between trials, on synthetic events: association, re-contacts, impact-less changes,
approach speeds and the learned state's round trip."""
import json

import numpy as np
import pytest

from drake_avic.core.events.collision_detection import CollisionEvent
from drake_avic.core.estimators.contact_beliefs import ContactBeliefs
from drake_avic.core.learning.contact_learning import (
    CONTACT_FIELDS, ContactLearner, ImpactlessTransition, contact_record, impactless_transitions)
from drake_avic.core.events.mode_detection import DetectorParams
from drake_avic.core.motion.plan import TaskPlan
from drake_avic.io import results

# down 10 cm in 2 s, then +y 40 cm in 4 s (pressing); contacts: the table (segment 0), a wall (1)
PLAN = TaskPlan([0.5, -0.2, 0.33], [[0.5, -0.2, 0.215], [0.5, 0.175, 0.215]], [2.0, 4.0],
                [np.zeros(3), np.array([0, 0, -10.0])])
EXPECTED = [{"name": "table", "kind": "collision", "position": [0.51, -0.21, 0.34], "std": 0.3, "segment": 0},
            {"name": "wall", "kind": "collision", "position": [0.51, 0.07, 0.23], "std": 0.2, "segment": 1}]
TABLE, WALL = np.array([0.5, -0.2, 0.22]), np.array([0.5, 0.16, 0.22])


def _event(t, p, force, speed):
    return CollisionEvent(t=t, position=np.asarray(p, float), normal=np.array([0, 0, 1.0]),
                          direction=np.array([0, 0, -1.0]), approach_speed_m_s=speed,
                          pre_impact_force=np.zeros(3), impact_force_N=force, detected_t=t + 0.03)


def _learner():
    return ContactLearner(ContactBeliefs.from_expected(EXPECTED, R=np.full(3, 1e-6)))


def test_a_trial_updates_each_contact_once_reports_a_bounce_and_an_impactless_change():
    learner = _learner()
    learner.start_trial(PLAN)
    tau = {1.8: 1.8, 2.3: 1.9, 4.0: 3.5, 5.5: 5.8}                 # time -> plan time (a re-timed trial)
    events = [_event(1.8, TABLE, 26.0, 0.03), _event(2.3, TABLE + [0, 0, 0.0005], 4.0, 0.006),
              _event(5.5, WALL, 10.0, 0.02)]
    changes = [ImpactlessTransition(1.85, TABLE), ImpactlessTransition(4.0, [0.5, -0.04, 0.22])]
    records = learner.learn(events, changes, lambda t: tau[t], PLAN.segment_index, learner.belief_array(),
                            learner.approach_array())
    names = [(r["name"], r["kind"], r["recontact"], r["discovered"]) for r in records]
    assert names == [("table", "collision", False, False), ("table", "collision", True, False),
                     ("wall", "collision", False, False), ("discovered_1", "impactless", False, True)]
    for r, true in ((records[0], TABLE), (records[2], WALL)):
        assert np.allclose(r["estimate_mean"], true, atol=1e-3) and max(r["estimate_std"]) < 0.002
    assert learner.beliefs["discovered_1"].segment == 1               # felt in the slide
    # trial 1's regions were wide: the speed ratio is not learned from them
    assert learner.command_ratio_ == {}
    assert records[0]["commanded_approach_velocity_m_s"] == pytest.approx(0.05)
    # too strong an impact: the step of eq:vel_update by the inverse secant, to v F_d / F
    assert records[0]["next_approach_velocity_m_s"] == pytest.approx(0.03 * 8.0 / 26.0)


def test_the_speed_ratio_is_learned_only_from_a_contact_met_by_its_own_segment_s_approach():
    """A wall its segment no longer reaches, met in the next one (its force control pushing): that
    meeting's speed says nothing of what the wall's commanded approach gives."""
    tight = [dict(c, position=list(p), std=0.001) for c, p in zip(EXPECTED, (TABLE, WALL))]
    for t_wall, ratio_learned in ((5.5, True), (6.5, False)):         # plan time 5.5: segment 1; 6.5: the next
        plan = TaskPlan(PLAN.start, [*PLAN.ends, PLAN.ends[1] + [0.1, 0, 0]], [2.0, 4.0, 2.0],
                        [*PLAN.forces, np.array([0, 10.0, -10.0])])
        learner = ContactLearner(ContactBeliefs.from_expected(tight, R=np.full(3, 1e-6)))
        learner.start_trial(plan)
        learner.learn([_event(1.8, TABLE, 9.0, 0.02), _event(t_wall, WALL, 20.0, 0.13)], [], lambda t: t,
                      plan.segment_index, learner.belief_array(), learner.approach_array())
        assert ("wall" in learner.command_ratio_) == ratio_learned and "table" in learner.command_ratio_


def test_an_unfelt_contact_is_widened_and_the_state_round_trips():
    learner = _learner()
    learner.start_trial(PLAN)
    learner.learn([_event(1.8, TABLE, 26.0, 0.03)], [], lambda t: t, PLAN.segment_index, learner.belief_array(),
                            learner.approach_array())
    assert learner.widened_ == ["wall"]
    state = json.loads(json.dumps(learner.to_dict()))
    again = _learner()
    again.import_state(state)
    assert again.beliefs.names == learner.beliefs.names
    assert np.allclose(again.beliefs["table"].covariance, learner.beliefs["table"].covariance)
    assert again.approach_models_["table"].velocity_ == learner.approach_models_["table"].velocity_
    schedule = again.start_trial(PLAN)
    (w_table, w_wall) = schedule.windows
    assert w_table.name == "table" and w_table.tau_in > 1.5           # only just before the table now
    assert w_wall.tau_in <= 2.0 + 1e-9                                # the wide wall region: all of segment 1


def test_learning_starts_from_the_belief_array_the_trial_ran_with():
    """The beliefs come from the finished trial's Context (an array), not the learner's own."""
    learner = _learner()
    learner.start_trial(PLAN)
    ran_with = learner.belief_array(), learner.approach_array()
    learner.beliefs["table"].widen(100.0)                             # not what the trial ran with
    learner.approach_models_["table"].update(0.1, 50.0)
    learner.learn([_event(1.8, TABLE, 26.0, 0.03)], [], lambda t: t, PLAN.segment_index, *ran_with)
    reference = _learner()
    reference.start_trial(PLAN)
    reference.learn([_event(1.8, TABLE, 26.0, 0.03)], [], lambda t: t, PLAN.segment_index,
                    reference.belief_array(), reference.approach_array())
    assert np.array_equal(learner.belief_array(), reference.belief_array())
    assert np.array_equal(learner.approach_array(), reference.approach_array(), equal_nan=True)


def test_a_format_1_learned_state_loads_and_an_unknown_format_is_named():
    learner = _learner()
    learner.start_trial(PLAN)
    learner.learn([_event(1.8, TABLE, 26.0, 0.03)], [], lambda t: t, PLAN.segment_index,
                  learner.belief_array(), learner.approach_array())
    old = {"beliefs": learner.beliefs.to_dict(),               # what learned_state.json held before
           "approach_models": {k: m.to_dict() for k, m in learner.approach_models_.items()},
           "command_ratio": dict(learner.command_ratio_)}
    again = _learner()
    again.import_state(json.loads(json.dumps(old)))
    assert np.array_equal(again.belief_array(), learner.belief_array())
    assert np.array_equal(again.approach_array(), learner.approach_array(), equal_nan=True)
    with pytest.raises(ValueError, match="learned state format 7 is not known"):
        _learner().import_state({**learner.to_dict(), "format": 7})


def test_every_record_has_every_field_and_an_expected_contact_missed_is_kept():
    learner = _learner()
    learner.start_trial(PLAN)
    prior_wall = learner.beliefs["wall"].std.tolist()
    records = learner.learn([_event(1.8, TABLE, 26.0, 0.03)], [ImpactlessTransition(4.0, [0.5, -0.04, 0.22])],
                            lambda t: t, PLAN.segment_index, learner.belief_array(), learner.approach_array())
    assert all(list(r) == list(CONTACT_FIELDS) for r in records)
    table, change, wall = records
    assert (table["name"], table["detected"], table["moved"]) == ("table", True, False)
    assert change["kind"] == "impactless" and change["detected"] and change["discovered"]
    assert change["impact_force_N"] is None and change["approach_velocity_m_s"] is None   # null, not left out
    assert (wall["name"], wall["detected"], wall["discovered"]) == ("wall", False, False)    # missed, kept
    assert wall["t"] is None and wall["measured_position"] is None and wall["impact_force_N"] is None
    assert wall["prior_std"] == prior_wall and wall["estimate_std"][0] > prior_wall[0]   # widened
    assert not set(results.CONTACT_CONTRACT) - set(CONTACT_FIELDS)       # the contract's fields, and ours
    assert results.contract_problems({**_summary_head(), "trials": [
        {**results.empty_trial(1), "contacts": json.loads(json.dumps(records))}]}) == []


def _summary_head() -> dict:
    return {"scenario": "s", "controller": "avic", "package_version": "0", "drake_version": "0",
            "nominal_duration_s": 6.0}


def test_a_record_with_an_unknown_field_is_refused():
    with pytest.raises(KeyError, match="impact_N"):
        contact_record("wall", "collision", impact_N=3.0)


SETTLE_TRAVEL_M = DetectorParams().settle_travel_m
SLIDE_M_S = 0.1                     # the tool slides along y at this speed


def _decision(t, trigger_t, mode, transition=True, trigger="drift", travel=None):
    """A decision at t of a detection triggered at trigger_t, `travel` from where it was triggered
    (default: the slide's)."""
    y0 = SLIDE_M_S * trigger_t
    travel = SLIDE_M_S * (t - trigger_t) if travel is None else travel
    return {"t": t, "trigger_t": trigger_t, "mode": mode, "transition": transition, "trigger": trigger,
            "position": [0.5, y0 + travel, 0.22], "trigger_position": [0.5, y0, 0.22]}


def test_mode_changes_in_a_collision_s_episode_are_the_collision_s():
    decisions = [_decision(0.06, 0.0, 0, trigger="start"),
                 _decision(5.1, 1.4, 1),                       # contact from free space: not listed
                 _decision(8.0, 6.0, 2),                       # opened by the 6.0 s impact, decided at 8.0 ...
                 _decision(8.5, 8.05, 3),                      # ... and re-triggered at once: the same episode
                 _decision(11.0, 10.0, 4),                     # a surface change on its own
                 _decision(13.0, 12.5, 0)]                     # lift-off into free space: not listed
    transitions = impactless_transitions(decisions, SETTLE_TRAVEL_M)
    assert [(tr.t, tr.episode_t, tr.decided_t) for tr in transitions] == [
        (6.0, 6.0, 8.0), (8.05, 6.0, 8.5), (10.0, 10.0, 11.0)]
    collisions = (2.7, 6.0)
    assert [any(tr.explained_by(t) for t in collisions) for tr in transitions] == [True, True, False]


def test_contact_made_from_free_space_is_no_impactless_transition():
    """Under 2 N of noise the table's touch-down was first detected 0.75 s after its impact, out of the
    collision's reach: contact from free space is a collision, felt or missed, never a surface."""
    decisions = [_decision(0.06, 0.0, 0, trigger="start"), _decision(2.3, 2.1, 1), _decision(4.0, 3.5, 2),
                 _decision(6.0, 5.5, 0), _decision(7.0, 6.5, 1)]       # lift-off, then down again
    assert [tr.t for tr in impactless_transitions(decisions, SETTLE_TRAVEL_M)] == [3.5]


@pytest.mark.parametrize("gap_s, chained", [(0.14, True), (0.3, False)])
def test_a_change_resumed_within_the_settle_travel_continues_its_episode(gap_s, chained):
    """multi_collision: the press into the wall, settling after its collision, re-triggers the
    detector 0.14 s after the decision (1.4 cm at this slide's speed); 0.3 s later is 3 cm."""
    decisions = [_decision(0.06, 0.0, 0, trigger="start"), _decision(2.3, 1.5, 1),
                 _decision(5.3, 3.93, 3), _decision(5.77, 5.3 + gap_s, 2)]
    second = impactless_transitions(decisions, SETTLE_TRAVEL_M)[-1]
    assert second.t == pytest.approx(5.3 + gap_s)
    assert second.explained_by(3.93) == chained           # the wall's collision at 3.93 s
    assert impactless_transitions(decisions, 0.0)[-1].episode_t == second.t    # by time alone: its own


def test_a_mode_change_felt_at_rest_is_no_impactless_transition():
    """A slide that stops short of a wall moved away: the friction relaxes with the tool still."""
    decisions = [_decision(0.06, 0.0, 0, trigger="start"), _decision(2.3, 1.5, 1), _decision(4.0, 3.5, 2),
                 _decision(7.74, 7.68, 3, travel=5e-7),        # decided where it began: at rest
                 _decision(8.4, 7.74, 4, travel=0.04)]         # then pushed into the wall along it
    assert [tr.t for tr in impactless_transitions(decisions, SETTLE_TRAVEL_M)] == [3.5, 7.74]
