"""The scenario's schema: dataclasses loaded with ``pydrake.common.yaml.yaml_load_typed`` (like the
manipulation package's ``Scenario``). Every length is in metres.

The field names are a contract (fields may be added, never renamed or moved). A section whose
parameters belong to a module (the tool, the mode detector, ...) is that module's own
dataclass, or inherits from it adding only the scenario's fields, so each default is
defined once, next to the code that uses it.
"""

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Optional

from drake_avic.arm import Tool

__all__ = [
    "CONTROLLER_KINDS",
    "IMPEDANCE_GAINS",
    "Robot",
    "Tool",
    "Sensor",
    "Table",
    "Surface",
    "Obstacle",
    "Spring",
    "ForceField",
    "Segment",
    "Plan",
    "ExpectedContact",
    "IGMMParams",
    "Controller",
    "ModeDetection",
    "ContactHandling",
    "Scenario",
]

# Known controller kinds; later issues extend this tuple.
CONTROLLER_KINDS: tuple[str, ...] = ("impedance", "avic", "fixed_gmm", "mrac", "aic", "bac")
FEEDFORWARD_DIRECTIONS: tuple[str, ...] = ("motion", "force")
DAMPING_RULES: tuple[str, ...] = ("critical", "paper")
CONTACT_KINDS: tuple[str, ...] = ("collision", "impactless")
FORCE_FIELD_KINDS: tuple[str, ...] = ("viscous", "springs")
IMPEDANCE_GAINS: tuple[str, ...] = ("max", "free")

# yaml_load_typed default-constructs every dataclass, so "required" fields
# carry a placeholder default (one that fails validation) plus this marker;
# the raw-schema check reports them as "missing required field".
_REQUIRED = {"required": True}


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


@dataclass
class Sensor:
    # Injected spikes (tests of the mode detector): spike_force_N added for 2 ms at each time.
    spike_times_s: list[float] = field(default_factory=list)
    spike_force_N: list[float] = _vec(0.0, 0.0, 0.0)
    force_noise_std: float = 0.0  # N
    torque_noise_std: float = 0.0  # N·m
    cutoff_hz: float = 0.0  # 0 = no low-pass filter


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
class Spring:
    anchor: list[float] = _required(factory=list)  # 3
    stiffness_N_m: float = _required(0.0)
    rest_length_m: float = 0.0


@dataclass
class ForceField:
    kind: str = "viscous"  # "viscous" | "springs"
    damping_start_N_s_m: float = 0.0
    damping_end_N_s_m: float = 0.0
    # A step of the viscosity: b jumps by damping_jump_N_s_m at damping_jump_at_s (< 0: never).
    damping_jump_at_s: float = -1.0
    damping_jump_N_s_m: float = 0.0
    springs: list[Spring] = field(default_factory=list)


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
class IGMMParams:
    """Hyper-parameters of the incremental GMM (features scaled by forward_model.FEATURE_SCALE)."""
    novelty_p: float = 0.001  # chi-square tail probability of the novelty test
    initial_std: float = 0.5  # of a new component, in scaled units
    v_min: float = 5.0  # prune components older than v_min updates ...
    sp_min: float = 2.5  # ... whose accumulated posterior is below sp_min
    max_components: int = 12


@dataclass
class Controller:
    kind: str = "impedance"
    stiffness_free: list[float] = _vec(300, 300, 300, 30, 30, 30)
    stiffness_max: list[float] = _vec(2000, 2000, 2000, 150, 150, 150)
    impedance_gains: str = "max"  # "max" | "free": constant-stiffness law
    damping_ratio: float = 1.0
    force_p_gain: float = 0.5
    force_i_gain: float = 5.0  # 1/s
    force_integral_limit_N: float = 20.0
    force_damping_N_s_m: float = 0.0  # damping on force-controlled axes (0: the motion axes' Kd)
    nullspace_stiffness: float = 20.0
    nullspace_damping: float = 4.0
    control_rate_hz: float = 1000.0
    desired_impact_force_N: float = 8.0
    # avic / fixed_gmm (docs/controllers.md)
    logistic_rate: float = 4.0  # r of eq:logistic_func, 1/N
    error_midpoint_N: float = 1.0  # eps0 of eq:logistic_func
    damping_rule: str = "critical"  # "critical" | "paper" (Kd = sqrt(Kp/4))
    feedforward_direction: str = "motion"  # "motion" | "force"
    igmm: IGMMParams = field(default_factory=IGMMParams)
    fixed_gmm_log: str = ""  # fixed_gmm: a training run's log.npz to fit on
    fixed_gmm_components: int = 5
    # baselines (docs/controllers.md; each starts from stiffness_free)
    mrac_omega: float = 1.5  # rad/s, reference-model natural frequency
    mrac_zeta: float = 1.0
    aic_belief_rate: float = 5.0
    aic_action_rate: float = 1000.0
    bac_kappa: float = 10.0  # 1/s, eps = de + kappa e


@dataclass
class ModeDetection:
    """The ModeDetector (avic and fixed_gmm only); docs/architecture.md, "Modes"."""
    enabled: bool = False
    threshold: float = 0.02  # BIRCH subcluster radius on the friction feature
    confidence_threshold: float = 0.8  # share of a batch that makes it an existing mode
    jump_threshold_N: float = 1.5  # trigger (a)
    error_threshold_N: float = 1.5  # trigger (b)
    drift_threshold: float = 0.015  # trigger (c)
    batch_size: int = 60
    settle_range: float = 0.005
    settle_travel_m: float = 0.02
    holdoff_s: float = 0.1
    tool_length_m: float = 0.08  # along the motion: how long a crossing lasts
    early_travel_m: float = 0.045  # > 0: early recognition of known modes after this travel
    min_normal_force_N: float = 1.0  # below: free space


@dataclass
class ContactHandling:
    """Anticipation, transition-phase controllers and retiming (docs/architecture.md, "Contact handling")."""
    enabled: bool = False
    region_n_std: float = 2.0  # the region C: the belief's ellipsoid at this many standard deviations
    blend_time_s: float = 0.2  # T of eq:ctrl_interp and of the eq:vel_prof speed blends
    collision_stiffness: list[float] = _vec(1000, 1000, 1000, 100, 100, 100)  # Kp* for collisions
    desired_impact_force_N: Optional[float] = None  # F_d of eq:vel_update; None: controller's
    initial_approach_speed_m_s: float = 0.05  # the safe first-trial approach speed
    min_approach_speed_m_s: float = 0.005  # slower impacts stay below the detection threshold
    velocity_learning_rate: float = 0.001  # beta of eq:vel_update, (m/s)/N
    process_std_m: float = 0.0005  # Kalman process noise per trial
    measurement_std_m: float = 0.001  # sensor model: tool position from the joint encoders
    discovery_std_m: float = 0.01  # std of a belief discovered from an unexpected contact change
    collision_force_threshold_N: float = 3.0
    collision_velocity_loss: float = 0.7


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
    table: Table = field(default_factory=Table)
    surfaces: list[Surface] = field(default_factory=list)
    obstacles: list[Obstacle] = field(default_factory=list)
    force_field: Optional[ForceField] = None
    expected_contacts: list[ExpectedContact] = field(default_factory=list)
    controller: Controller = field(default_factory=Controller)
    mode_detection: ModeDetection = field(default_factory=ModeDetection)
    contact_handling: ContactHandling = field(default_factory=ContactHandling)

    @property
    def nominal_duration_s(self) -> float:
        """Sum of the plan's segment durations."""
        return float(sum(s.duration for s in self.plan.segments))

    @property
    def desired_impact_force_N(self) -> float:
        """F_d of eq:vel_update: contact_handling's if given, else controller's (design.md's field)."""
        given = self.contact_handling.desired_impact_force_N
        return self.controller.desired_impact_force_N if given is None else given
