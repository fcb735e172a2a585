"""A run into a used results folder (a marked run's) with --overwrite, recorded for the replay, then exported
to MCAP: the old results are gone, the recording server said nothing, and every MCAP channel
equals the trial's log.npz. A trial's figures come after its commit, their text plain: one
that cannot be drawn is recorded in the trial's entry, and the trial kept."""
import base64
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from drake_avic.cli import main
from drake_avic.io import plots
from drake_avic.io.mcap_export import read_mcap
from drake_avic.io.results import read_log
from conftest import SHORT_PRESS as SHORT


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    (tmp / "short.yaml").write_text(SHORT)
    out = tmp / "results"
    for leftover in ("trial_1", "trial_2", "trial_3"):           # an earlier run's, with more trials
        (out / leftover).mkdir(parents=True)
        (out / leftover / "log.npz").write_bytes(b"old")
    (out / "summary.json").write_text('{"scenario": "multi_collision"}')
    (out / "contact_learning.png").write_bytes(b"old")
    (out / ".drake-avic").write_text(json.dumps({          # its marker lists what it wrote
        "format": 1, "tool": "drake-avic", "run_id": "earlier", "pid": 1,
        "files": ["summary.json", "contact_learning.png", *(f"trial_{k}/log.npz" for k in (1, 2, 3))]}))
    done = subprocess.run([sys.executable, "-m", "drake_avic.cli", "run", str(tmp / "short.yaml"), "--trials", "1",
                           "--out", str(out), "--overwrite", "--record-html"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return out, done


def test_overwrite_leaves_only_this_runs_results(run):
    out, _ = run
    assert sorted(p.name for p in out.iterdir()) == [
        ".drake-avic", ".drake-avic.lock", "learned_state.json", "replay.html", "summary.json", "trial_1"]
    assert '"short_press"' in (out / "summary.json").read_text()


def test_the_recording_server_is_quiet_and_the_replay_framed(run):
    out, done = run
    assert "Meshcat" not in done.stderr and "listening" not in done.stderr
    # The replay's commands are msgpack blobs in base64; Meshcat's default view sets no camera.
    blobs = [base64.b64decode(b) for b in re.findall(r'base64,([A-Za-z0-9+/=]+)"', (out / "replay.html").read_text())]
    assert any(b"/Cameras/default/rotated/<object>" in b and b"position" in b for b in blobs)


def test_export_mcap_equals_the_log_exactly(run, capsys):
    out, _ = run
    assert main(["export", str(out), "--mcap"]) == 0
    assert capsys.readouterr().out.split() == [str(out / "trial_1" / "log.mcap")]
    log, back = read_log(out / "trial_1" / "log.npz"), read_mcap(out / "trial_1" / "log.mcap")
    assert set(back) == set(log) and len(log) > 12
    assert np.abs(back["t"] - log["t"]).max() < 1e-9           # nanosecond log times
    for name in set(log) - {"t"}:
        expected = log[name].astype(np.float64).reshape(len(log["t"]), -1)
        assert np.array_equal(back[name], expected), name


def test_a_name_that_is_not_mathtext_is_drawn_as_written(tiny_file, tmp_path):
    # The audit's repro: mathtext raised on this title after the log, and the trial was lost.
    out = tmp_path / "out"
    assert main(["-q", "run", str(tiny_file), "--set", r"name=x$\frac$y", "--out", str(out)]) == 0
    trial = json.loads((out / "summary.json").read_text())["trials"][0]
    assert trial["completed"] and "figure_error" not in trial
    assert json.loads((out / "summary.json").read_text())["scenario"] == r"x$\frac$y"
    assert (out / "trial_1" / "overview.png").stat().st_size > 10_000


def test_a_figure_that_fails_is_recorded_and_the_trial_kept(tiny_file, tmp_path, monkeypatch, capsys):
    def fail(*args, **kwargs):
        raise ValueError("cannot draw this")
    monkeypatch.setattr(plots, "trial_figure", fail)
    out = tmp_path / "out"
    assert main(["-q", "run", str(tiny_file), "--trials", "2", "--out", str(out)]) == 0
    trials = json.loads((out / "summary.json").read_text())["trials"]
    assert [(t["trial"], t["completed"], t["figure_error"]) for t in trials] == [
        (k, True, "overview.png: ValueError: cannot draw this") for k in (1, 2)]
    assert capsys.readouterr().err.splitlines() == [
        f"drake-avic: warning: trial {k}: figure not drawn (overview.png: ValueError: cannot draw this); "
        "the trial is kept" for k in (1, 2)]
    assert not (out / "trial_1" / "overview.png").exists() and (out / "trial_2" / "log.npz").exists()
    assert main(["-q", "run", str(tiny_file), "--trials", "1", "--resume", str(out)]) == 0
