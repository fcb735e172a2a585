"""The scenario's schema: dataclasses loaded with ``pydrake.common.yaml.yaml_load_typed`` (like the
manipulation package's ``Scenario``). Every length is in metres.

The field names are a contract (fields may be added, never renamed or moved; the controller's
law fields, once flat, moved into one section per law, and the flat form still loads). A section
whose parameters belong to a module (the tool, the mode detector, a law, ...) is that module's
own dataclass, or inherits from it adding only the scenario's fields, so each default is
defined once, next to the code that uses it.
"""

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any, Optional

from drake_avic.arm import Tool
from drake_avic.core.estimators.contact_beliefs import (
    DEFAULT_DISCOVERY_STD, DEFAULT_MEASUREMENT_STD, DEFAULT_MOVED_GATE_M, DEFAULT_PROCESS_STD)
from drake_avic.core.learning.contact_learning import ApproachSettings
from drake_avic.core.estimators.igmm import IGMMParams
from drake_avic.core.estimators.modes import LibraryParams
from drake_avic.core.events.collision_detection import CollisionParams
from drake_avic.core.events.mode_detection import DetectorParams
from drake_avic.core.force_fields import ForceFieldSpec, Spring
from drake_avic.core.laws.hybrid import IMPEDANCE_GAINS, SharedGains
from drake_avic.core.laws.registry import law_kinds, law_spec
from drake_avic.core.motion.transition_schedule import BLEND_TIME_S, REGION_N_STD
from drake_avic.core.safety import SafetyLimits
from drake_avic.core.sensor_faults import SensorFaults
from drake_avic.core.task_space import NullSpaceGains
from drake_avic.io.metrics import SuccessCriteria

__all__ = [
    "CONTROLLER_KINDS",
    "FLAT_LAW_FIELDS",
    "CONTROL_RATE_RANGE_HZ",
    "TIME_STEP_RANGE_S",
    "IMPEDANCE_GAINS",
    "Robot",
    "Tool",
    "Sensor",
    "Table",
    "Surface",
    "Obstacle",
    "Spring",
    "ForceFieldSpec",
    "Segment",
    "Plan",
    "ExpectedContact",
    "IGMMParams",
    "Controller",
    "ModeDetection",
    "ContactHandling",
    "SuccessCriteria",
    "Scenario",
]

#: The built-in controller kinds (`core.laws.registry.law_kinds()` has every registered one).
CONTROLLER_KINDS: tuple[str, ...] = law_kinds()

#: The flat form's law fields (`controller: {kind: mrac, mrac_omega: 2}`, the form before each law
#: had its section): flat name -> (the laws' sections it sets, its name there). Frozen: a new law
#: has its section only.
FLAT_LAW_FIELDS: dict[str, tuple[tuple[str, ...], str]] = {
    "impedance_gains": (("impedance",), "gains"),
    "logistic_rate": (("avic", "fixed_gmm"), "logistic_rate"),
    "error_midpoint_N": (("avic", "fixed_gmm"), "error_midpoint_N"),
    "damping_rule": (("avic", "fixed_gmm"), "damping_rule"),
    "feedforward_direction": (("avic", "fixed_gmm"), "feedforward_direction"),
    "igmm": (("avic", "fixed_gmm"), "igmm"),
    "fixed_gmm_log": (("fixed_gmm",), "log"),
    "fixed_gmm_components": (("fixed_gmm",), "components"),
    "mrac_omega": (("mrac",), "omega"),
    "mrac_zeta": (("mrac",), "zeta"),
    "aic_belief_rate": (("aic",), "belief_rate"),
    "aic_action_rate": (("aic",), "action_rate"),
    "bac_kappa": (("bac",), "kappa"),
}

#: The plant's time step (s, `time_step`): finer than 0.1 ms only multiplies the steps (hours
#: per trial here), coarser than 10 ms leaves the 1 kHz contact and control loops unresolved ...
TIME_STEP_RANGE_S = (1.0e-4, 1.0e-2)
#: ... and the control rate (Hz, `controller.control_rate_hz`): real torque loops run at 1 kHz
#: (KUKA FRI, Franka FCI), and the range is a decade either side of that.
CONTROL_RATE_RANGE_HZ = (100.0, 10000.0)

# yaml_load_typed default-constructs every dataclass, so "required" fields
# carry a placeholder default (one that fails validation) plus this marker;
# the raw-schema check reports them as "missing required field".
_REQUIRED = {"required": True}
# A field the loader fills, not a key of the file (the raw-schema check rejects it).
_LOADED = {"loaded": True}


def _required(default: Any = dataclasses.MISSING, factory: Any = dataclasses.MISSING):
    if factory is not dataclasses.MISSING:
        return field(default_factory=factory, metadata=_REQUIRED)
    return field(default=default, metadata=_REQUIRED)


def _vec(*values: float):
    return field(default_factory=lambda: list(values))


# --------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------


@dataclass
class Robot:
    # Seven joint angles (rad); None = inverse kinematics for plan.start.
    initial_positions: Optional[list[float]] = None
    safety: SafetyLimits = field(default_factory=SafetyLimits)  # on the real arm (docs/hardware.md)


@dataclass
class Sensor:
    # Injected spikes (tests of the mode detector): spike_force_N added for 2 ms at each time.
    spike_times_s: list[float] = field(default_factory=list)
    spike_force_N: list[float] = _vec(0.0, 0.0, 0.0)
    force_noise_std: float = 0.0  # N
    torque_noise_std: float = 0.0  # N·m
    cutoff_hz: float = 0.0  # 0 = no low-pass filter
    lcm_channel: Optional[str] = None  # real arm: an lcmt_force_torque channel; None: from external torques


@dataclass
class SceneMove:
    """An obstacle or a surface moved between trials (a fault of the world, `faults.scene_moves`)."""
    name: str = _required("")  # an obstacle's or a surface's
    trial: int = _required(0)  # from this trial on (1-based); moves add up
    offset: list[float] = _required(factory=list)  # m: [x, y, z] for an obstacle, [x, y] for a surface


@dataclass
class Faults(SensorFaults):
    """The sensor's faults (`SensorFaults`) and the world's: obstacles and surfaces moved per trial."""
    scene_moves: list[SceneMove] = field(default_factory=list)


@dataclass
class Table:
    center: list[float] = _vec(0.6, 0.0, 0.1)  # centre of the box, m
    size: list[float] = _vec(0.8, 1.2, 0.2)  # m
    friction: float = 0.3


@dataclass
class Surface:
    name: str = _required("")
    center: list[float] = _required(factory=list)  # x, y on the table top
    size: list[float] = _required(factory=list)  # sx, sy
    friction: float = _required(0.0)


@dataclass
class Obstacle:
    name: str = _required("")
    center: list[float] = _required(factory=list)  # 3
    size: list[float] = _required(factory=list)  # 3
    friction: float = 0.3


@dataclass
class Segment:
    to: list[float] = _required(factory=list)  # 3, tool frame T
    duration: float = _required(0.0)  # s
    force: list[float] = _vec(0.0, 0.0, 0.0)  # N; nonzero axes force-controlled
    # A horizontal circular arc around circle_center instead of a straight line:
    # circle_turns turns (counter-clockwise when positive) ending at `to`.
    circle_center: Optional[list[float]] = None  # 3
    circle_turns: float = 1.0


@dataclass
class Plan:
    start: list[float] = _required(factory=list)  # 3, tool frame T
    segments: list[Segment] = _required(factory=list)


@dataclass
class ExpectedContact:
    name: str = _required("")
    kind: str = _required("")  # "collision" | "impactless"
    position: list[float] = _required(factory=list)  # 3, tool frame T
    std: list[float] = _required(factory=list)  # 3
    segment: Optional[int] = None  # plan segment the contact is met in (None: the closest one)


@dataclass
class Controller(NullSpaceGains, SharedGains):
    """The controller: the host's fields every law shares and one law, the key of its section,
    for example::

        controller:
          stiffness_max: [2000, 2000, 2000, 150, 150, 150]
          mrac: {omega: 2.0}

    Shared (the host's and every law's): `stiffness_free`, `stiffness_max` and the force gains
    (`SharedGains`), the null-space gains (`NullSpaceGains`), `control_rate_hz` and
    `desired_impact_force_N`. The law's own parameters are its section, the registered params
    dataclass beside the law (`core.laws.registry`). The flat form (`kind: mrac`, `mrac_omega: 2`,
    `FLAT_LAW_FIELDS`) loads into this one (`config.loading`).
    """
    control_rate_hz: float = 1000.0
    desired_impact_force_N: float = ApproachSettings.desired_force_N  # F_d of eq:vel_update
    kind: str = "impedance"  # the law: its section's key (the flat form's `kind`)
    # The law sections given, by kind: the file's one, or in the flat form the kind's and every law
    # whose flat fields the file gives (what `--controller KIND` picks from). Filled by the loader.
    laws: dict[str, Any] = field(default_factory=dict, metadata=_LOADED)
    flat_form: bool = field(default=False, compare=False, metadata=_LOADED)  # given in the flat form

    @property
    def law(self) -> Any:
        """The params of the law in use (`kind`)."""
        return self.law_params()

    def law_params(self, kind: Optional[str] = None) -> Any:
        """The section of `kind` (default: `kind`) as given, else that law's defaults."""
        kind = kind or self.kind
        given = self.laws.get(kind)
        return given if given is not None else law_spec(kind).params()

    def field_path(self, kind: str, name: str) -> str:
        """The scenario path of the field `name` (dotted when nested) of `kind`'s section, as the
        file spells it: `controller.mrac.omega`, or in the flat form `controller.mrac_omega`."""
        if self.flat_form:
            head, _, rest = name.partition(".")
            for flat, (kinds, new) in FLAT_LAW_FIELDS.items():
                if kind in kinds and new == head:
                    return "controller." + flat + (f".{rest}" if rest else "")
        return f"controller.{kind}.{name}"


@dataclass
class ModeDetection(DetectorParams, LibraryParams):
    """The ModeDetector (avic and fixed_gmm only); docs/architecture.md, "Modes".

    The detector's parameters (`DetectorParams`) and its mode library's (`LibraryParams`).
    """
    enabled: bool = False


@dataclass
class ContactHandling:
    """Anticipation, transition-phase controllers and retiming (docs/architecture.md, "Contact handling")."""
    enabled: bool = False
    region_n_std: float = REGION_N_STD  # the region C: the belief's ellipsoid at this many standard deviations
    blend_time_s: float = BLEND_TIME_S  # T of eq:ctrl_interp and of the eq:vel_prof speed blends
    collision_stiffness: list[float] = _vec(1000, 1000, 1000, 100, 100, 100)  # Kp* for collisions
    desired_impact_force_N: Optional[float] = None  # F_d of eq:vel_update; None: controller's
    initial_approach_speed_m_s: float = ApproachSettings.initial_velocity  # the safe first-trial approach speed
    min_approach_speed_m_s: float = ApproachSettings.v_min  # slower impacts stay below the detection threshold
    velocity_learning_rate: float = ApproachSettings.beta  # beta of eq:vel_update, (m/s)/N
    process_std_m: float = DEFAULT_PROCESS_STD  # Kalman process noise per trial
    measurement_std_m: float = DEFAULT_MEASUREMENT_STD  # sensor model: tool position from the joint encoders
    discovery_std_m: float = DEFAULT_DISCOVERY_STD  # std of a belief discovered from an unexpected contact change
    moved_gate_m: float = DEFAULT_MOVED_GATE_M  # a contact felt this close to a known one it does not fit is it, moved
    collision_force_threshold_N: float = CollisionParams.force_threshold_N
    collision_velocity_loss: float = CollisionParams.velocity_loss

    # The scenario's names for these parameters predate the modules' (and are a contract): the
    # two mappings below are the only place they meet.
    def approach_settings(self, desired_force_N: float) -> ApproachSettings:
        """The approach-velocity models' parameters (`eq:vel_update`) with F_d = desired_force_N."""
        return ApproachSettings(desired_force_N=desired_force_N, beta=self.velocity_learning_rate,
                                v_min=self.min_approach_speed_m_s,
                                initial_velocity=self.initial_approach_speed_m_s)

    def collision_params(self) -> CollisionParams:
        """The CollisionDetector's thresholds (the others at their defaults)."""
        return CollisionParams(force_threshold_N=self.collision_force_threshold_N,
                               velocity_loss=self.collision_velocity_loss)


@dataclass
class Scenario:
    name: str = _required("")
    plan: Plan = _required(factory=Plan)
    seed: int = 0
    time_step: float = 0.001  # s
    trials: int = 1
    robot: Robot = field(default_factory=Robot)
    tool: Tool = field(default_factory=Tool)
    sensor: Sensor = field(default_factory=Sensor)
    faults: Faults = field(default_factory=Faults)
    table: Table = field(default_factory=Table)
    surfaces: list[Surface] = field(default_factory=list)
    obstacles: list[Obstacle] = field(default_factory=list)
    force_field: Optional[ForceFieldSpec] = None
    expected_contacts: list[ExpectedContact] = field(default_factory=list)
    controller: Controller = field(default_factory=Controller)
    mode_detection: ModeDetection = field(default_factory=ModeDetection)
    contact_handling: ContactHandling = field(default_factory=ContactHandling)
    success: SuccessCriteria = field(default_factory=SuccessCriteria)   # a trial's task-level criteria

    @property
    def nominal_duration_s(self) -> float:
        """Sum of the plan's segment durations."""
        return float(sum(s.duration for s in self.plan.segments))

    @property
    def desired_impact_force_N(self) -> float:
        """F_d of eq:vel_update: contact_handling's if given, else controller's (design.md's field)."""
        given = self.contact_handling.desired_impact_force_N
        return self.controller.desired_impact_force_N if given is None else given


def resolve_field_types(cls: type) -> None:
    """Gives the fields of `cls` and of its sections their types in place of annotation strings.

    yaml_load_typed reads `Field.type`; a section inherited from a module written with
    `from __future__ import annotations` (DetectorParams, IGMMParams, a law's params, ...) has
    strings there.
    """
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        f.type = hints[f.name]
        for tp in (f.type, *typing.get_args(f.type)):
            if dataclasses.is_dataclass(tp):
                resolve_field_types(tp)


resolve_field_types(Scenario)
