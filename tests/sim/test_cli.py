"""The `drake-avic` command and the results contract, end to end."""
import json
import subprocess
import sys

import numpy as np
import pytest

from drake_avic.cli import main
from drake_avic.io.results import contract_problems, read_log
from conftest import SHORT_PRESS as SHORT


def test_run_writes_the_complete_results_contract(short_file, tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(short_file), "--trials", "2", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "short_press" and summary["controller"] == "impedance"
    assert summary["nominal_duration_s"] == pytest.approx(2.0)
    assert summary["package_version"] and summary["drake_version"]
    assert [t["trial"] for t in summary["trials"]] == [1, 2]
    assert contract_problems(summary) == []
    for t in summary["trials"]:
        assert t["completed"] and t["succeeded"] and t["failed_criteria"] == []
        assert t["modes"] == [] and t["contacts"] == []
        assert 0 < t["force_error_rms_N"] < 2.0                   # the 8 N slide
        assert 0 < t["tracking_error_rms_m"] < 0.01
        assert t["stiffness_mean_N_m"] == pytest.approx(2000.0)
        assert 5.0 < t["peak_force_N"] < 200.0
        assert t["real_time_factor"] > 0
    log = read_log(out / "trial_1" / "log.npz")
    assert log["t"][-1] == pytest.approx(2.5, abs=2e-3)
    assert log["tool_pose"].shape == (len(log["t"]), 6)
    assert np.isfinite(log["measured_force"]).all()
    assert (out / "trial_2" / "overview.png").stat().st_size > 10_000
    state = json.loads((out / "learned_state.json").read_text())
    assert state["trials_completed"] == 2
    # Deterministic: the two trials of a constant-gain law are the same.
    assert summary["trials"][0]["peak_force_N"] == pytest.approx(summary["trials"][1]["peak_force_N"])


def test_resume_continues_the_trial_numbering(short_file, tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(short_file), "--trials", "1", "--out", str(out)]) == 0
    assert main(["run", str(short_file), "--trials", "1", "--resume", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [t["trial"] for t in summary["trials"]] == [1, 2]


def test_resume_of_another_scenario_is_bad_input(short_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(short_file), "--trials", "1", "--out", str(out)]) == 0
    other = tmp_path / "other.yaml"
    other.write_text(SHORT.replace("short_press", "other"))
    assert main(["run", str(other), "--resume", str(out)]) == 2
    assert "short_press" in capsys.readouterr().err


def test_a_failing_trial_is_recorded_and_earlier_results_stay(tmp_path):
    # A force target with nothing to push against (100 N along x, no surface there): force
    # control drives the tool away until it is beyond the divergence bound, and the trial fails.
    text = SHORT.replace("duration: 1.0, force: [0, 0, -8]", "duration: 3.0, force: [100, 0, -8]")
    path = tmp_path / "fast.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(path), "--trials", "2", "--out", str(out)]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["trials"]) == 1
    trial = summary["trials"][0]
    assert trial["completed"] is False and "diverged" in trial["failure"]
    assert (out / "trial_1" / "log.npz").exists()


@pytest.mark.parametrize("override, field", [
    ("surfaces[0].friction=2.5", "surfaces[0].friction"),
    ("plan.segments[1].duration=0", "plan.segments[1].duration"),
    ("plan.segments[1].to=[1.6, 0, 0.22]", "plan.segments[1].to"),
    ("tool.sise=[0.1, 0.1, 0.1]", "tool.sise"),
])
def test_bad_input_is_one_line_exit_2(short_file, tmp_path, capsys, override, field):
    code = main(["run", str(short_file), "--set", override, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and field in err and "Traceback" not in err
    assert not (tmp_path / "o" / "summary.json").exists()


def test_unreachable_start_names_the_file_and_field(tmp_path, capsys):
    path = tmp_path / "far.yaml"
    path.write_text(SHORT.replace("start: [0.55, -0.03, 0.27]", "start: [0.1, 0.0, 1.1]")
                    .replace("0.218], duration: 1.0}", "0.218], duration: 4.0}"))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "far.yaml" in err and "plan.start" in err


def test_console_script_lists_the_builtin_diagrams():
    out = subprocess.run([sys.executable, "-m", "drake_avic.cli", "list"], capture_output=True,
                         text=True, check=True).stdout
    for name in ("sliding_surfaces", "multi_collision", "impactless"):
        assert name in out


@pytest.mark.parametrize("where", ["afile", "afile/sub/deeper"])
def test_a_bad_out_folder_is_one_line_exit_2(short_file, tmp_path, capsys, where):
    (tmp_path / "afile").write_text("not a folder")
    out = tmp_path / where
    assert main(["run", str(short_file), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert f"--out {out}: {tmp_path / 'afile'} exists and is not a folder" in err


def test_bad_input_leaves_no_out_folder(short_file, tmp_path, capsys):
    out = tmp_path / "new" / "results"
    code = main(["run", str(short_file), "--out", str(out), "--controller", "fixed_gmm",
                 "--set", f"controller.fixed_gmm_log={short_file}"])       # a YAML file, not a log
    assert code == 2
    assert "controller.fixed_gmm_log" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def test_out_together_with_resume_is_bad_input(short_file, tmp_path, capsys):
    other = tmp_path / "other"
    assert main(["run", str(short_file), "--resume", str(tmp_path), "--out", str(other)]) == 2
    assert "--out and --resume" in capsys.readouterr().err
    assert not other.exists()
