"""`drake-avic reproduce h2`: the mode-detection experiment, from its own runs (quick through the
shared `reproduce all --quick` of conftest.quick_reproduction)."""
import json

import pytest

from conftest import assert_report_is_its_numbers, experiment_status
from drake_avic.experiments import h2


def _check(out, numbers):
    report = (out / "h2.md").read_text()
    assert "nan" not in report.lower()
    assert (out / "fig_diff_surf_traj_stiff.png").stat().st_size > 10_000
    for label, n in numbers.items():
        if "transitions" in n:
            assert (out / f"fig_diff_surf_mode_switch_{h2._slug(label)}.png").stat().st_size > 10_000
            assert len(n["transitions"]) == 8                         # 4 patch edges, there and back
    assert_report_is_its_numbers(out, h2, numbers)


def test_reproduce_h2_quick_detects_every_transition_and_recognises_revisits(quick_reproduction):
    # `reproduce all --quick` ran h2 quick into quick_reproduction/h2 (shared with the report test)
    experiment_status(quick_reproduction, "h2")
    out = quick_reproduction / "h2"
    numbers = json.loads((out / "h2.json").read_text())
    _check(out, numbers)
    missed = [f"{name}: {detail}" for name, ok, detail in h2.targets(numbers) if not ok]
    assert not missed, missed


@pytest.mark.slow
def test_reproduce_h2_full_meets_the_targets(tmp_path):
    out = tmp_path / "h2"
    numbers = h2.run(out)
    _check(out, numbers)
    missed = [f"{name}: {detail}" for name, ok, detail in h2.targets(numbers) if not ok]
    assert not missed, missed
