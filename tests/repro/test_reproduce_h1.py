"""`drake-avic reproduce h1`: every table filled from its own run (quick in CI, through the shared
`reproduce all --quick` of conftest.quick_reproduction; full in `make reproduce`)."""
import json
import math

import pytest

from conftest import assert_report_is_its_numbers, experiment_status
from drake_avic.experiments import h1


def _check_report(out, numbers):
    report = (out / "h1.md").read_text()
    assert "nan" not in report.lower()
    for env in h1.ENVIRONMENTS:
        assert (out / f"fig_h1_tracking_{env}.png").stat().st_size > 10_000
        table = numbers["controllers"][env]
        assert set(table) == set(h1.CONTROLLERS)
        for label, row in table.items():
            assert math.isfinite(row["tracking_error_rms_m"]) and row["tracking_error_rms_m"] > 0, label
            assert f"| {label} |" in report
    assert (out / "fig_exp_inc_compare_porridge.png").stat().st_size > 10_000
    assert_report_is_its_numbers(out, h1, numbers)


def test_reproduce_h1_quick_fills_every_table_from_its_run(quick_reproduction):
    # `reproduce all --quick` ran h1 quick into quick_reproduction/h1 (shared with the report test)
    experiment_status(quick_reproduction, "h1")
    out = quick_reproduction / "h1"
    numbers = json.loads((out / "h1.json").read_text())
    _check_report(out, numbers)
    pred = numbers["prediction"]
    # Robust facts even on the short run: the online model beats the fixed one outside
    # its training range, and AVIC beats constant Kfree at a fraction of Kmax.
    assert pred["outside_80_150"]["incremental"] < pred["outside_80_150"]["fixed"]
    for env in h1.ENVIRONMENTS:
        t = numbers["controllers"][env]
        assert t["avic"]["tracking_error_rms_m"] < t["impedance@Kfree"]["tracking_error_rms_m"]
        assert t["avic"]["stiffness_mean_N_m"] < 1000.0


@pytest.mark.slow
def test_reproduce_h1_full_meets_the_targets(tmp_path):
    out = tmp_path / "h1"
    numbers = h1.run(out)
    _check_report(out, numbers)
    missed = [f"{name}: {detail}" for name, ok, detail in h1.targets(numbers) if not ok]
    assert not missed, missed
