"""A scenario resolved once, after validation, into what every floor below the runner reads:
the plan, the controller plant, the arm's initial positions, the control law, the contact
prior and the run's size. The station, the controller stack, the closed loop and the LCM path
take a `ResolvedScenario`; none of them builds a plan, a plant, a law or a learner again.

    resolved = resolve(load_scenario("diagrams/multi_collision.yaml"))
    loop = build_closed_loop(resolved)
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, replace

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from drake_avic.arm import make_controller_plant
from drake_avic.config import Scenario, ScenarioError, check_plan_reachable, initial_positions
from drake_avic.core.estimators.contact_beliefs import ContactBeliefs
from drake_avic.core.learning.contact_learning import ContactLearner
from drake_avic.core.laws.hybrid import HybridForceImpedanceLaw
from drake_avic.core.motion.plan import TaskPlan
from drake_avic.law_factory import make_control_law

SETTLE_S = 0.5                 # simulated after the (re-timed) plan ends
# A run estimated to need more simulation steps than this is refused unless forced (`--force`): a
# step of the whole framework takes a few ms here, so this is about an hour of simulation.
MAX_RUN_STEPS = 500_000


@dataclass(frozen=True)
class ResolvedScenario:
    """A validated scenario and what follows from it, each built once."""

    scenario: Scenario
    source: str                          # the file it came from, for error messages
    kind: str                            # the control law's kind (`controller.kind` or an override)
    plan: TaskPlan
    controller_plant: MultibodyPlant
    initial_positions: np.ndarray
    law: HybridForceImpedanceLaw         # the base law (contact handling blends it, `TransitionBlendLaw`)
    contact_learner: ContactLearner | None   # with contact handling: the prior beliefs, nothing learned yet
    first_trial_s: float                 # simulated time of a first trial: its (re-timed) plan and SETTLE_S

    def with_scene(self, scenario: Scenario) -> ResolvedScenario:
        """The same resolution over a moved scene (`faults.scene_moves`: obstacles and surfaces only)."""
        return replace(self, scenario=scenario)

    def check_run_size(self, trials: int) -> None:
        """Raise ScenarioError if `trials` trials need more than MAX_RUN_STEPS simulation steps
        (each as long as the first; the CLI's --force skips this)."""
        steps = trials * self.first_trial_s / self.scenario.time_step
        if steps > MAX_RUN_STEPS:
            raise ScenarioError(self.source, "time_step",
                                f"{trials} trial(s) of about {self.first_trial_s:.3g} s at "
                                f"{self.scenario.time_step:g} s need about {steps:.3g} simulation steps, above "
                                f"{MAX_RUN_STEPS}; give --force to run them anyway")


def resolve(scenario: Scenario, *, controller_kind: str | None = None, source: str = "<scenario>",
            check_reach: bool = False) -> ResolvedScenario:
    """Resolve a validated scenario (`config.load_scenario`); `controller_kind` overrides
    `controller.kind`. With `check_reach`, first `config.check_plan_reachable` on the same plan
    and plant (the CLI's check; slower). Raises ScenarioError for what only resolution finds (an
    unreachable plan or start, a fixed GMM's log that cannot be fitted)."""
    kind = controller_kind or scenario.controller.kind
    plan = TaskPlan.from_scenario(scenario.plan)
    plant = make_controller_plant(scenario.tool)
    if check_reach:
        check_plan_reachable(scenario, source, plant, plan)
    learner = make_contact_learner(scenario) if scenario.contact_handling.enabled else None
    end_s = plan.duration_s
    if learner is not None:      # trial 1 re-timed around the expected contacts (on a copy: it adds process noise)
        end_s = float(copy.deepcopy(learner).start_trial(plan).time_map.t_of_tau(plan.duration_s))
    return ResolvedScenario(
        scenario=scenario, source=source, kind=kind, plan=plan, controller_plant=plant,
        initial_positions=initial_positions(scenario, plant, source),
        law=make_control_law(scenario.controller, kind, source), contact_learner=learner,
        first_trial_s=end_s + SETTLE_S)


def make_contact_learner(scenario: Scenario) -> ContactLearner:
    """The scenario's contact beliefs (its expected contacts) and approach settings, nothing learned yet."""
    ch = scenario.contact_handling
    beliefs = ContactBeliefs.from_expected(
        scenario.expected_contacts, process_std=ch.process_std_m, R=np.full(3, ch.measurement_std_m**2),
        region_n_std=ch.region_n_std, discovery_std=ch.discovery_std_m,
        moved_gate_m=ch.moved_gate_m)
    return ContactLearner(beliefs, ch.approach_settings(scenario.desired_impact_force_N), ch.region_n_std,
                          ch.blend_time_s)
