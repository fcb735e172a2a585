"""What the robot learns about its contacts from trial to trial (H4; no Drake import).

`ContactLearner` holds the contact beliefs (`contact_beliefs.ContactBeliefs`,
one Kalman filter per contact location) and one approach-velocity model per
collision (`approach_velocity.ApproachVelocityModel`, `eq:vel_update`). Per trial:

* `start_trial(plan)` -> the `TransitionSchedule` for the trial: every
  belief takes one step of process noise, and its region (at
  `region_n_std`) and learned approach speed give the windows;
* `learn(collisions, transitions, plan_time, segment_of, beliefs, approach)` after the
  trial, from the learned state the trial ran with (the arrays `belief_array()` and
  `approach_array()`, fixed-size, read back from its Context): each felt
  collision updates the belief that explains it (or is discovered as a new
  one) with the tool position at its onset, and its approach model with the
  (measured approach speed, impact force) pair. The model works in measured
  speeds (the physics: impact force against the speed the tool hit at); the
  speed commanded to the retimer is its answer times the ratio commanded /
  measured of the last trial whose belief was already tight (the tool lags
  the plan, which decelerates towards the segment's end, so it meets the
  contact a little slower); each impact-less transition (a mode change the
  ModeDetector confirmed that no collision explains: none within
  COLLISION_MODE_CHANGE_S of it, nor of the start of its episode of
  back-to-back detections, `impactless_transitions`, nor while it was being
  detected) likewise; beliefs not felt are widened. A collision at a contact
  already felt in the trial (the tool bounced back onto it) is reported as a
  re-contact and teaches nothing. Returns the per-contact records
  of summary.json `contacts[]` (`contact_record`): every contact felt, then every one known
  but not felt in the trial (`detected` false: an expected contact missed is kept, not dropped).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from drake_avic.core.estimators.approach_velocity import MAX_RECORDS, ApproachVelocityModel, approach_layout
from drake_avic.core.events.collision_detection import CollisionEvent
from drake_avic.core.estimators.contact_beliefs import CONTACT_KINDS, MAX_CONTACTS, ContactBeliefs, belief_layout
from drake_avic.core.estimators.learned_fields import FieldError, count, flag, non_negative, numbers
from drake_avic.core.layout import Layout
from drake_avic.core.motion.transition_schedule import (
    BLEND_TIME_S, REGION_N_STD, ContactRegion, TransitionSchedule, transition_windows)

__all__ = ["ApproachSettings", "CONTACT_FIELDS", "ContactLearner", "ImpactlessTransition", "approach_state_layout",
           "contact_record", "impactless_transitions", "LEARNED_FORMAT"]

#: The commanded/measured speed ratio is learned only from windows planned around a belief this
#: tight (m): with trial 1's 0.2 m regions the slow-down is scaled at the wrong place on the plan.
RATIO_TRUSTED_STD_M = 0.01
#: A mode change this close to a collision's onset is that collision's, not an impact-less one.
COLLISION_MODE_CHANGE_S = 0.6
#: Version of `ContactLearner.to_dict` (1: the objects' own dicts, before the fixed-size arrays).
LEARNED_FORMAT = 2


#: Every field of a summary.json `contacts[]` entry, in order: the results contract's, then ours
#: (docs/formats.md). Each entry has them all; one that does not apply is None.
CONTACT_FIELDS = ("name", "kind", "detected", "discovered", "moved", "t", "measured_position", "estimate_mean",
                  "estimate_std", "impact_force_N", "approach_velocity_m_s", "recontact", "plan_time", "segment",
                  "prior_mean", "prior_std", "commanded_approach_velocity_m_s", "normal", "pre_impact_force_N",
                  "next_approach_velocity_m_s")


def contact_record(name: str, kind: str, **fields: Any) -> dict:
    """A `contacts[]` entry with every CONTACT_FIELDS field: not detected, discovered, moved or a
    re-contact, and None elsewhere, unless `fields` say otherwise. `moved`: felt away from its
    belief's gate but within `ContactBeliefs.moved_gate_m` of it (the belief followed it)."""
    unknown = set(fields) - set(CONTACT_FIELDS)
    if unknown:
        raise KeyError(f"not contact record fields: {sorted(unknown)}")
    record = dict.fromkeys(CONTACT_FIELDS)
    record.update(name=name, kind=kind, detected=False, discovered=False, moved=False, recontact=False)
    record.update(fields)
    return record


@functools.lru_cache(maxsize=None)
def approach_state_layout(max_contacts: int = MAX_CONTACTS, max_records: int = MAX_RECORDS) -> Layout:
    """The approach-velocity models of every contact, by belief index: `modelled` (0/1), the
    `command_ratio` (commanded / measured speed; NaN: not learned) and the `models`
    (`approach_layout` rows)."""
    n = int(max_contacts)
    return Layout(modelled=n, command_ratio=n, models=(n, approach_layout(max_records).size))


@dataclass(frozen=True)
class ApproachSettings:
    """Parameters of every approach-velocity model (`eq:vel_update`)."""

    desired_force_N: float = 8.0
    beta: float = 0.001
    v_min: float = 0.005            # slower impacts stay below the collision detector's threshold
    initial_velocity: float = 0.05


@dataclass(frozen=True)
class ImpactlessTransition:
    """A confirmed mode change: when and where it was first felt (its detection's trigger), when
    the run of back-to-back detections it ends began (`episode_t`; its own trigger when it began
    one) and when it was decided (`decided_t`; its trigger when not given)."""

    t: float
    position: np.ndarray
    episode_t: float = math.nan
    decided_t: float = math.nan

    def __post_init__(self) -> None:
        for name in ("episode_t", "decided_t"):
            if math.isnan(getattr(self, name)):
                object.__setattr__(self, name, self.t)

    def explained_by(self, collision_t: float) -> bool:
        """Whether a collision at collision_t explains it: within COLLISION_MODE_CHANGE_S of its
        episode's start or of its trigger, or while it was being detected."""
        return (min(abs(self.t - collision_t), abs(self.episode_t - collision_t)) <= COLLISION_MODE_CHANGE_S
                or self.episode_t <= collision_t <= self.decided_t)


#: A detection triggered this soon after the previous decision continues its episode (s): the
#: detector's `holdoff_s`, within which a decision's new mode has not been felt steadily yet.
#: So does one triggered within the detector's `settle_travel_m` of travel from where that
#: decision was taken: its batch looked settled over that travel, and a change resuming within
#: it is the one the decision ended (multi_collision: the press into the wall settling after its
#: collision re-triggers 1.6-1.9 cm, 0.14-0.15 s, after the decision).
EPISODE_GAP_S = 0.1
#: A mode change decided within this distance (m) of where its detection began was felt by a tool
#: at rest: a sliding tool that stops lets its friction relax (multi_collision's slide ending short
#: of a wall moved away: |F_t|/F_n 0.35 -> 0.02 with the tool still), which is no surface it slid
#: onto. A sliding tool moves further between trigger and decision (at 3 mm/s, the slowest the
#: collision detector calls motion, 0.1 mm take 33 ms).
AT_REST_TRAVEL_M = 1e-4


def impactless_transitions(decisions: Sequence[Mapping[str, Any]],
                           settle_travel_m: float) -> list[ImpactlessTransition]:
    """The mode changes between contact modes among a trial's decisions (summary.json `modes`, in
    time order): not the start, nor lift-off into free space (the start's mode), nor contact made
    from it (a collision, the collision detector's to feel or miss: under 2 N of noise the table's
    touch-down was sometimes first detected 0.75 s after its impact), nor a change felt at rest
    (AT_REST_TRAVEL_M). Each carries the trigger time of its episode: the detections that follow
    each other within EPISODE_GAP_S, or within `settle_travel_m` (the mode detector's) of travel."""
    free = decisions[0]["mode"] if decisions and decisions[0]["trigger"] == "start" else None
    out, episode_t, last_t, last_position, mode = [], math.nan, -math.inf, None, free
    for d in decisions:
        trigger_position = d["trigger_position"] or d["position"]
        resumed = last_position is not None and math.dist(trigger_position, last_position) < settle_travel_m
        if d["trigger_t"] - last_t > EPISODE_GAP_S and not resumed:
            episode_t = d["trigger_t"]
        last_t, last_position = d["t"], d["position"]
        at_rest = bool(d["trigger_position"]) and math.dist(d["trigger_position"], d["position"]) < AT_REST_TRAVEL_M
        from_free = free is not None and mode == free
        if d["transition"]:
            mode = d["mode"]
        if d["transition"] and d["trigger"] != "start" and mode != free and not from_free and not at_rest:
            out.append(ImpactlessTransition(d["trigger_t"], np.asarray(trigger_position), episode_t, d["t"]))
    return out


class ContactLearner:
    """Beliefs and approach speeds across trials (module docstring)."""

    def __init__(self, beliefs: ContactBeliefs, approach: ApproachSettings | None = None,
                 region_n_std: float = REGION_N_STD, blend_s: float = BLEND_TIME_S,
                 max_contacts: int = MAX_CONTACTS) -> None:
        self.beliefs = beliefs
        self.expected_names = tuple(beliefs.names)       # the first entries of the belief array
        self.max_contacts = int(max_contacts)
        self.approach = approach or ApproachSettings()
        self.region_n_std = float(region_n_std)
        self.blend_s = float(blend_s)
        self.approach_models_: dict[str, ApproachVelocityModel] = {}
        self.command_ratio_: dict[str, float] = {}      # commanded / measured approach speed

    def approach_array(self) -> np.ndarray:
        """The approach models and speed ratios as fixed-size learned state (`approach_state_layout`)."""
        L = approach_state_layout(self.max_contacts)
        x = L.zeros()
        L.set(x, "command_ratio", np.full(self.max_contacts, np.nan))
        index = {name: i for i, name in enumerate(self.beliefs.names)}
        for name, model in self.approach_models_.items():
            L.view(x, "modelled")[index[name]] = 1.0
            L.view(x, "models")[index[name]] = model.to_array()
        for name, ratio in self.command_ratio_.items():
            L.view(x, "command_ratio")[index[name]] = ratio
        return x

    def load_arrays(self, beliefs: np.ndarray, approach: np.ndarray) -> None:
        """The learned state from its arrays (`belief_array`, `approach_array`)."""
        self.beliefs = ContactBeliefs.from_array(beliefs, self.expected_names, **self.beliefs.params())
        L, a = approach_state_layout(self.max_contacts), self.approach
        names = self.beliefs.names
        self.approach_models_ = {
            names[i]: ApproachVelocityModel.from_array(
                row, a.desired_force_N, a.beta, a.v_min, min(a.initial_velocity, float(row[0])))
            for i, row in enumerate(L.view(approach, "models")) if L.view(approach, "modelled")[i]}
        self.command_ratio_ = {names[i]: float(r) for i, r in enumerate(L.view(approach, "command_ratio"))
                               if not np.isnan(r)}

    def approach_model(self, name: str, v_nominal: float) -> ApproachVelocityModel:
        """The approach-velocity model of a collision (created at the safe initial speed)."""
        if name not in self.approach_models_:
            a = self.approach
            self.approach_models_[name] = ApproachVelocityModel(
                a.desired_force_N, a.beta, a.v_min, max(v_nominal, a.v_min), min(a.initial_velocity, v_nominal))
        return self.approach_models_[name]

    def commanded_speed(self, name: str, v_nominal: float) -> float:
        """The approach speed to command for a collision: the model's, corrected by the ratio."""
        model = self.approach_model(name, v_nominal)
        v = model.velocity_ * self.command_ratio_.get(name, 1.0)
        return float(min(max(v, model.v_min), model.v_nominal))

    def start_trial(self, plan) -> TransitionSchedule:
        """Begin a trial (process noise on every belief); the trial's transition schedule."""
        self.beliefs.start_trial()
        v_nominal = plan_speed_max(plan)
        speeds = {b.name: self.commanded_speed(b.name, v_nominal) for b in self.beliefs if b.kind == "collision"}
        regions = [ContactRegion(b.name, b.kind, b.mean, b.covariance, b.segment) for b in self.beliefs]
        return TransitionSchedule(transition_windows(plan, regions, speeds, self.region_n_std), self.blend_s)

    def belief_array(self) -> np.ndarray:
        """The beliefs as the ContactAnticipator's fixed-size learned state (`belief_layout`)."""
        return self.beliefs.to_array(self.expected_names, self.max_contacts)

    def learn(self, collisions: Sequence[CollisionEvent], transitions: Iterable[ImpactlessTransition],
              plan_time: Callable[[float], float], segment_of: Callable[[float], int],
              beliefs: np.ndarray, approach: np.ndarray) -> list[dict]:
        """Update the beliefs and approach models from a trial (module docstring), starting from the
        learned state the trial ran with (`beliefs`, `approach`: arrays read from its Context)."""
        self.load_arrays(beliefs, approach)
        records, felt = [], []
        for e in collisions:
            again = next((b for b in felt if b.mahalanobis(e.position, b.R) <= self.beliefs.gate_n_std), None)
            if again is not None:           # the tool bounced and touched the same contact again
                records.append(contact_record(again.name, "collision", detected=True, recontact=True, t=float(e.t),
                                              measured_position=e.position.tolist(), normal=e.normal.tolist(),
                                              impact_force_N=e.impact_force_N,
                                              approach_velocity_m_s=e.approach_speed_m_s,
                                              pre_impact_force_N=e.pre_impact_force.tolist()))
                continue
            rec = self._record(e.t, e.position, "collision", plan_time, segment_of)
            felt.append(self.beliefs[rec["name"]])
            model = self.approach_models_.get(rec["name"])
            commanded = self.commanded_speed(rec["name"], model.v_nominal) if model else None
            rec.update(impact_force_N=e.impact_force_N, approach_velocity_m_s=e.approach_speed_m_s,
                       commanded_approach_velocity_m_s=commanded,
                       normal=e.normal.tolist(), pre_impact_force_N=e.pre_impact_force.tolist())
            if model is not None:
                model.update(e.approach_speed_m_s, e.impact_force_N)
                met_by_its_approach = not rec["moved"] and rec["segment"] == self.beliefs[rec["name"]].segment
                trusted = rec["prior_std"] is not None and max(rec["prior_std"]) <= RATIO_TRUSTED_STD_M
                if met_by_its_approach and trusted:
                    self.command_ratio_[rec["name"]] = commanded / max(e.approach_speed_m_s, 1e-6)
                rec["next_approach_velocity_m_s"] = self.commanded_speed(rec["name"], model.v_nominal)
            records.append(rec)
        for tr in transitions:
            if any(tr.explained_by(e.t) for e in collisions):
                continue
            records.append(self._record(tr.t, tr.position, "impactless", plan_time, segment_of))
        felt_names = {rec["name"] for rec in records}
        records += [contact_record(b.name, b.kind, segment=b.segment, prior_mean=b.mean.tolist(),
                                   prior_std=b.std.tolist()) for b in self.beliefs if b.name not in felt_names]
        widened = set(self.beliefs.end_of_trial())
        for rec in records:
            b = self.beliefs[rec["name"]]
            rec.update(estimate_mean=b.mean.tolist(), estimate_std=b.std.tolist())
        self.widened_ = sorted(widened)
        return records

    def _record(self, t, p, kind, plan_time, segment_of) -> dict:
        tau = float(plan_time(t))
        segment = segment_of(tau)
        prior, moved = self.beliefs.explain(p, kind, segment=segment)
        prior_mean, prior_std = (prior.mean.tolist(), prior.std.tolist()) if prior else (None, None)
        b, new, moved = self.beliefs.record_explained(prior, moved, p, kind, segment=segment)
        return contact_record(b.name, kind, detected=True, discovered=new, moved=moved, t=float(t), plan_time=tau,
                              segment=segment, measured_position=np.asarray(p, float).tolist(),
                              prior_mean=prior_mean, prior_std=prior_std)

    def to_dict(self) -> dict[str, Any]:
        """The named dump of the learned arrays (format LEARNED_FORMAT)."""
        return {"format": LEARNED_FORMAT, "expected_names": list(self.expected_names),
                "beliefs": belief_layout(self.max_contacts).to_dict(self.belief_array()),
                "approach": approach_state_layout(self.max_contacts).to_dict(self.approach_array())}

    def import_state(self, state: Mapping[str, Any]) -> None:
        """Restore what `to_dict` wrote, or the format-1 dump of the objects (no "format" key)."""
        version = state.get("format", 1)
        if type(version) is not int:             # True == 1, 2.0 == 2 in Python
            raise FieldError("format", f"{version!r} is not an integer")
        if version == 1:
            self.beliefs = ContactBeliefs.from_dict(state["beliefs"])
            self.approach_models_ = {k: ApproachVelocityModel.from_dict(d)
                                     for k, d in state.get("approach_models", {}).items()}
            self.command_ratio_ = {k: float(v) for k, v in state.get("command_ratio", {}).items()}
            self.load_arrays(self.belief_array(), self.approach_array())    # it must fit the arrays
        elif version == LEARNED_FORMAT:
            if list(state["expected_names"]) != list(self.expected_names):
                raise ValueError(f"contact handling: the learned state's expected contacts "
                                 f"{state['expected_names']} are not the scenario's {list(self.expected_names)}")
            self.load_arrays(*learned_arrays(state, self.max_contacts))
        else:
            raise ValueError(f"contact handling: learned state format {version!r} is not known "
                             f"(this version reads 1 and {LEARNED_FORMAT})")


def learned_arrays(state: Mapping[str, Any], max_contacts: int = MAX_CONTACTS) -> tuple[np.ndarray, np.ndarray]:
    """(belief array, approach array) of a learned state's `contact_handling` (format 2), read
    exactly (`learned_fields.numbers`: no bool, no number as a string; null only where not
    learned yet) and checked: the flags 0 or 1, `kind` an index of CONTACT_KINDS, `segment` -1
    or more, the counts whole and non-negative, `n_records` within the records, the stds
    non-negative. FieldError names the field (`beliefs.n_updates[0]`)."""
    arrays = []
    for group, layout in (("beliefs", belief_layout(max_contacts)), ("approach", approach_state_layout(max_contacts))):
        given = state.get(group)
        if not isinstance(given, Mapping):
            raise FieldError(group, f"is a {type(given).__name__}, not an object")
        x = layout.zeros()
        for name in layout.names:
            if name not in given:
                raise FieldError(group, f"no {name!r}")
            layout.set(x, name, numbers(given[name], f"{group}.{name}", layout.view(x, name).shape,
                                        unset=group == "approach" and name != "modelled"))
        arrays.append(x)
    beliefs, approach = arrays
    b, a = belief_layout(max_contacts), approach_state_layout(max_contacts)
    for i in range(int(max_contacts)):
        flag(b.view(beliefs, "active")[i], f"beliefs.active[{i}]")
        count(b.view(beliefs, "kind")[i], f"beliefs.kind[{i}]", cap=len(CONTACT_KINDS) - 1)
        count(b.view(beliefs, "segment")[i], f"beliefs.segment[{i}]", low=-1)
        for name in ("n_updates", "n_widened"):
            count(b.view(beliefs, name)[i], f"beliefs.{name}[{i}]")
        flag(a.view(approach, "modelled")[i], f"approach.modelled[{i}]")
        row, rows = approach_layout(), a.view(approach, "models")[i]
        count(rows[row.slices["step"]][0], f"approach.models[{i}].step")
        count(rows[row.slices["n_records"]][0], f"approach.models[{i}].n_records", cap=row.parts["records"][0])
    count(b.view(beliefs, "n_trials")[0], "beliefs.n_trials")
    non_negative(b.view(beliefs, "std"), "beliefs.std")
    return beliefs, approach


def plan_speed_max(plan, step_s: float = 0.01) -> float:
    """The plan's highest tool speed (m/s), the nominal speed that bounds the approach speeds."""
    return max(float(np.linalg.norm(plan.sample(t).velocity)) for t in np.arange(0.0, plan.duration_s, step_s))
