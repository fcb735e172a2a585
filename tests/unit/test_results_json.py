"""Strict JSON in every results file (`results.write_json`): no NaN or Infinity, which strict
readers refuse; a non-finite number is written as null and its path flagged in "non_finite"."""
import math

from drake_avic.io import results
from conftest import strict_json


def test_write_json_is_strict_and_flags_what_was_not_finite(tmp_path):
    path = results.write_json(tmp_path / "s.json", {
        "scenario": "x", "trials": [{"trial": 1, "peak_force_N": math.inf, "modes": [{"t": math.nan}]}],
        "nominal_duration_s": -math.inf})
    data = strict_json(path)
    assert data["trials"][0]["peak_force_N"] is None and data["trials"][0]["modes"][0]["t"] is None
    assert data["nominal_duration_s"] is None
    assert data["non_finite"] == ["trials[0].peak_force_N", "trials[0].modes[0].t", "nominal_duration_s"]


def test_a_trial_entry_carries_its_own_flag_and_a_finite_one_none():
    entry = results.flag_non_finite({"trial": 2, "tracking_error_rms_m": math.nan, "contacts": []})
    assert entry == {"trial": 2, "tracking_error_rms_m": None, "contacts": [], "non_finite": ["tracking_error_rms_m"]}
    assert "non_finite" not in results.flag_non_finite({"trial": 1, "peak_force_N": 3.0})
