"""Validation of a loaded scenario: the value rules of each field, then the checks across fields.

Every failure raises ScenarioError naming the first bad field (one line). Reachability of the
plan needs the arm's model and is checked in `drake_avic.config.reachability`.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from drake_avic.arm import HYDROELASTIC_MODULUS_RANGE_PA, TOOL_MASS_RANGE_KG
from drake_avic.config.errors import ScenarioError, join_path as _join
from drake_avic.config.scene_moves import scene_for_trial
from drake_avic.config.schema import (
    CONTROL_RATE_RANGE_HZ, TIME_STEP_RANGE_S, ContactHandling, Controller, ModeDetection, Scenario, Segment)
from drake_avic.core.estimators.contact_beliefs import CONTACT_KINDS
from drake_avic.core.events.collision_detection import CollisionParams
from drake_avic.core.force_fields import FORCE_FIELD_KINDS
from drake_avic.core.laws.hybrid import STIFFNESS_LIMIT
from drake_avic.core.laws.registry import law_kinds, law_spec
from drake_avic.core.motion.plan import (
    MAX_FORCE_AXIS_TRAVEL_M, MAX_FORCE_TARGET_N, MAX_TOOL_ACCELERATION_M_S2, MAX_TOOL_SPEED_M_S,
    MIN_SEGMENT_DURATION_S, TaskPlan)
from drake_avic.core.safety import SafetyLimits

__all__ = ["combined_friction", "validate"]

_TOLERANCE = 1e-9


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

    def within(self, path: str, value: float, bounds: tuple[float, float], unit: str) -> None:
        lo, hi = bounds
        if not lo <= value <= hi:
            self.fail(path, f"must be in [{_fmt(lo)}, {_fmt(hi)}] {unit}, got {_fmt(value)}")

    def stiffness(self, path: str, values: Sequence[float]) -> None:
        """6 positive stiffnesses, each at most STIFFNESS_LIMIT."""
        self.positive_vec(path, values, 6)
        for i, (k, limit) in enumerate(zip(values, STIFFNESS_LIMIT)):
            if k > limit:
                unit = "N/m" if i < 3 else "N·m/rad"
                self.fail(f"{path}[{i}]", f"must be at most {_fmt(limit)} {unit} (the iiwa's Cartesian "
                                          f"impedance limit), got {_fmt(k)}")

    def force_target(self, path: str, values: Sequence[float]) -> None:
        norm = math.hypot(*values)
        if norm > MAX_FORCE_TARGET_N:
            self.fail(path, f"a force target of {_fmt(norm)} N is above the plausible {_fmt(MAX_FORCE_TARGET_N)} N")

    def friction(self, path: str, value: float) -> None:
        if not 0.0 < value <= 2.0:
            self.fail(path, f"friction must be in (0, 2], got {_fmt(value)}")

    def choice(self, path: str, value: str, allowed: Sequence[str], what: str) -> None:
        if value not in allowed:
            self.fail(path, f"unknown {what} '{value}' (known: {', '.join(allowed)})")

    def name(self, path: str, value: str) -> None:
        if not value.strip():
            self.fail(path, "must be a non-empty name")


class _LawCheck:
    """The checks a law's params run on their own values (`registry.ParamsCheck`), failing at the
    field's path as the file spells it (`Controller.field_path`)."""

    def __init__(self, c: _Checker, controller: Controller, kind: str):
        self._c, self._path = c, lambda name: controller.field_path(kind, name)

    def positive(self, name: str, value: float) -> None:
        self._c.positive(self._path(name), value)

    def nonnegative(self, name: str, value: float) -> None:
        self._c.nonnegative(self._path(name), value)

    def choice(self, name: str, value: str, allowed: Sequence[str], what: str) -> None:
        self._c.choice(self._path(name), value, allowed, what)

    def file(self, name: str, value: str) -> None:
        if value and not Path(value).is_file():
            self._c.fail(self._path(name), f"no such file: {value}")

    def fail(self, name: str, message: str) -> None:
        self._c.fail(self._path(name), message)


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
    """Semantic checks; raises ScenarioError naming the first bad field: every field's own value
    rules first (`_check_fields`), then the rules across fields (`_check_across_fields`).
    (Reachability of the plan is checked in `config.reachability`.)"""
    c = _Checker(source)
    c.finite(scenario)
    ctrl = scenario.controller
    for kind, params in ctrl.laws.items():        # the law sections (a dict, which `finite` does not walk)
        for f in dataclasses.fields(params):
            c.finite(getattr(params, f.name), ctrl.field_path(kind, f.name))
    _check_fields(c, scenario)
    _check_across_fields(c, scenario)
    _check_scene_moves(c, scenario)


def _check_scene_moves(c: _Checker, scenario: Scenario) -> None:
    """Each move names an obstacle (offset x, y, z) or a surface (x, y), from a trial >= 1, and
    every trial's moved world passes the rules above."""
    sizes = {**{s.name: 2 for s in scenario.surfaces}, **{o.name: 3 for o in scenario.obstacles}}
    for i, move in enumerate(scenario.faults.scene_moves):
        p = f"faults.scene_moves[{i}]"
        if move.name not in sizes:
            c.fail(f"{p}.name", f"no obstacle or surface is named {move.name!r} (known: {sorted(sizes)})")
        c.length(f"{p}.offset", move.offset, sizes[move.name])
        if move.trial < 1:
            c.fail(f"{p}.trial", f"must be >= 1 (the first trial it applies to), got {move.trial}")
    for trial in sorted({m.trial for m in scenario.faults.scene_moves}):
        try:
            validate(scene_for_trial(scenario, trial), c.source)
        except ScenarioError as exc:
            c.fail("faults.scene_moves", f"the world of trial {trial}, moved: {exc.field}: {exc.message}")


# --------------------------------------------------------------------------
# Each field's own value rules, section by section
# --------------------------------------------------------------------------


def _check_fields(c: _Checker, scenario: Scenario) -> None:
    c.name("name", scenario.name)
    if not 0 <= scenario.seed < 2**32:
        c.fail("seed", f"must be in [0, 2^32), got {scenario.seed}")
    c.within("time_step", scenario.time_step, TIME_STEP_RANGE_S, "s")
    if scenario.trials < 1:
        c.fail("trials", f"must be >= 1, got {scenario.trials}")

    if scenario.robot.initial_positions is not None:
        c.length("robot.initial_positions", scenario.robot.initial_positions, 7)
    _check_safety(c, scenario.robot.safety)

    tool = scenario.tool
    c.positive_vec("tool.size", tool.size, 3)
    c.within("tool.mass", tool.mass, TOOL_MASS_RANGE_KG, "kg")
    c.friction("tool.friction", tool.friction)
    c.within("tool.hydroelastic_modulus", tool.hydroelastic_modulus, HYDROELASTIC_MODULUS_RANGE_PA, "Pa")
    c.nonnegative("tool.hunt_crossley_dissipation", tool.hunt_crossley_dissipation)
    c.nonnegative("tool.relaxation_time", tool.relaxation_time)

    sensor = scenario.sensor
    c.length("sensor.spike_force_N", sensor.spike_force_N, 3)
    c.nonnegative("sensor.force_noise_std", sensor.force_noise_std)
    c.nonnegative("sensor.torque_noise_std", sensor.torque_noise_std)
    c.nonnegative("sensor.cutoff_hz", sensor.cutoff_hz)
    _check_faults(c, scenario.faults, scenario.time_step)

    table = scenario.table
    c.length("table.center", table.center, 3)
    c.positive_vec("table.size", table.size, 3)
    c.friction("table.friction", table.friction)

    for i, s in enumerate(scenario.surfaces):
        p = f"surfaces[{i}]"
        c.name(f"{p}.name", s.name)
        c.length(f"{p}.center", s.center, 2)
        c.positive_vec(f"{p}.size", s.size, 2)
        c.friction(f"{p}.friction", s.friction)

    for i, o in enumerate(scenario.obstacles):
        p = f"obstacles[{i}]"
        c.name(f"{p}.name", o.name)
        c.length(f"{p}.center", o.center, 3)
        c.positive_vec(f"{p}.size", o.size, 3)
        c.friction(f"{p}.friction", o.friction)

    ff = scenario.force_field
    if ff is not None:
        c.choice("force_field.kind", ff.kind, FORCE_FIELD_KINDS, "force field kind")
        c.nonnegative("force_field.damping_start_N_s_m", ff.damping_start_N_s_m)
        c.nonnegative("force_field.damping_end_N_s_m", ff.damping_end_N_s_m)
        c.nonnegative("force_field.damping_jump_N_s_m", ff.damping_jump_N_s_m)
        for i, sp in enumerate(ff.springs):
            p = f"force_field.springs[{i}]"
            c.length(f"{p}.anchor", sp.anchor, 3)
            c.positive(f"{p}.stiffness_N_m", sp.stiffness_N_m)
            c.nonnegative(f"{p}.rest_length_m", sp.rest_length_m)

    c.length("plan.start", scenario.plan.start, 3)
    if not scenario.plan.segments:
        c.fail("plan.segments", "needs at least one segment")
    for i, seg in enumerate(scenario.plan.segments):
        p = f"plan.segments[{i}]"
        c.length(f"{p}.to", seg.to, 3)
        c.positive(f"{p}.duration", seg.duration)
        if seg.duration < MIN_SEGMENT_DURATION_S:
            c.fail(f"{p}.duration", f"must be at least {_fmt(MIN_SEGMENT_DURATION_S)} s, got {_fmt(seg.duration)}")
        c.length(f"{p}.force", seg.force, 3)
        c.force_target(f"{p}.force", seg.force)
        if seg.circle_center is not None:
            c.length(f"{p}.circle_center", seg.circle_center, 3)

    for i, ec in enumerate(scenario.expected_contacts):
        p = f"expected_contacts[{i}]"
        c.name(f"{p}.name", ec.name)
        c.choice(f"{p}.kind", ec.kind, CONTACT_KINDS, "contact kind")
        c.length(f"{p}.position", ec.position, 3)
        c.positive_vec(f"{p}.std", ec.std, 3)

    _check_controller(c, scenario.controller)
    _check_mode_detection(c, scenario.mode_detection)
    _check_contact_handling(c, scenario.contact_handling)
    for name in ("max_tracking_error_rms_m", "max_force_error_rms_N"):
        if getattr(scenario.success, name) is not None:
            c.positive(f"success.{name}", getattr(scenario.success, name))


def _check_safety(c: _Checker, safety: SafetyLimits) -> None:
    """Every limit of `robot.safety` (core.safety.SafetyLimits) positive (finite: `validate`'s
    first check), the external torque limit one per joint: a limit of 0 or less would stop
    every run at its first tick or never let the guard act."""
    for f in dataclasses.fields(SafetyLimits):
        path, value = f"robot.safety.{f.name}", getattr(safety, f.name)
        if isinstance(value, (list, tuple)):
            c.positive_vec(path, value, 7)             # one per iiwa joint
        else:
            c.positive(path, value)


def _check_controller(c: _Checker, ctrl: Controller) -> None:
    """The law (a registered kind), each law section given (its params' own `check`, whatever kind
    --controller picks), then the fields every law shares."""
    c.choice("controller.kind", ctrl.kind, law_kinds(), "controller kind")
    for kind, params in ctrl.laws.items():
        c.choice(f"controller.{kind}", kind, law_kinds(), "controller kind")
        if not isinstance(params, law_spec(kind).params):
            c.fail(f"controller.{kind}", f"expected {law_spec(kind).params.__name__}, got {type(params).__name__}")
        if hasattr(params, "check"):
            params.check(_LawCheck(c, ctrl, kind))
    c.stiffness("controller.stiffness_free", ctrl.stiffness_free)
    c.stiffness("controller.stiffness_max", ctrl.stiffness_max)
    c.positive("controller.damping_ratio", ctrl.damping_ratio)
    c.nonnegative("controller.force_p_gain", ctrl.force_p_gain)
    c.nonnegative("controller.force_i_gain", ctrl.force_i_gain)
    c.nonnegative("controller.force_integral_limit_N", ctrl.force_integral_limit_N)
    c.nonnegative("controller.nullspace_stiffness", ctrl.nullspace_stiffness)
    c.nonnegative("controller.nullspace_damping", ctrl.nullspace_damping)
    c.within("controller.control_rate_hz", ctrl.control_rate_hz, CONTROL_RATE_RANGE_HZ, "Hz")
    c.positive("controller.desired_impact_force_N", ctrl.desired_impact_force_N)
    c.force_target("controller.desired_impact_force_N", [ctrl.desired_impact_force_N])
    c.nonnegative("controller.force_damping_N_s_m", ctrl.force_damping_N_s_m)


def _check_mode_detection(c: _Checker, md: ModeDetection) -> None:
    for name in ("threshold", "jump_threshold_N", "error_threshold_N", "drift_threshold", "settle_range",
                 "settle_travel_m", "tool_length_m", "min_normal_force_N", "smoothing_s", "max_travel_m"):
        c.positive(f"mode_detection.{name}", getattr(md, name))
    c.nonnegative("mode_detection.early_travel_m", md.early_travel_m)
    c.nonnegative("mode_detection.holdoff_s", md.holdoff_s)
    if not 0.5 < md.confidence_threshold <= 1.0:
        c.fail("mode_detection.confidence_threshold", f"must be in (0.5, 1], got {md.confidence_threshold}")
    if md.batch_size < 20:
        c.fail("mode_detection.batch_size", f"must be >= 20, got {md.batch_size}")


def _check_contact_handling(c: _Checker, ch: ContactHandling) -> None:
    if ch.desired_impact_force_N is not None:
        c.positive("contact_handling.desired_impact_force_N", ch.desired_impact_force_N)
        c.force_target("contact_handling.desired_impact_force_N", [ch.desired_impact_force_N])
    for name in ("region_n_std", "blend_time_s", "initial_approach_speed_m_s", "min_approach_speed_m_s",
                 "velocity_learning_rate", "measurement_std_m", "discovery_std_m", "collision_force_threshold_N"):
        c.positive(f"contact_handling.{name}", getattr(ch, name))
    c.nonnegative("contact_handling.process_std_m", ch.process_std_m)
    c.nonnegative("contact_handling.moved_gate_m", ch.moved_gate_m)
    c.stiffness("contact_handling.collision_stiffness", ch.collision_stiffness)
    if not 0.0 < ch.collision_velocity_loss < 1.0:
        c.fail("contact_handling.collision_velocity_loss", f"must be in (0, 1), got {ch.collision_velocity_loss}")


# --------------------------------------------------------------------------
# Rules across fields
# --------------------------------------------------------------------------


def _check_across_fields(c: _Checker, scenario: Scenario) -> None:
    _check_table_top(c, scenario)

    seen: dict[str, str] = {}       # surfaces and obstacles share one namespace
    for kind, items in (("surfaces", scenario.surfaces), ("obstacles", scenario.obstacles)):
        for i, item in enumerate(items):
            p = f"{kind}[{i}]"
            if item.name in seen:
                c.fail(f"{p}.name", f"duplicate name '{item.name}' (also {seen[item.name]})")
            seen[item.name] = p

    ff = scenario.force_field
    if ff is not None and ff.kind == "springs" and not ff.springs:
        c.fail("force_field.springs", "kind 'springs' needs at least one spring")

    previous = scenario.plan.start
    for i, seg in enumerate(scenario.plan.segments):
        if seg.circle_center is not None:
            problem = _arc_problem(previous, seg)
            if problem:
                c.fail(f"plan.segments[{i}].circle_center", problem)
        previous = seg.to
    _check_plan_motion(c, scenario)

    n_segments = len(scenario.plan.segments)
    for i, ec in enumerate(scenario.expected_contacts):
        if ec.segment is not None and not 0 <= ec.segment < n_segments:
            c.fail(f"expected_contacts[{i}].segment",
                   f"must index a plan segment (0..{n_segments - 1}), got {ec.segment}")

    ctrl = scenario.controller
    for i, (k_free, k_max) in enumerate(zip(ctrl.stiffness_free, ctrl.stiffness_max)):
        if k_free > k_max:
            c.fail(
                f"controller.stiffness_free[{i}]",
                f"exceeds stiffness_max[{i}] ({_fmt(k_free)} > {_fmt(k_max)})",
            )
    period = 1.0 / ctrl.control_rate_hz
    steps = round(period / scenario.time_step)
    if steps < 1 or abs(period - steps * scenario.time_step) > _TOLERANCE:
        c.fail(
            "controller.control_rate_hz",
            f"the control period 1/{_fmt(ctrl.control_rate_hz)} s must be an integer"
            f" multiple of time_step ({_fmt(scenario.time_step)} s)",
        )

    ch = scenario.contact_handling
    onset = CollisionParams.onset_force_N
    if ch.collision_force_threshold_N <= onset:
        c.fail("contact_handling.collision_force_threshold_N",
               f"must be above the collision onset force {onset:g} N, got {ch.collision_force_threshold_N}")
    if ch.min_approach_speed_m_s > ch.initial_approach_speed_m_s:
        c.fail("contact_handling.min_approach_speed_m_s",
               f"{ch.min_approach_speed_m_s} is above initial_approach_speed_m_s {ch.initial_approach_speed_m_s}")


def _check_plan_motion(c: _Checker, scenario: Scenario) -> None:
    """Each segment's peak speed and acceleration plausible, and no force target on an axis the
    segment moves along (force control there would silently replace the motion)."""
    plan = TaskPlan.from_scenario(scenario.plan)
    for i, seg in enumerate(scenario.plan.segments):
        p = f"plan.segments[{i}]"
        speed, acceleration = plan.segment_peaks(i)
        if speed > MAX_TOOL_SPEED_M_S:
            c.fail(f"{p}.duration", f"{_fmt(seg.duration)} s moves the tool at up to {speed:.3g} m/s, above the "
                                    f"plausible {_fmt(MAX_TOOL_SPEED_M_S)} m/s")
        if acceleration > MAX_TOOL_ACCELERATION_M_S2:
            c.fail(f"{p}.duration", f"{_fmt(seg.duration)} s accelerates the tool at up to {acceleration:.3g} m/s², "
                                    f"above the plausible {_fmt(MAX_TOOL_ACCELERATION_M_S2)} m/s²")
        travel = plan.segment_travel(i)
        for axis in np.flatnonzero(np.asarray(seg.force) != 0):
            if travel[axis] > MAX_FORCE_AXIS_TRAVEL_M:
                c.fail(f"{p}.force[{axis}]",
                       f"force-controls {'xyz'[axis]}, along which the segment moves {100 * travel[axis]:.3g} cm: "
                       f"force control would replace that motion (give 0, or move along other axes)")


def _check_table_top(c: _Checker, scenario: Scenario) -> None:
    """Every surface patch inside the table top, none overlapping another."""
    table = scenario.table
    x_lo, x_hi = table.center[0] - table.size[0] / 2, table.center[0] + table.size[0] / 2
    y_lo, y_hi = table.center[1] - table.size[1] / 2, table.center[1] + table.size[1] / 2
    rects: list[tuple[float, float, float, float]] = []
    for i, s in enumerate(scenario.surfaces):
        p = f"surfaces[{i}]"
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


def _check_faults(c, faults, time_step: float) -> None:
    for name in ("force_bias_N", "torque_bias_Nm", "force_drift_N_s"):
        c.length(f"faults.{name}", getattr(faults, name), 3)
    for kind, windows in (("noise_bursts", faults.noise_bursts), ("stale", faults.stale)):
        for i, w in enumerate(windows):
            c.nonnegative(f"faults.{kind}[{i}].start_s", w.start_s)
            c.nonnegative(f"faults.{kind}[{i}].duration_s", w.duration_s)
    for i, b in enumerate(faults.noise_bursts):
        c.nonnegative(f"faults.noise_bursts[{i}].force_std_N", b.force_std_N)
        c.nonnegative(f"faults.noise_bursts[{i}].torque_std_Nm", b.torque_std_Nm)
    if faults.drop_every < 0 or faults.drop_every == 1:
        c.fail("faults.drop_every", f"must be 0 (none) or at least 2 (every n-th sample lost), "
                                    f"got {faults.drop_every}")
    c.nonnegative("faults.delay_s", faults.delay_s)
    if faults.delay_s > 0 and abs(faults.delay_s / time_step - round(faults.delay_s / time_step)) > 1e-6:
        c.fail("faults.delay_s", f"must be a whole number of time steps ({time_step} s), got {faults.delay_s}")
