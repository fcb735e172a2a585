"""The `drake-avic` command's answers that need no simulation: --help without Drake, "did you
mean" for a misspelled diagram or controller, `list`, and the refusals of --out."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from drake_avic.cli import _description, main
from drake_avic.io.resources import builtin_diagrams
from conftest import one_line_error

SCENARIO = "sliding_surfaces"


def test_help_loads_no_drake():
    code = ("import sys\nfrom drake_avic.cli import main\n"
            "try:\n    main(['run', '--help'])\nexcept SystemExit as e:\n    assert e.code == 0\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'pydrake', 'matplotlib', 'sklearn', 'yaml'}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "--overwrite" in out and "--meshcat-port" in out
    assert out.strip().splitlines()[-1] == "[]"


def test_a_misspelled_diagram_gets_did_you_mean_and_the_builtins(capsys):
    assert main(["run", "sliding_surface"]) == 2
    err = one_line_error(capsys)
    assert "sliding_surface: no such file or built-in diagram; did you mean sliding_surfaces?" in err
    assert all(name in err for name in builtin_diagrams())


def test_a_misspelled_controller_gets_did_you_mean_and_the_kinds(capsys, tmp_path):
    assert main(["run", SCENARIO, "--controller", "avc", "--out", str(tmp_path / "o")]) == 2
    err = one_line_error(capsys)
    assert "--controller avc: unknown; did you mean avic? kinds: impedance, avic," in err
    assert not (tmp_path / "o").exists()


def test_list_gives_one_clean_sentence_per_diagram(capsys):
    for name, path in builtin_diagrams().items():
        text = _description(path)
        assert text[0].isupper() and text.endswith("."), (name, text)
        assert "fig:" not in text and "tab:" not in text and "sec:" not in text, (name, text)
        assert ". " not in text[:-1].replace("e.g. ", ""), (name, text)      # one sentence
    assert _description(builtin_diagrams()["multi_collision"]).startswith(
        "The paper's multi-collision task: move down to the table")
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert [ln.split()[0] for ln in out.splitlines() if ln and not ln[0].isspace()][:-1] == list(builtin_diagrams())
    assert "controller kinds (--controller): impedance avic" in out


def _results_folder(path: Path) -> Path:
    """A run's folder as this version marks it (.drake-avic lists what the run wrote)."""
    (path / "trial_1").mkdir(parents=True)
    (path / "summary.json").write_text("{}")
    (path / ".drake-avic").write_text(json.dumps({"format": 1, "tool": "drake-avic", "run_id": "x", "pid": 1,
                                                  "files": ["summary.json"]}))
    return path


def test_a_non_empty_out_is_refused_without_overwrite(capsys, tmp_path):
    out = _results_folder(tmp_path / "res")
    assert main(["run", SCENARIO, "--out", str(out)]) == 2
    assert f"--out {out}: not empty; give --overwrite to replace it, or --resume {out}" in one_line_error(capsys)
    assert sorted(p.name for p in out.iterdir()) == [".drake-avic", "summary.json", "trial_1"]


@pytest.mark.parametrize("argv, option", [
    (["run", SCENARIO, "--out", ""], "--out"), (["run", SCENARIO, "--resume", " "], "--resume"),
    (["sweep", SCENARIO, "--out", ""], "--out"), (["sweep", "--resume", ""], "--resume"),
    (["reproduce", "h1", "--out", ""], "--out"), (["export", "", "--mcap"], "RUN_DIR"), (["plot", ""], "SWEEP_DIR"),
])
def test_an_empty_folder_argument_is_refused_not_read_as_the_current_folder(capsys, tmp_path, monkeypatch,
                                                                            argv, option):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert f"{option}: empty; give a folder" in one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []


def test_overwrite_refuses_a_folder_that_is_not_ours(capsys, tmp_path):
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "chapter1.tex").write_text("keep me")
    assert main(["run", SCENARIO, "--out", str(out), "--overwrite"]) == 2
    assert "--overwrite clears only a results folder of ours (one with a .drake-avic marker)" in one_line_error(capsys)
    assert (out / "chapter1.tex").read_text() == "keep me"


@pytest.mark.parametrize("where", [".", "..", "~"])
def test_overwrite_refuses_the_current_folder_its_parents_and_home(capsys, tmp_path, monkeypatch, where):
    work = _results_folder(tmp_path / "a" / "b")
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(tmp_path / "a"))
    out = str(Path(where).expanduser())
    assert main(["run", SCENARIO, "--out", out, "--overwrite"]) == 2
    assert "--overwrite will not clear" in one_line_error(capsys)
    assert (work / "summary.json").exists()


def test_overwrite_with_resume_is_bad_input(capsys, tmp_path):
    assert main(["run", SCENARIO, "--resume", str(tmp_path), "--overwrite"]) == 2
    assert "--overwrite and --resume: give one" in one_line_error(capsys)


def test_bad_input_after_overwrite_leaves_the_folder_as_it_was(capsys, tmp_path):
    out = _results_folder(tmp_path / "res")
    assert main(["run", SCENARIO, "--out", str(out), "--overwrite", "--set", "plan.segments[1].duration=0"]) == 2
    assert "plan.segments[1].duration" in one_line_error(capsys)
    assert sorted(p.name for p in out.iterdir()) == [".drake-avic", "summary.json", "trial_1"]


def test_export_needs_a_format_and_a_run_folder(capsys, tmp_path):
    assert main(["export", str(tmp_path)]) == 2
    assert "give the format to write (--mcap)" in one_line_error(capsys)
    assert main(["export", str(tmp_path / "none"), "--mcap"]) == 2
    assert "no such folder" in one_line_error(capsys)
    assert main(["export", str(tmp_path), "--mcap"]) == 2
    assert "no trial_K/log.npz there" in one_line_error(capsys)
