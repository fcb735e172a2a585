"""A failing trial, a corrupt --resume folder, atomic results: a clear error, nothing lost."""
import json
import math
import os
import shutil

import numpy as np
import pytest

from drake_avic import learned, runner
from drake_avic.core.estimators.igmm import IGMMParams, state_layout
from drake_avic.cli import main
from drake_avic.io.results import read_log
from drake_avic.runner import RunOptions, run_trials
from drake_avic.config import parse_scenario
from drake_avic.station import Station
from drake_avic.systems.wrench_sensor import WrenchSensor
from conftest import TINY_MOVE as TINY, one_line_error

# The audit's repro: the AVIC law's IGMM raised ValueError on a NaN wrench and the run died.
MULTI_SPRING = ["multi_spring", "--set", "plan.segments[0].duration=1.5"]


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
def test_a_corrupt_resume_folder_is_one_line_exit_2(tiny_file, run_copy, no_build, capsys,
                                                    name, content, problem):
    (run_copy / name).write_text(content)
    before = {p: p.read_bytes() for p in run_copy.rglob("*") if p.is_file()}
    assert main(["run", str(tiny_file), "--resume", str(run_copy)]) == 2
    err = one_line_error(capsys)
    assert str(run_copy / name) in err and problem in err
    assert {p: p.read_bytes() for p in run_copy.rglob("*") if p.is_file()} == before


def test_resume_of_a_missing_folder_creates_nothing(tiny_file, tmp_path, no_build, capsys):
    missing = tmp_path / "nope"
    assert main(["run", str(tiny_file), "--resume", str(missing)]) == 2
    assert f"--resume {missing}: no such folder" in capsys.readouterr().err
    assert not missing.exists()


def _stopped_between_the_writes(run_copy):
    """As a run killed (SIGKILL, power) after trial 2's learned_state.json, before its summary.json."""
    summary = json.loads((run_copy / "summary.json").read_text())
    summary["trials"] = summary["trials"][:1]
    (run_copy / "summary.json").write_text(json.dumps(summary))


def test_resume_after_a_stop_between_the_two_writes_continues_from_the_previous_state(tiny_file, run_copy,
                                                                                        capsys):
    _stopped_between_the_writes(run_copy)
    assert json.loads((run_copy / "learned_state.prev.json").read_text())["trials_completed"] == 1
    assert main(["run", str(tiny_file), "--trials", "1", "--resume", str(run_copy)]) == 0
    assert (f"--resume {run_copy}: trial 2 was not committed (the run stopped before writing it to "
            "summary.json); it runs again, from learned_state.prev.json") in capsys.readouterr().err
    assert [t["trial"] for t in json.loads((run_copy / "summary.json").read_text())["trials"]] == [1, 2]
    assert json.loads((run_copy / "learned_state.json").read_text())["trials_completed"] == 2
    assert json.loads((run_copy / "learned_state.prev.json").read_text())["trials_completed"] == 1


def test_resume_after_a_stop_between_the_two_writes_without_the_previous_state_is_refused(
        tiny_file, run_copy, no_build, capsys):
    _stopped_between_the_writes(run_copy)
    (run_copy / "learned_state.prev.json").unlink()
    assert main(["run", str(tiny_file), "--resume", str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert "trials_completed is 2" in err and "holds 1 trials" in err


def _set(path, edit):
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))       # as a tester would: NaN and Infinity as JSON tokens


@pytest.mark.parametrize("edit, problem", [
    (lambda s: s["trials"].__setitem__(1, {}), "trials[1].trial: missing (and 18 more)"),
    (lambda s: s["trials"][1].pop("completed"), "trials[1].completed: missing"),
    (lambda s: s["trials"][1].__setitem__("peak_force_N", "high"),
     "trials[1].peak_force_N: 'high' is not int or float"),
    (lambda s: s["trials"][0].__setitem__("completed", 1), "trials[0].completed: 1 is not bool"),
    (lambda s: s["trials"][0].__setitem__("tracking_error_rms_m", None),
     "trials[0].tracking_error_rms_m: None is not int or float"),
    (lambda s: s["trials"][1].__setitem__("contacts", ["wall"]), "trials[1].contacts[0]: not an object"),
    (lambda s: s["trials"][1].__setitem__("trial", 3), "the trials are numbered [1, 3], not from 1 on"),
    (lambda s: s["trials"].__setitem__(0, "trial 1"), "trials[0]: not an object"),
])
def test_resume_checks_every_summary_entry_before_the_build(tiny_file, run_copy, no_build, capsys,
                                                            edit, problem):
    _set(run_copy / "summary.json", edit)
    assert main(["run", str(tiny_file), "--resume", str(run_copy)]) == 2
    err = one_line_error(capsys)
    assert f"--resume: {run_copy / 'summary.json'}: {problem}" in err


def test_resume_accepts_null_where_the_entry_flags_it_non_finite(tiny_file, run_copy, capsys):
    def flagged(s):
        s["trials"][1].update(peak_jerk_m_s3=None, non_finite=["peak_jerk_m_s3"])
    _set(run_copy / "summary.json", flagged)
    assert main(["run", str(tiny_file), "--trials", "1", "--resume", str(run_copy)]) == 0


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_resume_into_a_read_only_folder_is_refused_before_the_build(tiny_file, run_copy, no_build, capsys):
    run_copy.chmod(0o555)
    try:
        assert main(["run", str(tiny_file), "--resume", str(run_copy)]) == 2
    finally:
        run_copy.chmod(0o755)
    assert f"--resume {run_copy}: cannot write in it (Permission denied)" in capsys.readouterr().err


@pytest.fixture(scope="module")
def avic_run(tmp_path_factory):
    """A real two-trial AVIC run of TINY: its learned state holds a forward model (mixture) of mode 0."""
    out = tmp_path_factory.mktemp("avic") / "out"
    run_trials(parse_scenario(TINY, "<test>"), out, RunOptions(trials=2, controller_kind="avic", progress=False))
    return out


_IGMM = state_layout(6, 4, IGMMParams.max_components)


def _model_0(state, part: str, offset: int, value):
    state["controller_state"]["models"][1][_IGMM.slices[part].start + offset] = value   # slot 1: mode 0


@pytest.mark.parametrize("edit, problem", [
    (lambda s: _model_0(s, "means", 0, math.nan), f"controller_state.models[1][{_IGMM.slices['means'].start}] is NaN"),
    (lambda s: _model_0(s, "covariances", 0, math.inf), "is inf"),
    (lambda s: _model_0(s, "weights", 0, -0.5), "controller_state: mode 0's forward model: mixture weights [-0.5"),
    (lambda s: s.__setitem__("scenario", "multi_collision"),
     "learned_state.json holds scenario 'multi_collision', not 'tiny_move'"),
])
def test_resume_refuses_a_poisoned_learned_state_before_the_build(avic_run, tmp_path, no_build, capsys,
                                                                  edit, problem, tiny_file):
    folder = shutil.copytree(avic_run, tmp_path / "copy")
    _set(folder / "learned_state.json", edit)
    assert main(["run", str(tiny_file), "--controller", "avic", "--resume", str(folder)]) == 2
    err = one_line_error(capsys)
    assert problem in err


def test_a_non_finite_learned_state_is_never_written(avic_run, tmp_path, monkeypatch, tiny_file):
    read, calls = learned.read, []

    def poisoned(systems, context):           # trial 2's forward model learns a NaN
        out = read(systems, context)
        calls.append(1)
        if len(calls) == 2:
            controller = systems["controller_state"]
            models = controller.law.LEARNED.view(out.parts["controller_state"]["learned"], "models")   # a view
            models[1, _IGMM.slices["means"].start] = np.nan
        return out
    monkeypatch.setattr(learned, "read", poisoned)
    out = tmp_path / "out"
    assert main(["run", str(tiny_file), "--controller", "avic", "--trials", "3", "--out", str(out)]) == 1
    trials = json.loads((out / "summary.json").read_text())["trials"]
    assert [(t["trial"], t["completed"]) for t in trials] == [(1, True), (2, False)]
    assert trials[1]["failure"].startswith("unusable learned state after the trial (controller_state.models[1][")
    assert trials[1]["failure"].endswith("] is NaN); the one before it kept")
    state, prev = (json.loads((out / name).read_text()) for name in ("learned_state.json", "learned_state.prev.json"))
    assert state["trials_completed"] == 2 and prev["trials_completed"] == 1
    assert state["controller_state"] == prev["controller_state"]        # trial 1's, kept
    monkeypatch.undo()          # the next trial starts from trial 1's state, and completes
    assert main(["run", str(tiny_file), "--controller", "avic", "--trials", "1", "--resume", str(out)]) == 1
    assert [t["completed"] for t in json.loads((out / "summary.json").read_text())["trials"]] == [True, False, True]


def test_resume_warns_about_changed_scenario_fields(tiny_file, run_copy, capsys):
    assert main(["run", str(tiny_file), "--trials", "1", "--resume", str(run_copy)]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["run", str(tiny_file), "--trials", "1", "--resume", str(run_copy),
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
