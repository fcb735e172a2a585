"""`drake-avic reproduce h4`: contact handling over trials, every table from its own runs (quick in
CI, through the shared `reproduce all --quick` of conftest.quick_reproduction; full in `make reproduce`)."""
import json

import pytest

from conftest import assert_report_is_its_numbers, experiment_status
from drake_avic.experiments import h4


def _check(out, numbers):
    report = (out / "h4.md").read_text()
    assert "nan" not in report.lower() and "not felt" not in report
    for fig in ("fig_expt_all_collisions", "fig_expt_cc_task2_trial_1", "fig_expt_cc_task2_trials_2and3"):
        assert (out / f"{fig}.png").stat().st_size > 10_000
    col = numbers["collisions"]
    assert all(col["completed"]) and col["base_completed"]
    n = len(col["durations_s"])
    for name, c in col["contacts"].items():
        assert [r["trial"] for r in c["trials"]] == list(range(1, n + 1)), name   # felt in every trial
    assert len(col["base_impacts_N"]) == 3                   # all three felt at nominal speed too
    assert all(t["completed"] for t in numbers["impactless"]["trials"])
    assert_report_is_its_numbers(out, h4, numbers)


def test_reproduce_h4_quick_learns_the_contacts_and_shortens_the_task(quick_reproduction):
    experiment_status(quick_reproduction, "h4")
    out = quick_reproduction / "h4"
    numbers = json.loads((out / "h4.json").read_text())
    _check(out, numbers)
    met = {name: ok for name, ok, _ in h4.targets(numbers)}
    assert met["contact error ≤ 5 mm and std ≤ 10 mm for all three contacts after trial 3"]
    assert met["peak impact force with anticipation ≤ ½ the base controller's at nominal speed"]
    assert met["impactless: trial 1 discovers every surface change, the last trial anticipates each"]
    assert met["impactless: peak acceleration at the surface changes in trial 2 ≤ ½ trial 1"]
    d = numbers["collisions"]["durations_s"]
    assert d[-1] < 0.64 * d[0]


@pytest.mark.slow
def test_reproduce_h4_full_meets_the_targets(tmp_path):
    out = tmp_path / "h4"
    numbers = h4.run(out)
    _check(out, numbers)
    missed = [f"{name}: {detail}" for name, ok, detail in h4.targets(numbers) if not ok]
    assert not missed, missed
