"""H3 over wall friction (no simulation): the sweep it plans, and the wall slide it measures."""
from __future__ import annotations

import numpy as np
import pytest

from drake_avic.config import parse_scenario
from drake_avic.experiments import h3, h3_curve
from drake_avic.io.resources import builtin_diagrams

PATH = builtin_diagrams()[h3.DIAGRAM]


def test_the_curve_is_one_sweep_of_both_controllers_over_friction_and_seeds():
    spec = h3_curve.plan(PATH.read_text(), str(PATH), h3_curve.FULL, ["sensor.force_noise_std=0.05"],
                         h3.controller_overrides("medium"))
    assert len(spec.cells) == 12 * 3 * 2
    assert len({c["id"] for c in spec.cells}) == len(spec.cells)
    assert {c["controller"] for c in spec.cells} == {"avic", "impedance"}
    for cell in spec.cells:
        scenario = parse_scenario(spec.scenario_text, spec.source, cell["overrides"])
        assert scenario.obstacles[0].friction == pytest.approx(float(cell["values"][h3_curve.FRICTION_FIELD]))
        assert scenario.sensor.force_noise_std == pytest.approx(0.05)
        assert scenario.seed == cell["seed"]
        # only the constant-stiffness cells carry H3's 400 N/m; AVIC keeps its own bounds
        expected = h3.MEDIUM_N_M if cell["controller"] == "impedance" else 2000.0
        assert scenario.controller.stiffness_max[0] == pytest.approx(expected)
    frictions = sorted({float(c["values"][h3_curve.FRICTION_FIELD]) for c in spec.cells})
    assert frictions == pytest.approx(np.arange(1, 13) / 10)
    assert len(h3_curve.constant_stiffness_runs("d", spec)) == 12 * 3


def _slide_log(lag_m: float) -> dict:
    """A wall slide of 1 s along y at 0.1 m/s, x and z force-controlled from t = 0.5 s; the tool
    `lag_m` behind the plan and 2 N short of the 30 N it presses."""
    t = np.arange(0.0, 2.0, 0.001)
    moving = (t >= 0.5) & (t < 1.5)
    desired = np.zeros((len(t), 6))
    desired[:, 1] = np.clip(t - 0.5, 0.0, 1.0) * 0.1
    velocity = np.zeros((len(t), 6))
    velocity[moving, 1] = 0.1
    pose = desired.copy()
    pose[:, 1] -= lag_m
    axes = np.zeros((len(t), 3))
    axes[t >= 0.5] = [1.0, 0.0, 1.0]
    target = np.tile([30.0, 0.0, -10.0], (len(t), 1))
    measured = -target + np.array([2.0, -25.0, 0.0])       # F_applied = −measured
    return {"t": t, "desired_pose": desired, "desired_velocity": velocity, "tool_pose": pose,
            "force_axes": axes, "force_target": target, "measured_force": measured}


def test_the_wall_slide_is_the_motion_along_the_wall_under_force_control():
    m = h3_curve.wall_slide_metrics(_slide_log(0.004))
    assert m["ticks"] == 1000
    assert m["tracking_rms_m"] == pytest.approx(0.004)
    assert m["force_error_rms_N"] == pytest.approx(2.0)
    assert m["friction_force_N"] == pytest.approx(25.0)
    log = _slide_log(0.0)
    log["force_axes"][:] = 0.0
    with pytest.raises(ValueError, match="wall slide"):
        h3_curve.wall_slide_metrics(log)


def _curve(avic_mm: dict[float, float]) -> dict:
    rows = {f"{f:.1f}": {"avic_tracking_rms_m": 1e-3 * v, "impedance_tracking_rms_m": 0.08} for f, v in avic_mm.items()}
    return {"frictions": sorted(avic_mm), "training_range": [0.1, 0.7], "per_friction": rows,
            "offline_coverage_inside": None, "offline_coverage_beyond": None}


def test_the_growth_target_compares_the_top_friction_with_the_training_ranges_median():
    inside = {0.1: 3.0, 0.3: 2.0, 0.5: 2.4, 0.6: 1.6, 0.7: 2.2}             # median 2.2, a dip at 0.6
    growth, versus_constant = h3_curve.targets(_curve({**inside, 1.2: 3.2}))
    assert growth[1] and "ratio 1.45; against 0.6 alone 2.00" in growth[2], growth     # 3.2 <= 1.5 x 2.2
    assert versus_constant[1]
    growth, _ = h3_curve.targets(_curve({**inside, 1.2: 3.4}))
    assert not growth[1] and "3.40 vs 2.20 mm" in growth[2]
    assert h3_curve.targets(_curve(inside)) == []                                # nothing beyond the range
