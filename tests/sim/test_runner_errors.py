"""A failing trial, a corrupt --resume folder, atomic results: a clear error, nothing lost."""
import json
import os
import shutil

import numpy as np
import pytest

from drake_avic import runner
from drake_avic.cli import main
from drake_avic.io.results import read_log
from drake_avic.runner import RunOptions, run_trials
from drake_avic.config import parse_scenario
from drake_avic.station import Station
from drake_avic.systems.wrench_sensor import WrenchSensor

TINY = """
name: tiny_move
plan:
  start: [0.55, -0.03, 0.27]
  segments:
    - {to: [0.55, 0.03, 0.27], duration: 0.6}
"""
# The audit's repro: the AVIC law's IGMM raised ValueError on a NaN wrench and the run died.
MULTI_SPRING = ["multi_spring", "--set", "plan.segments[0].duration=1.5"]


@pytest.fixture
def scenario_file(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A real two-trial run of TINY."""
    out = tmp_path_factory.mktemp("run") / "out"
    run_trials(parse_scenario(TINY, "<test>"), out, RunOptions(trials=2, progress=False))
    return out


@pytest.fixture
def run_copy(finished_run, tmp_path):
    return shutil.copytree(finished_run, tmp_path / "copy")


@pytest.fixture
def no_build(monkeypatch):
    """A bad --resume folder is told before the (slow) station build."""
    def build(*args, **kwargs):
        raise AssertionError("the station was built")
    monkeypatch.setattr(runner, "build_closed_loop", build)


def _spoil_trial_2(monkeypatch, spoil):
    """The sensor's contact wrench in trial 2, after t = 0.3 s, goes through spoil."""
    set_initial_state, wrench = Station.set_initial_state, WrenchSensor.contact_wrench

    def recorded(self, root_context, trial=1):
        self.sensor.test_trial = trial
        set_initial_state(self, root_context, trial)

    def spoiled(self, context):
        w = wrench(self, context)
        return spoil(w) if self.test_trial == 2 and context.get_time() > 0.3 else w
    monkeypatch.setattr(Station, "set_initial_state", recorded)
    monkeypatch.setattr(WrenchSensor, "contact_wrench", spoiled)


def _raise_value_error(w):
    raise ValueError("X contains NaN or inf")


def test_any_exception_in_a_trial_is_recorded_and_the_run_stops(monkeypatch, tmp_path):
    _spoil_trial_2(monkeypatch, _raise_value_error)
    out = tmp_path / "out"
    assert main(["run", *MULTI_SPRING, "--trials", "3", "--out", str(out)]) == 1
    trials = json.loads((out / "summary.json").read_text())["trials"]
    assert [(t["trial"], t["completed"]) for t in trials] == [(1, True), (2, False)]
    assert trials[1]["failure"] == "ValueError: X contains NaN or inf (at t = 0.301 s)"
    log = read_log(out / "trial_2" / "log.npz")           # the partial log is kept
    assert 0.29 < log["t"][-1] < 0.31
    assert json.loads((out / "learned_state.json").read_text())["trials_completed"] == 2
    assert not (out / "trial_3").exists()


def test_a_nan_wrench_fails_the_trial_naming_the_sensor_and_time(monkeypatch, tmp_path):
    _spoil_trial_2(monkeypatch, lambda w: np.where(np.arange(6) == 0, np.nan, w))
    out = tmp_path / "out"
    assert main(["run", *MULTI_SPRING, "--trials", "2", "--out", str(out)]) == 1
    trials = json.loads((out / "summary.json").read_text())["trials"]
    assert trials[0]["completed"] and not trials[1]["completed"]
    failure = trials[1]["failure"]
    assert failure.startswith("wrench sensor 'wrench_sensor': non-finite measured wrench [nan, ")
    assert failure.endswith("at t = 0.301 s")
    log = read_log(out / "trial_2" / "log.npz")
    assert np.isfinite(log["measured_force"]).all()      # the NaN never reached the sensor's output


@pytest.mark.parametrize("name, content, problem", [
    ("learned_state.json", "{not json", "not readable JSON"),
    ("learned_state.json", '{"format": 1, "controller_state": ', "not readable JSON"),
    ("learned_state.json", "", "not readable JSON"),
    ("learned_state.json", "[1, 2]", "a JSON list, not an object"),
    ("learned_state.json", '{"format": 1, "controller_state": [1, 2]}', "'controller_state' is a JSON list"),
    ("learned_state.json", '{"format": 9, "controller_state": {}}', "format 9 is not one this version reads (1, 2)"),
    ("summary.json", "{oops", "not readable JSON"),
])
def test_a_corrupt_resume_folder_is_one_line_exit_2(scenario_file, run_copy, no_build, capsys,
                                                    name, content, problem):
    (run_copy / name).write_text(content)
    before = {p: p.read_bytes() for p in run_copy.rglob("*") if p.is_file()}
    assert main(["run", str(scenario_file), "--resume", str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert str(run_copy / name) in err and problem in err
    assert {p: p.read_bytes() for p in run_copy.rglob("*") if p.is_file()} == before


def test_resume_of_a_missing_folder_creates_nothing(scenario_file, tmp_path, no_build, capsys):
    missing = tmp_path / "nope"
    assert main(["run", str(scenario_file), "--resume", str(missing)]) == 2
    assert f"--resume {missing}: no such folder" in capsys.readouterr().err
    assert not missing.exists()


def test_resume_after_a_stop_between_the_two_writes_is_refused(scenario_file, run_copy, no_build, capsys):
    # learned_state.json is written first: a run stopped before summary.json has trial 2 in the
    # learned state only.
    summary = json.loads((run_copy / "summary.json").read_text())
    summary["trials"] = summary["trials"][:1]
    (run_copy / "summary.json").write_text(json.dumps(summary))
    assert main(["run", str(scenario_file), "--resume", str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert "trials_completed is 2" in err and "holds 1 trials" in err


def test_resume_warns_about_changed_scenario_fields(scenario_file, run_copy, capsys):
    assert main(["run", str(scenario_file), "--trials", "1", "--resume", str(run_copy)]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["run", str(scenario_file), "--trials", "1", "--resume", str(run_copy),
                 "--set", "seed=7", "--set", "plan.segments[0].duration=0.5"]) == 0
    err = capsys.readouterr().err
    assert "the scenario differs from the resumed run's in plan.segments[0].duration, seed\n" in err
    trials = json.loads((run_copy / "summary.json").read_text())["trials"]
    assert [t["trial"] for t in trials] == [1, 2, 3, 4] and all(t["completed"] for t in trials)


def test_the_latest_replay_html_is_replaced_atomically(tmp_path, monkeypatch):
    replaced = []
    real_replace = os.replace

    def replace(src, dst):
        replaced.append(os.fspath(dst))
        real_replace(src, dst)
    monkeypatch.setattr(os, "replace", replace)
    out = tmp_path / "out"
    run_trials(parse_scenario(TINY, "<test>"), out, RunOptions(trials=1, record_html=True, progress=False))
    assert str(out / "replay.html") in replaced
    html = (out / "replay.html").read_text()
    assert len(html) > 10_000 and html == (out / "trial_1" / "replay.html").read_text()
