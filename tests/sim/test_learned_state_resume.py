"""A learned_state.json outside its schema is refused by `--resume` before anything runs (issue 36,
item 3): a count above its cap, a number written as a string, a negative count, `"format": true`.
Each is one line naming the file and the field, exit 2, nothing written into the folder; so such a
state never reaches a trial, whose failure would commit it again (and fail every later resume)."""
import json
import shutil

import pytest

from drake_avic import runner
from drake_avic.cli import main
from drake_avic.core.estimators.igmm import IGMMParams, state_layout
from conftest import one_line_error

# The whole framework (AVIC, mode detection, contact handling) on a short task, as
# test_resume_determinism.py's scene: its learned state has every part.
SCENE = """
name: schema_scene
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
_IGMM = state_layout(6, 4, IGMMParams.max_components)


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "scene.yaml"
    path.write_text(SCENE)
    return path


@pytest.fixture(scope="module")
def framework_run(scene_file, tmp_path_factory):
    """A real one-trial run of SCENE, through the CLI."""
    out = tmp_path_factory.mktemp("run") / "out"
    assert main(["run", str(scene_file), "--trials", "1", "--out", str(out), "-q"]) == 0
    return out


@pytest.fixture
def no_build(monkeypatch):
    def build(*args, **kwargs):
        raise AssertionError("the station was built")
    monkeypatch.setattr(runner, "build_closed_loop", build)


def test_the_run_holds_every_part(framework_run):
    state = json.loads((framework_run / "learned_state.json").read_text())
    assert state["controller_state"]["mode_present"][1] == 1.0          # mode 0's forward model
    assert state["controller_state"]["models"][1][_IGMM.slices["n_components"].start] >= 1
    assert state["mode_library"]["mode_count"] >= 1 and state["contact_handling"]["format"] == 2


def _model(part, offset=0):
    """Setting mode 0's IGMM (slot 1) at `part` + offset."""
    index = _IGMM.slices[part].start + offset
    return lambda s, value: s["controller_state"]["models"][1].__setitem__(index, value)


def _key(*keys):
    def set_(s, value):
        for key in keys[:-1]:
            s = s[key]
        s[keys[-1]] = value
    return set_


_MEANS = _IGMM.slices["means"].start
CASES = [
    (_model("n_components"), 13, "controller_state.models[1].n_components: 13 is above the cap 12"),
    (_model("n_components"), 100000, "controller_state.models[1].n_components: 100000 is above the cap 12"),
    (_model("means"), "NaN", f"controller_state.models[1][{_MEANS}]: 'NaN' is a string, not a number"),
    (_model("means"), "1.0", f"controller_state.models[1][{_MEANS}]: '1.0' is a string, not a number"),
    (_model("sp"), -4.0, "controller_state.models[1].sp[0]: -4 is negative"),
    (_model("n_samples_seen"), -58.0, "controller_state.models[1].n_samples_seen: -58 is negative"),
    (_key("format"), True, "format: True is not an integer"),
    (_key("trials_completed"), True, "trials_completed: True is not a non-negative integer"),
    (_key("mode_library", "mode_count"), 17, "mode_library.mode_count: 17 is above the cap 16"),
    (_key("mode_library", "sample_count"), [-60.0], "mode_library.sample_count[0]: -60 is negative"),
    (_key("mode_library", "visits"), ["1.0"], "mode_library.visits[0]: '1.0' is a string, not a number"),
    (_key("contact_handling", "beliefs", "n_updates"), [-1.0] + [0.0] * 7,
     "contact_handling.beliefs.n_updates[0]: -1 is negative"),
    (_key("contact_handling", "beliefs", "n_trials"), ["NaN"],
     "contact_handling.beliefs.n_trials[0]: 'NaN' is a string, not a number"),
    (_key("contact_handling", "format"), True, "contact_handling.format: True is a boolean, not a number"),
]


@pytest.mark.parametrize("edit, value, problem", CASES, ids=[case[2].split(":")[0] for case in CASES])
def test_resume_refuses_a_state_outside_its_schema_before_the_build(framework_run, scene_file, tmp_path,
                                                                   no_build, capsys, edit, value, problem):
    folder = shutil.copytree(framework_run, tmp_path / "copy")
    path = folder / "learned_state.json"
    state = json.loads(path.read_text())
    edit(state, value)
    path.write_text(json.dumps(state))
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert main(["run", str(scene_file), "--trials", "1", "--resume", str(folder)]) == 2
    err = one_line_error(capsys)
    assert f"--resume: {path}: {problem}" in err, err
    assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before     # nothing written


def test_a_state_that_failed_its_trial_before_is_refused_and_stays_as_it_was(framework_run, scene_file, tmp_path,
                                                                            capsys):
    # Before the schema, a mean written as the string "NaN" was read as NaN: trial 2 ran on it and
    # failed ("unusable learned state after the trial"), and the state committed with it held null
    # there, so every later --resume failed. Now the first --resume refuses it, and every later one
    # says the same, the files untouched; the state as the run wrote it resumes.
    folder = shutil.copytree(framework_run, tmp_path / "copy")
    path = folder / "learned_state.json"
    good = path.read_text()
    state = json.loads(good)
    _model("means")(state, "NaN")
    path.write_text(json.dumps(state))
    bad = path.read_bytes()
    for _ in range(2):
        assert main(["run", str(scene_file), "--trials", "1", "--resume", str(folder)]) == 2
        assert "'NaN' is a string, not a number" in one_line_error(capsys)
        assert path.read_bytes() == bad and not (folder / "trial_2").exists()
    path.write_text(good)
    assert main(["run", str(scene_file), "--trials", "1", "--resume", str(folder), "-q"]) == 0
    trials = json.loads((folder / "summary.json").read_text())["trials"]
    assert [(t["trial"], t["completed"]) for t in trials] == [(1, True), (2, True)]
    assert json.loads(path.read_text())["trials_completed"] == 2
