"""Scenario dataclasses, YAML loading with ``--set`` overrides, and validation.

A scenario is loaded with ``pydrake.common.yaml.yaml_load_typed`` (like the
manipulation package's ``Scenario``).  Before that, the raw YAML is checked
against the dataclass schema so that every error names the exact field
(``plan.segments[2].duration``).  Every length is in metres.
"""

import dataclasses
import difflib
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import yaml

from drake_avic.core.events.collision_detection import CollisionParams
from drake_avic.core.safety import SafetyLimits
from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

__all__ = [
    "CONTROLLER_KINDS",
    "CONTACT_KINDS",
    "FORCE_FIELD_KINDS",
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
    "Controller",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "parse_scenario",
    "apply_override",
    "validate",
    "combined_friction",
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

_TOLERANCE = 1e-9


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
class Tool:
    size: list[float] = _vec(0.08, 0.08, 0.04)  # m
    mass: float = 0.4  # kg
    friction: float = 0.6
    hydroelastic_modulus: float = 1.0e5  # Pa (docs/architecture.md, "Contact")
    hunt_crossley_dissipation: float = 5.0  # s/m (TAMSI, Lagged, Similar)
    relaxation_time: float = 0.0005  # s, the dissipation SAP uses (docs/architecture.md, "Contact")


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


# --------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------


class ScenarioError(ValueError):
    """A scenario problem; ``str()`` is ``"{source}: {field}: {message}"``."""

    def __init__(self, source: str, field: str, message: str):
        self.source = str(source)
        self.field = str(field)
        self.message = " ".join(str(message).split())  # always one line
        super().__init__(f"{self.source}: {self.field}: {self.message}")

    def __reduce__(self):
        return (type(self), (self.source, self.field, self.message))


# --------------------------------------------------------------------------
# Raw (untyped) schema check
# --------------------------------------------------------------------------


def _join(path: str, key: str) -> str:
    return key if not path else f"{path}.{key}"


def _optional_inner(tp: Any) -> Optional[Any]:
    """X for Optional[X] (or X | None), else None."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        args = typing.get_args(tp)
        if len(args) == 2 and type(None) in args:
            return args[0] if args[1] is type(None) else args[1]
    return None


def _list_inner(tp: Any) -> Optional[Any]:
    if typing.get_origin(tp) in (list, typing.List):
        (inner,) = typing.get_args(tp)
        return inner
    return None


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _field_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _unknown_field_message(key: Any, known: Sequence[str]) -> str:
    message = f"unknown field '{key}' (known: {', '.join(known)})"
    close = difflib.get_close_matches(str(key), known, n=1)
    if close:
        message += f"; did you mean '{close[0]}'?"
    return message


def _check_raw(value: Any, tp: Any, path: str, source: str) -> Any:
    """Checks raw YAML data against the schema type; returns it normalised
    (number strings such as ``5.0e6`` converted, nulls for sections dropped)."""
    inner = _optional_inner(tp)
    if inner is not None:
        if value is None:
            return None
        return _check_raw(value, inner, path, source)

    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(source, path or "<root>", f"expected a mapping, got {_describe(value)}")
        if "_tag" in value:
            raise ScenarioError(source, path or "<root>", f"unexpected YAML tag {value['_tag']}")
        fields = {f.name: f for f in dataclasses.fields(tp)}
        hints = _field_hints(tp)
        out: dict[str, Any] = {}
        for key, sub in value.items():
            sub_path = _join(path, str(key))
            if key not in fields:
                raise ScenarioError(source, sub_path, _unknown_field_message(key, list(fields)))
            sub_tp = hints[key]
            if sub is None and _optional_inner(sub_tp) is None and (
                dataclasses.is_dataclass(sub_tp) or _list_inner(sub_tp) is not None
            ):
                continue  # an empty section (`robot:`) means "use the defaults"
            out[key] = _check_raw(sub, sub_tp, sub_path, source)
        for name, f in fields.items():
            if f.metadata.get("required") and name not in out:
                raise ScenarioError(source, _join(path, name), "missing required field")
        return out

    element = _list_inner(tp)
    if element is not None:
        if not isinstance(value, list):
            raise ScenarioError(source, path, f"expected a list, got {_describe(value)}")
        return [_check_raw(v, element, f"{path}[{i}]", source) for i, v in enumerate(value)]

    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ScenarioError(source, path, f"expected a number, got {_describe(value)}")
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                raise ScenarioError(source, path, f"expected a number, got {_describe(value)}") from None
        return value

    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ScenarioError(source, path, f"expected an integer, got {_describe(value)}")
        if isinstance(value, float):
            if value.is_integer():
                return int(value)
            raise ScenarioError(source, path, f"expected an integer, got {_describe(value)}")
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                raise ScenarioError(source, path, f"expected an integer, got {_describe(value)}") from None
        return value

    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(source, path, f"expected a string, got {_describe(value)}")
        return value

    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(source, path, f"expected true or false, got {_describe(value)}")
        return value

    raise TypeError(f"unsupported schema type {tp!r} at {path}")  # programming error


# --------------------------------------------------------------------------
# Overrides
# --------------------------------------------------------------------------

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_PATH_RE = re.compile(rf"^{_NAME}(\[\d+\])*(\.{_NAME}(\[\d+\])*)*$")
_TOKEN_RE = re.compile(rf"({_NAME})|\[(\d+)\]")


def _path_tokens(path: str) -> list[Union[str, int]]:
    tokens: list[Union[str, int]] = []
    for m in _TOKEN_RE.finditer(path):
        tokens.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
    return tokens


def _field_default(cls: type, name: str) -> Any:
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def _parse_override_value(text: str, leaf_tp: Any, path: str) -> Any:
    try:
        value = yaml_load(data="v: " + text)["v"]
        node = yaml.compose("v: " + text, Loader=yaml.SafeLoader).value[0][1]
        _reject_duplicate_keys(node, path, "--set", set())
    except yaml.YAMLError as e:
        problem = getattr(e, "problem", None) or str(e)
        raise ScenarioError("--set", path, f"cannot parse value {text!r}: {problem}") from None
    # `--set name=1` or `--set controller.kind=no`: a string field takes the text.
    if leaf_tp is str and isinstance(value, (bool, int, float)) and text.strip():
        return text.strip()
    return value


def apply_override(raw: dict, assignment: str) -> None:
    """Applies one ``FIELD=VALUE`` assignment (VALUE parsed as YAML) to the
    raw scenario mapping ``raw``, in place.  Missing sections are created."""
    source = "--set"
    if "=" not in assignment:
        raise ScenarioError(source, assignment.strip() or "<empty>", "expected FIELD=VALUE")
    path, text = assignment.split("=", 1)
    path = path.strip()
    if not _PATH_RE.match(path):
        raise ScenarioError(source, path or "<empty>", "not a field path (e.g. surfaces[1].friction)")
    if not isinstance(raw, dict):
        raise ScenarioError(source, path, "the scenario is not a mapping")
    tokens = _path_tokens(path)

    container: Any = raw
    tp: Any = Scenario
    walked = ""
    for pos, token in enumerate(tokens):
        last = pos == len(tokens) - 1
        inner = _optional_inner(tp)
        if inner is not None:
            tp = inner
        if isinstance(token, str):
            if not dataclasses.is_dataclass(tp):
                kind = "a list" if _list_inner(tp) is not None else "not a section"
                raise ScenarioError(source, path, f"'{walked}' is {kind}; it has no field '{token}'")
            if not isinstance(container, dict):
                raise ScenarioError(source, path, f"'{walked}' is {_describe(container)} in the file, not a mapping")
            names = [f.name for f in dataclasses.fields(tp)]
            if token not in names:
                raise ScenarioError(source, path, _unknown_field_message(token, names))
            sub_tp = _field_hints(tp)[token]
            walked = _join(walked, token)
            if last:
                container[token] = _parse_override_value(text, sub_tp, path)
                return
            if container.get(token) is None:
                # Absent (or null) section: create it so the walk can go on.
                target_tp = _optional_inner(sub_tp) or sub_tp
                if dataclasses.is_dataclass(target_tp):
                    container[token] = {}
                elif _list_inner(target_tp) is not None:
                    default = _field_default(tp, token)
                    container[token] = list(default) if isinstance(default, list) else []
                else:
                    raise ScenarioError(source, path, f"'{walked}' is not a section")
            container = container[token]
            tp = sub_tp
        else:
            element = _list_inner(tp)
            if element is None:
                raise ScenarioError(source, path, f"'{walked}' is not a list")
            if not isinstance(container, list):
                raise ScenarioError(source, path, f"'{walked}' is {_describe(container)} in the file, not a list")
            if token >= len(container):
                raise ScenarioError(
                    source, path, f"index {token} out of range ({walked} has {len(container)} entries)"
                )
            walked = f"{walked}[{token}]"
            if last:
                container[token] = _parse_override_value(text, element, path)
                return
            if container[token] is None and dataclasses.is_dataclass(_optional_inner(element) or element):
                container[token] = {}
            container = container[token]
            tp = element


# --------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------


def _reject_duplicate_keys(node: Any, path: str, source: str, seen_nodes: set) -> None:
    """Raise ScenarioError at the first mapping key given twice (YAML would keep the last)."""
    if id(node) in seen_nodes:
        return
    seen_nodes.add(id(node))
    if isinstance(node, yaml.MappingNode):
        lines: dict[str, int] = {}
        for key, value in node.value:
            name = key.value if isinstance(key, yaml.ScalarNode) else None
            sub_path = _join(path, str(name))
            line = key.start_mark.line + 1
            if name in lines:
                raise ScenarioError(source, sub_path, f"duplicate key '{name}' at line {line} "
                                                      f"(first given at line {lines[name]})")
            if name is not None:
                lines[name] = line
            _reject_duplicate_keys(value, sub_path, source, seen_nodes)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _reject_duplicate_keys(item, f"{path}[{i}]", source, seen_nodes)


def _load_raw(text: str, source: str) -> dict:
    if not text.strip():
        raise ScenarioError(source, "<root>", "empty scenario (expected a mapping with 'name' and 'plan')")
    try:
        raw = yaml_load(data=text)
        _reject_duplicate_keys(yaml.compose(text, Loader=yaml.SafeLoader), "", source, set())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e)
        raise ScenarioError(source, "<yaml>", f"syntax error at {where}{problem}") from None
    if raw is None:
        raise ScenarioError(source, "<root>", "empty scenario (expected a mapping with 'name' and 'plan')")
    if not isinstance(raw, dict):
        raise ScenarioError(source, "<root>", f"expected a mapping at the top level, got {_describe(raw)}")
    return raw


def _blame(field_path: str, overridden: Sequence[str]) -> bool:
    """True if an error at field_path is at or under an overridden path."""
    return any(
        field_path == p or field_path.startswith(p + ".") or field_path.startswith(p + "[")
        for p in overridden
    )


def parse_scenario(text: str, source: str = "<string>", overrides: Sequence[str] = ()) -> Scenario:
    """Parses scenario YAML text, applies ``--set`` overrides, validates."""
    if isinstance(overrides, str):
        overrides = (overrides,)
    raw = _load_raw(text, source)
    overridden: list[str] = []
    for assignment in overrides:
        apply_override(raw, assignment)
        overridden.append(assignment.split("=", 1)[0].strip())
    try:
        normalised = _check_raw(raw, Scenario, "", source)
        try:
            scenario = yaml_load_typed(schema=Scenario, data=yaml_dump(normalised))
        except Exception as e:  # should not happen after _check_raw
            raise ScenarioError(source, "<root>", f"cannot load: {e}") from None
        validate(scenario, source)
    except ScenarioError as e:
        if overridden and _blame(e.field, overridden):
            raise ScenarioError("--set", e.field, e.message) from None
        if overrides:
            applied = ", ".join(overrides)
            raise ScenarioError(e.source, e.field, f"{e.message} (after --set {applied})") from None
        raise
    return scenario


def load_scenario(path: Union[str, Path], overrides: Sequence[str] = ()) -> Scenario:
    """Reads a scenario YAML file, applies ``--set`` overrides, validates."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(source, "<file>", "no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(source, "<file>", f"cannot read: {e}") from None
    return parse_scenario(text, source=source, overrides=overrides)


# --------------------------------------------------------------------------
# Semantic validation
# --------------------------------------------------------------------------


def combined_friction(a: float, b: float) -> float:
    """Drake's rule for combining two friction coefficients: 2ab/(a+b)."""
    if a + b == 0:
        return 0.0
    return 2.0 * a * b / (a + b)


def _fmt(x: float) -> str:
    return f"{x:g}"


class _Checker:
    def __init__(self, source: str):
        self.source = source

    def fail(self, path: str, message: str) -> None:
        raise ScenarioError(self.source, path, message)

    def finite(self, obj: Any, path: str = "") -> None:
        if dataclasses.is_dataclass(obj):
            for f in dataclasses.fields(obj):
                self.finite(getattr(obj, f.name), _join(path, f.name))
        elif isinstance(obj, (list, tuple)):
            for i, v in enumerate(obj):
                self.finite(v, f"{path}[{i}]")
        elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
            if not math.isfinite(obj):
                self.fail(path, f"must be finite, got {_fmt(obj)}")

    def length(self, path: str, values: Sequence[float], n: int) -> None:
        if len(values) != n:
            self.fail(path, f"expected {n} values, got {len(values)}")

    def positive(self, path: str, value: float) -> None:
        if not value > 0:
            self.fail(path, f"must be > 0, got {_fmt(value)}")

    def nonnegative(self, path: str, value: float) -> None:
        if not value >= 0:
            self.fail(path, f"must be >= 0, got {_fmt(value)}")

    def positive_vec(self, path: str, values: Sequence[float], n: int) -> None:
        self.length(path, values, n)
        for i, v in enumerate(values):
            self.positive(f"{path}[{i}]", v)

    def friction(self, path: str, value: float) -> None:
        if not 0.0 < value <= 2.0:
            self.fail(path, f"friction must be in (0, 2], got {_fmt(value)}")

    def choice(self, path: str, value: str, allowed: Sequence[str], what: str) -> None:
        if value not in allowed:
            self.fail(path, f"unknown {what} '{value}' (known: {', '.join(allowed)})")

    def name(self, path: str, value: str) -> None:
        if not value.strip():
            self.fail(path, "must be a non-empty name")


def _arc_problem(start: Sequence[float], seg: Segment, tol: float = 1e-3) -> str:
    """Why a circle segment is inconsistent, or "" when it is fine."""
    c = [float(v) for v in seg.circle_center]
    a, b = [float(v) for v in start], [float(v) for v in seg.to]
    ra, rb = math.hypot(a[0] - c[0], a[1] - c[1]), math.hypot(b[0] - c[0], b[1] - c[1])
    if ra < tol:
        return "the segment starts at the circle's centre"
    if seg.circle_turns == 0 or not math.isfinite(seg.circle_turns):
        return f"circle_turns must be nonzero, got {seg.circle_turns}"
    if abs(a[2] - c[2]) > tol or abs(b[2] - c[2]) > tol:
        return "the circle is horizontal: start, to and centre need the same z"
    theta = math.atan2(a[1] - c[1], a[0] - c[0]) + 2 * math.pi * seg.circle_turns
    end = (c[0] + ra * math.cos(theta), c[1] + ra * math.sin(theta))
    if abs(rb - ra) > tol or math.hypot(end[0] - b[0], end[1] - b[1]) > tol:
        return (f"`to` must be where {seg.circle_turns} turn(s) from the segment's start end: "
                f"[{_fmt(end[0])}, {_fmt(end[1])}, {_fmt(c[2])}]")
    return ""


def validate(scenario: Scenario, source: str = "<scenario>") -> None:
    """Semantic checks; raises ScenarioError naming the first bad field.
    (Reachability of the plan is checked elsewhere.)"""
    c = _Checker(source)
    c.finite(scenario)

    c.name("name", scenario.name)
    if not 0 <= scenario.seed < 2**32:
        c.fail("seed", f"must be in [0, 2^32), got {scenario.seed}")
    if not 0.0 < scenario.time_step <= 0.01:
        c.fail("time_step", f"must be in (0, 0.01] s, got {_fmt(scenario.time_step)}")
    if scenario.trials < 1:
        c.fail("trials", f"must be >= 1, got {scenario.trials}")

    # robot
    if scenario.robot.initial_positions is not None:
        c.length("robot.initial_positions", scenario.robot.initial_positions, 7)

    # tool
    tool = scenario.tool
    c.positive_vec("tool.size", tool.size, 3)
    c.positive("tool.mass", tool.mass)
    c.friction("tool.friction", tool.friction)
    c.positive("tool.hydroelastic_modulus", tool.hydroelastic_modulus)
    c.nonnegative("tool.hunt_crossley_dissipation", tool.hunt_crossley_dissipation)
    c.nonnegative("tool.relaxation_time", tool.relaxation_time)
    c.length("sensor.spike_force_N", scenario.sensor.spike_force_N, 3)

    # sensor
    c.nonnegative("sensor.force_noise_std", scenario.sensor.force_noise_std)
    c.nonnegative("sensor.torque_noise_std", scenario.sensor.torque_noise_std)
    c.nonnegative("sensor.cutoff_hz", scenario.sensor.cutoff_hz)

    # table
    table = scenario.table
    c.length("table.center", table.center, 3)
    c.positive_vec("table.size", table.size, 3)
    c.friction("table.friction", table.friction)
    x_lo, x_hi = table.center[0] - table.size[0] / 2, table.center[0] + table.size[0] / 2
    y_lo, y_hi = table.center[1] - table.size[1] / 2, table.center[1] + table.size[1] / 2

    # surfaces
    seen: dict[str, str] = {}
    rects: list[tuple[float, float, float, float]] = []
    for i, s in enumerate(scenario.surfaces):
        p = f"surfaces[{i}]"
        c.name(f"{p}.name", s.name)
        if s.name in seen:
            c.fail(f"{p}.name", f"duplicate name '{s.name}' (also {seen[s.name]})")
        seen[s.name] = p
        c.length(f"{p}.center", s.center, 2)
        c.positive_vec(f"{p}.size", s.size, 2)
        c.friction(f"{p}.friction", s.friction)
        rect = (
            s.center[0] - s.size[0] / 2,
            s.center[0] + s.size[0] / 2,
            s.center[1] - s.size[1] / 2,
            s.center[1] + s.size[1] / 2,
        )
        if (
            rect[0] < x_lo - _TOLERANCE
            or rect[1] > x_hi + _TOLERANCE
            or rect[2] < y_lo - _TOLERANCE
            or rect[3] > y_hi + _TOLERANCE
        ):
            centre_inside = x_lo <= s.center[0] <= x_hi and y_lo <= s.center[1] <= y_hi
            c.fail(
                f"{p}.size" if centre_inside else f"{p}.center",
                f"leaves the table top (surface x in [{_fmt(rect[0])}, {_fmt(rect[1])}],"
                f" y in [{_fmt(rect[2])}, {_fmt(rect[3])}]; table top x in"
                f" [{_fmt(x_lo)}, {_fmt(x_hi)}], y in [{_fmt(y_lo)}, {_fmt(y_hi)}])",
            )
        for j, other in enumerate(rects):
            overlap_x = min(rect[1], other[1]) - max(rect[0], other[0])
            overlap_y = min(rect[3], other[3]) - max(rect[2], other[2])
            if overlap_x > _TOLERANCE and overlap_y > _TOLERANCE:
                c.fail(p, f"overlaps surfaces[{j}] ({scenario.surfaces[j].name})")
        rects.append(rect)

    # obstacles
    for i, o in enumerate(scenario.obstacles):
        p = f"obstacles[{i}]"
        c.name(f"{p}.name", o.name)
        if o.name in seen:
            c.fail(f"{p}.name", f"duplicate name '{o.name}' (also {seen[o.name]})")
        seen[o.name] = p
        c.length(f"{p}.center", o.center, 3)
        c.positive_vec(f"{p}.size", o.size, 3)
        c.friction(f"{p}.friction", o.friction)

    # force field
    ff = scenario.force_field
    if ff is not None:
        c.choice("force_field.kind", ff.kind, FORCE_FIELD_KINDS, "force field kind")
        c.nonnegative("force_field.damping_start_N_s_m", ff.damping_start_N_s_m)
        c.nonnegative("force_field.damping_end_N_s_m", ff.damping_end_N_s_m)
        c.nonnegative("force_field.damping_jump_N_s_m", ff.damping_jump_N_s_m)
        if ff.kind == "springs" and not ff.springs:
            c.fail("force_field.springs", "kind 'springs' needs at least one spring")
        for i, sp in enumerate(ff.springs):
            p = f"force_field.springs[{i}]"
            c.length(f"{p}.anchor", sp.anchor, 3)
            c.positive(f"{p}.stiffness_N_m", sp.stiffness_N_m)
            c.nonnegative(f"{p}.rest_length_m", sp.rest_length_m)

    # plan
    c.length("plan.start", scenario.plan.start, 3)
    if not scenario.plan.segments:
        c.fail("plan.segments", "needs at least one segment")
    previous = scenario.plan.start
    for i, seg in enumerate(scenario.plan.segments):
        p = f"plan.segments[{i}]"
        c.length(f"{p}.to", seg.to, 3)
        c.positive(f"{p}.duration", seg.duration)
        c.length(f"{p}.force", seg.force, 3)
        if seg.circle_center is not None:
            c.length(f"{p}.circle_center", seg.circle_center, 3)
            problem = _arc_problem(previous, seg)
            if problem:
                c.fail(f"{p}.circle_center", problem)
        previous = seg.to

    # expected contacts
    for i, ec in enumerate(scenario.expected_contacts):
        p = f"expected_contacts[{i}]"
        c.name(f"{p}.name", ec.name)
        c.choice(f"{p}.kind", ec.kind, CONTACT_KINDS, "contact kind")
        c.length(f"{p}.position", ec.position, 3)
        c.positive_vec(f"{p}.std", ec.std, 3)
        if ec.segment is not None and not 0 <= ec.segment < len(scenario.plan.segments):
            c.fail(f"{p}.segment", f"must index a plan segment (0..{len(scenario.plan.segments) - 1}), "
                                   f"got {ec.segment}")

    # controller
    ctrl = scenario.controller
    c.choice("controller.kind", ctrl.kind, CONTROLLER_KINDS, "controller kind")
    c.choice("controller.impedance_gains", ctrl.impedance_gains, IMPEDANCE_GAINS, "impedance_gains")
    c.choice("controller.damping_rule", ctrl.damping_rule, DAMPING_RULES, "damping rule")
    c.choice("controller.feedforward_direction", ctrl.feedforward_direction, FEEDFORWARD_DIRECTIONS,
             "feed-forward direction")
    c.positive("controller.logistic_rate", ctrl.logistic_rate)
    c.nonnegative("controller.error_midpoint_N", ctrl.error_midpoint_N)
    if not 0.0 < ctrl.igmm.novelty_p < 1.0:
        c.fail("controller.igmm.novelty_p", f"must be in (0, 1), got {ctrl.igmm.novelty_p}")
    c.positive("controller.igmm.initial_std", ctrl.igmm.initial_std)
    c.nonnegative("controller.igmm.v_min", ctrl.igmm.v_min)
    c.nonnegative("controller.igmm.sp_min", ctrl.igmm.sp_min)
    if ctrl.igmm.max_components < 1:
        c.fail("controller.igmm.max_components", f"must be >= 1, got {ctrl.igmm.max_components}")
    md = scenario.mode_detection
    for name in ("threshold", "jump_threshold_N", "error_threshold_N", "drift_threshold", "settle_range",
                 "settle_travel_m", "tool_length_m", "min_normal_force_N"):
        c.positive(f"mode_detection.{name}", getattr(md, name))
    c.nonnegative("mode_detection.early_travel_m", md.early_travel_m)
    c.nonnegative("mode_detection.holdoff_s", md.holdoff_s)
    if not 0.5 < md.confidence_threshold <= 1.0:
        c.fail("mode_detection.confidence_threshold", f"must be in (0.5, 1], got {md.confidence_threshold}")
    if md.batch_size < 20:
        c.fail("mode_detection.batch_size", f"must be >= 20, got {md.batch_size}")
    ch = scenario.contact_handling
    if ch.desired_impact_force_N is not None:
        c.positive("contact_handling.desired_impact_force_N", ch.desired_impact_force_N)
    for name in ("region_n_std", "blend_time_s", "initial_approach_speed_m_s", "min_approach_speed_m_s",
                 "velocity_learning_rate", "measurement_std_m", "discovery_std_m", "collision_force_threshold_N"):
        c.positive(f"contact_handling.{name}", getattr(ch, name))
    onset = CollisionParams.onset_force_N
    if ch.collision_force_threshold_N <= onset:
        c.fail("contact_handling.collision_force_threshold_N",
               f"must be above the collision onset force {onset:g} N, got {ch.collision_force_threshold_N}")
    c.nonnegative("contact_handling.process_std_m", ch.process_std_m)
    c.positive_vec("contact_handling.collision_stiffness", ch.collision_stiffness, 6)
    if not 0.0 < ch.collision_velocity_loss < 1.0:
        c.fail("contact_handling.collision_velocity_loss", f"must be in (0, 1), got {ch.collision_velocity_loss}")
    if ch.min_approach_speed_m_s > ch.initial_approach_speed_m_s:
        c.fail("contact_handling.min_approach_speed_m_s",
               f"{ch.min_approach_speed_m_s} is above initial_approach_speed_m_s {ch.initial_approach_speed_m_s}")
    for name in ("mrac_omega", "aic_belief_rate", "aic_action_rate", "bac_kappa"):
        c.positive(f"controller.{name}", getattr(ctrl, name))
    c.nonnegative("controller.mrac_zeta", ctrl.mrac_zeta)
    if ctrl.fixed_gmm_components < 1:
        c.fail("controller.fixed_gmm_components", f"must be >= 1, got {ctrl.fixed_gmm_components}")
    if ctrl.fixed_gmm_log and not Path(ctrl.fixed_gmm_log).is_file():   # whatever kind --controller picks
        c.fail("controller.fixed_gmm_log", f"no such file: {ctrl.fixed_gmm_log}")
    c.positive_vec("controller.stiffness_free", ctrl.stiffness_free, 6)
    c.positive_vec("controller.stiffness_max", ctrl.stiffness_max, 6)
    for i, (k_free, k_max) in enumerate(zip(ctrl.stiffness_free, ctrl.stiffness_max)):
        if k_free > k_max:
            c.fail(
                f"controller.stiffness_free[{i}]",
                f"exceeds stiffness_max[{i}] ({_fmt(k_free)} > {_fmt(k_max)})",
            )
    c.positive("controller.damping_ratio", ctrl.damping_ratio)
    c.nonnegative("controller.force_p_gain", ctrl.force_p_gain)
    c.nonnegative("controller.force_i_gain", ctrl.force_i_gain)
    c.nonnegative("controller.force_integral_limit_N", ctrl.force_integral_limit_N)
    c.nonnegative("controller.nullspace_stiffness", ctrl.nullspace_stiffness)
    c.nonnegative("controller.nullspace_damping", ctrl.nullspace_damping)
    c.positive("controller.control_rate_hz", ctrl.control_rate_hz)
    period = 1.0 / ctrl.control_rate_hz
    steps = round(period / scenario.time_step)
    if steps < 1 or abs(period - steps * scenario.time_step) > _TOLERANCE:
        c.fail(
            "controller.control_rate_hz",
            f"the control period 1/{_fmt(ctrl.control_rate_hz)} s must be an integer"
            f" multiple of time_step ({_fmt(scenario.time_step)} s)",
        )
    c.positive("controller.desired_impact_force_N", ctrl.desired_impact_force_N)
    c.nonnegative("controller.force_damping_N_s_m", ctrl.force_damping_N_s_m)
