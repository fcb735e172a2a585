"""`drake-avic reproduce h3`: offline long-term prediction against online learning, from its own runs.

Quick in CI, through the shared `reproduce all --quick` of conftest.quick_reproduction;
the full run (`make reproduce`) is marked slow.
"""
import json
import math

import numpy as np
import pytest

from conftest import assert_report_is_its_numbers, experiment_status
from drake_avic.experiments import h3
from drake_avic.experiments.common import markdown_table
from drake_avic.io.results import read_log

FIGURES = ("pb-shahbaz-task.png", "shahbaz-js-1and2.png", "shahbaz-js-3.png", "shahbaz-ts-lt.png",
           "shahbaz-ts-st-compare.png", "h3-friction.png")
JOINT_ROWS = {f"{s}/{m}/{t}" for s in ("single", "range", "high") for m in ("hybrid", "one_gp")
              for t in ("mu0.6", "mu0.9")}
PREDICTORS = {"baseline (hybrid GP)", "baseline (one GP)", "AVIC forward model (online)",
              "AVIC feed-forward W_pred (logged)", "zero-order hold (F_{t+1} = F_t)"}


def _cell(x):
    """How common.markdown_table prints a number."""
    return markdown_table(["x"], [[x]]).splitlines()[-1].strip("| ")


def _check_report(out, numbers):
    report = (out / "h3.md").read_text()
    assert "nan" not in report.lower()
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000, name
        assert f"![]({name})" in report
    assert_report_is_its_numbers(out, h3, numbers)
    # every table row is this run's numbers
    assert set(numbers["joint_long_term"]) == JOINT_ROWS
    for key, r in numbers["joint_long_term"].items():
        assert math.isfinite(r["rms"]) and r["rms"] > 0, key
        assert 0.0 <= r["inside_band"] <= 1.0 and r["mean_band_2sd"] > 0, key
        assert f"| {_cell(1e3 * r['rms'])} | {_cell(1e3 * r['rms_after_wall'])} | {_cell(1e3 * r['final_error'])} |" \
            in report, key
    assert set(numbers["task_long_term"]) == {f"{m}/{t}" for m in ("hybrid", "one_gp") for t in ("mu0.6", "mu0.9")}
    for key, r in numbers["task_long_term"].items():
        assert math.isfinite(r["rms"]) and r["rms"] > 0, key
        assert f"| {_cell(r['rms'])} | {_cell(r['rms_after_wall'])} |" in report, key
    assert set(numbers["one_step"]) == PREDICTORS
    for name, r in numbers["one_step"].items():
        assert math.isfinite(r["rms_N"]) and r["rms_N"] > 0, name
        assert f"| {name} | {_cell(r['rms_N'])} | {_cell(r['rms_after_wall_N'])} |" in report, name
    assert set(numbers["one_step_10ms"]) == PREDICTORS - {"AVIC feed-forward W_pred (logged)"}
    for name, r in numbers["one_step_10ms"].items():
        assert math.isfinite(r["rms_N"]) and r["rms_N"] > 0, name
        assert f"| {name} | {_cell(r['rms_N'])} | {_cell(r['rms_after_wall_N'])} |" in report, name
    for name, r in numbers["timing"].items():
        assert r["fit_time_s"] > 0 and r["n_modes"] >= 1, name
        assert f"| {name} | {r['n_demos']} | {r['n_transitions']} | {r['n_modes']} | {_cell(r['fit_time_s'])} |" \
            in report, name
    assert len(numbers["timing"]) == 10                      # 5 models x (hybrid, one GP)
    for name, ok, detail in h3.targets(numbers) + h3.claims(numbers):
        assert f"{'✅' if ok else '❌'} {name}: {detail}" in report
    c = numbers["contacts"]
    for label, times in c.items():
        assert 0.5 < times["table_s"] < times["wall_s"] < 3.5, (label, times)
    curve = numbers["curve"]
    assert len(curve["cells"]) == 2 * len(curve["frictions"]) * curve["seeds"]
    for f, r in curve["per_friction"].items():
        assert all(math.isfinite(v) for v in r.values()), f
        assert 0.0 <= r["offline_coverage"] <= 1.0, f
        assert f"| {f} | {_cell(1e3 * r['avic_tracking_rms_m'])} | " \
               f"{_cell(1e3 * r['impedance_tracking_rms_m'])} |" in report, f
    predictions = read_log(out / "predictions.npz")
    assert predictions["avic/F_hat"].shape[1] == 3
    assert "joint_single_hybrid/long_term/mu0.9/mean" in predictions


def _check_facts(numbers):
    """What holds in every run, quick or full: real numbers, not the paper's claims."""
    a = numbers["avic"]
    # Our replay of AVIC's forward model is the controller's own (its logged feed-forward).
    assert a["replay_vs_logged_median_N"] < 0.05
    # Its cost per tick and the baseline's fit times are reported in h3.md, not asserted here: wall
    # times on a shared machine are benchmark figures.
    # Fed the measured state, both models stay close to a zero-order hold, at 1 ms and at
    # 10 ms; the hold's error is mostly the few largest changes (impacts, the stop).
    for one in (numbers["one_step"], numbers["one_step_10ms"]):
        hold = one[h3.ONE_STEP_HOLD]["rms_N"]
        for name in (h3.ONE_STEP_BASELINE, h3.ONE_STEP_OURS):
            assert 0.5 * hold < one[name]["rms_N"] < 1.5 * hold, (name, one[name], hold)
    assert numbers["one_step_10ms"][h3.ONE_STEP_HOLD]["rms_N"] > numbers["one_step"][h3.ONE_STEP_HOLD]["rms_N"]
    assert 0.5 < numbers["one_step_hold_error_share_in_largest_changes"] <= 1.0
    # Over wall friction, physics and the controllers: the wall's friction force grows with the
    # friction (Coulomb, 30 N normal), a 400 N/m spring lags the plan by that force over its
    # stiffness, and AVIC's feed-forward cancels most of it.
    rows = numbers["curve"]["per_friction"]
    low, high = rows[min(rows, key=float)], rows[max(rows, key=float)]
    assert high["impedance_friction_force_N"] > low["impedance_friction_force_N"] + 5.0
    for f, r in rows.items():
        lag = r["impedance_friction_force_N"] / h3.MEDIUM_N_M
        assert 0.4 * lag < r["impedance_tracking_rms_m"] < 1.5 * lag, (f, r)
        assert r["avic_tracking_rms_m"] < 0.25 * r["impedance_tracking_rms_m"], (f, r)


def test_reproduce_h3_quick_fills_every_table_from_its_run(quick_reproduction):
    entry = experiment_status(quick_reproduction, "h3")
    out = quick_reproduction / "h3"
    numbers = json.loads((out / "h3.json").read_text())
    assert numbers["quick"] is True
    _check_report(out, numbers)
    _check_facts(numbers)
    assert [t["name"] for t in entry["targets"]] == [name for name, _, _ in h3.targets(numbers)]


def test_avic_rolled_one_tick_is_its_one_step_prediction(quick_reproduction):
    out = quick_reproduction / "h3"
    train, test = h3.avic_dirs(out, h3.QUICK)
    log = read_log(test / "trial_1" / "log.npz")
    state = json.loads((train[-1] / "learned_state.json").read_text())
    scenario = h3.load_scenario(h3.builtin_diagrams()[h3.DIAGRAM])
    one = h3.avic_forward_predictions(log, state, scenario, horizon=1)
    assert np.allclose(one["F_hat_rolled"], one["F_hat"][:-1])
    ten = h3.avic_forward_predictions(log, state, scenario, horizon=10)
    assert ten["F_hat_rolled"].shape == (len(log["t"][10::10]), 3)
    assert np.allclose(ten["F_hat"], one["F_hat"])
    # rolled on, the prediction moves away from the one-tick one where the force changes
    assert np.abs(ten["F_hat_rolled"] - one["F_hat"][:-1:10][:len(ten["F_hat_rolled"])]).max() > 0.1


def test_demonstrations_differ_and_the_test_runs_are_nominal(quick_reproduction):
    out = quick_reproduction / "h3"
    logs = [read_log(h3.demo_dir(out, "medium", h3.SINGLE_FRICTION, i) / "trial_1" / "log.npz")
            for i in range(h3.QUICK.single_demos)]
    starts = np.array([log["tool_pose"][0, :3] for log in logs])
    assert np.ptp(starts[:, :2], axis=0).max() > 0.005        # different starts
    ends = [log["t"][-1] for log in logs]
    assert np.ptp(ends) > 0.05                                  # different segment durations
    test = read_log(h3.test_dir(out, "medium", h3.TEST_FRICTION) / "trial_1" / "log.npz")
    assert np.allclose(test["desired_pose"][0, :3], [0.46, -0.12, 0.245], atol=1e-6)


def test_bad_settings_are_clear_errors():
    with pytest.raises(ValueError, match="controller"):
        h3.controller_overrides("stiff")
    with pytest.raises(ValueError, match="wall friction"):
        h3.run_overrides("medium", 2.5, 0, jitter=False)
    with pytest.raises(ValueError, match="model kind"):
        h3._model("gmm", h3.QUICK)


@pytest.mark.slow
def test_reproduce_h3_full_meets_the_targets(tmp_path):
    out = tmp_path / "h3"
    numbers = h3.run(out)
    _check_report(out, numbers)
    _check_facts(numbers)
    # AVIC's targets over friction; the offline coverage target is reported, met or not: its
    # coverage inside the training range is itself erratic (docs/experiments.md, H3 over friction).
    coverage, *avic = h3.targets(numbers)
    assert "coverage" in coverage[0]
    assert [detail for name, ok, detail in avic if not ok] == []
    # Off its training range the offline long-term error grows with the distance from it.
    curve = numbers["curve"]
    beyond = [curve["per_friction"][f"{f:.1f}"]["offline_rms_N"] for f in curve["frictions"]
              if f > curve["training_range"][1] + 1e-9]
    assert len(beyond) >= 3 and np.all(np.diff(beyond) > 0), beyond
