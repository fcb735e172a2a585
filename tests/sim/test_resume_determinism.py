"""A run's learned state is its Contexts' state: three trials in one process equal one trial
plus two `--resume` runs in separate processes, bit for bit (issue 11, "Done when")."""
from __future__ import annotations

import json
import subprocess
import sys

# The whole framework (AVIC, mode detection, contact handling) on a short task: down onto the
# table, then along it into a wall, from a wrong guess of where the wall is.
SCENE = """
name: resume_scene
sensor: {force_noise_std: 0.2}
table: {center: [0.6, 0.0, 0.1], size: [0.8, 1.2, 0.2], friction: 0.3}
obstacles:
  - {name: wall, center: [0.5, 0.22, 0.215], size: [0.3, 0.04, 0.03], friction: 0.3}
plan:
  start: [0.5, 0.0, 0.228]
  segments:
    - {to: [0.5, 0.175, 0.228], duration: 2.0}
expected_contacts:
  - {name: wall, kind: collision, position: [0.5, 0.12, 0.228], std: [0.05, 0.05, 0.05], segment: 0}
controller: {kind: avic}
mode_detection: {enabled: true}
contact_handling: {enabled: true}
"""
TIMINGS = ("wall_time_s", "real_time_factor")


def _run(*args: str) -> None:
    done = subprocess.run([sys.executable, "-m", "drake_avic.cli", "run", *args],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def _results(folder) -> tuple[dict, dict]:
    summary = json.loads((folder / "summary.json").read_text())
    for trial in summary["trials"]:
        for key in TIMINGS:
            trial.pop(key)
    return summary, json.loads((folder / "learned_state.json").read_text())


def test_three_trials_equal_one_trial_and_two_resumes_in_other_processes(tmp_path):
    scene = tmp_path / "scene.yaml"
    scene.write_text(SCENE)
    at_once, resumed = tmp_path / "at_once", tmp_path / "resumed"
    _run(str(scene), "--trials", "3", "--out", str(at_once))
    _run(str(scene), "--trials", "1", "--out", str(resumed))
    for _ in range(2):
        _run(str(scene), "--trials", "1", "--resume", str(resumed))
    summary, state = _results(at_once)
    assert [t["trial"] for t in summary["trials"]] == [1, 2, 3] and all(t["completed"] for t in summary["trials"])
    assert summary["trials"][2]["contacts"][0]["name"] == "wall"          # it learned the wall in between
    assert state["format"] == 2 and state["trials_completed"] == 3
    assert _results(resumed) == (summary, state)
