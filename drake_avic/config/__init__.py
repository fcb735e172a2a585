"""A scenario: its schema (`schema`), loading with ``--set`` overrides (`loading`), the value and
cross-field rules (`validation`) and the plan's checks against the arm and the scene
(`reachability`). Errors are `ScenarioError`: ``FILE: FIELD: message``, one line."""
from drake_avic.config.errors import ScenarioError
from drake_avic.config.loading import apply_override, load_scenario, parse_scenario
from drake_avic.config.reachability import (
    check_initial_positions, check_plan_clear_of_scene, check_plan_reachable, initial_positions)
from drake_avic.config.schema import (
    CONTROLLER_KINDS, IMPEDANCE_GAINS, ContactHandling, Controller, ExpectedContact, ForceFieldSpec, IGMMParams,
    ModeDetection, Obstacle, Plan, Robot, Scenario, Segment, Sensor, Spring, SuccessCriteria, Surface, Table, Tool)
from drake_avic.config.validation import combined_friction, validate

__all__ = [
    "CONTROLLER_KINDS", "IMPEDANCE_GAINS", "ContactHandling", "Controller", "ExpectedContact", "ForceFieldSpec",
    "IGMMParams", "ModeDetection", "Obstacle", "Plan", "Robot", "Scenario", "ScenarioError", "Segment",
    "Sensor", "Spring", "SuccessCriteria", "Surface", "Table", "Tool", "apply_override", "check_initial_positions",
    "check_plan_clear_of_scene", "check_plan_reachable", "combined_friction", "initial_positions",
    "load_scenario", "parse_scenario", "validate",
]
