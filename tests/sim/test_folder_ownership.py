"""Ownership of folders on real runs (issue 36, item 1, "Data lost"): --overwrite replaces only
what the marked run before wrote, and puts it back when stopped in trial 1; a second run into a
folder a run holds fails at once naming that run's pid, and two runs into one new --out never
mix. Every --out is seeded with the user's files, checked unchanged after."""
from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from drake_avic.cli import main
from drake_avic.io import ownership
from conftest import one_line_error, strict_json

USER_FILES = {"notes.txt": "my notes", "analysis.ipynb": '{"cells": []}', "thesis.tex": "\\chapter{One}",
              "data/raw.csv": "1,2,3\n"}


def seed_user_files(folder: Path) -> None:
    for rel, text in USER_FILES.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text)


def snapshot(folder: Path) -> dict[str, str]:
    """Every file and folder under `folder`, by relative path: a file's hash."""
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(Path(folder).rglob("*"))}

SLOW = ["--set", "plan.segments[0].duration=30"]          # a trial a signal lands in for sure
CLI = [sys.executable, "-m", "drake_avic.cli", "-q", "run"]


def _user_files(folder: Path) -> dict[str, str]:
    return {rel: h for rel, h in snapshot(folder).items() if rel in USER_FILES or rel.startswith("data")
            or rel == "trial_1/mine.txt"}


def _start(*args: str) -> subprocess.Popen:
    """The command in its own process, SIGINT not ignored (a shell's background jobs ignore it)."""
    return subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for(condition, proc: subprocess.Popen, timeout_s: float = 300.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert proc.poll() is None, f"the run ended first: {proc.communicate()}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def _old_run(tiny_file: Path, out: Path, trials: int = 2) -> dict[str, str]:
    """A real marked run, the user's files put beside it (and one in its trial_1/); its snapshot."""
    assert main(["-q", "run", str(tiny_file), "--trials", str(trials), "--out", str(out)]) == 0
    seed_user_files(out)
    (out / "trial_1" / "mine.txt").write_text("a note in a trial folder")
    return snapshot(out)


def test_overwrite_replaces_only_the_marked_runs_files(tiny_file, tmp_path):
    out = tmp_path / "r"
    _old_run(tiny_file, out)
    assert main(["-q", "export", str(out), "--mcap"]) == 0          # written after the run: listed too
    before = snapshot(out)
    old_marker = json.loads((out / ownership.MARKER).read_text())
    assert sorted(old_marker["files"]) == sorted(["summary.json", "learned_state.json", "learned_state.prev.json",
                                                  "trial_1/log.npz", "trial_1/overview.png", "trial_2/log.npz",
                                                  "trial_2/overview.png", "trial_1/log.mcap", "trial_2/log.mcap"])
    assert main(["-q", "run", str(tiny_file), "--trials", "1", "--out", str(out), "--overwrite",
                 "--set", "plan.segments[0].duration=0.8"]) == 0
    after = snapshot(out)
    assert _user_files(out) == {k: v for k, v in before.items() if k in _user_files(out)}
    assert set(_user_files(out)) == {*USER_FILES, "data", "trial_1/mine.txt"}
    assert "trial_2" not in after and ownership.PREVIOUS not in after     # the old run's second trial: gone
    assert after["trial_1/log.npz"] != before["trial_1/log.npz"] and "trial_1/log.mcap" not in after   # none stale
    summary = strict_json(out / "summary.json")
    assert [t["trial"] for t in summary["trials"]] == [1] and summary["nominal_duration_s"] == 0.8
    marker = strict_json(out / ownership.MARKER)
    assert marker["run_id"] != old_marker["run_id"] and "trial_2/log.npz" not in marker["files"]


def test_an_unmarked_old_run_with_the_users_notes_is_refused(tiny_file, tmp_path, capsys):
    out = tmp_path / "r"
    _old_run(tiny_file, out)
    (out / ownership.MARKER).unlink()                 # as a run from before this version left it
    before = snapshot(out)
    assert main(["-q", "run", str(tiny_file), "--trials", "1", "--out", str(out), "--overwrite"]) == 2
    assert "holds results without a .drake-avic marker" in one_line_error(capsys)
    assert snapshot(out) == before
    # Its --resume adopts the old run's files by name and marks them: --overwrite may clear them after.
    assert main(["-q", "run", str(tiny_file), "--trials", "1", "--resume", str(out)]) == 0
    assert "trial_1/log.npz" in strict_json(out / ownership.MARKER)["files"]
    assert _user_files(out) == {k: v for k, v in before.items() if k in _user_files(out)}


def test_overwrite_then_ctrl_c_in_trial_1_keeps_the_old_run(tiny_file, tmp_path):
    out = tmp_path / "r"
    before = _old_run(tiny_file, out)
    proc = _start(str(tiny_file), "--trials", "1", "--out", str(out), "--overwrite", *SLOW)
    _wait_for((out / ownership.PREVIOUS).exists, proc)          # set aside after the build: trial 1 starts
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.splitlines() == [f"drake-avic: error: interrupted in trial 1; nothing kept; the run before in {out} "
                                "is back"]
    assert snapshot(out) == before                    # every file as it was, the marker too
    assert main(["-q", "run", str(tiny_file), "--trials", "1", "--resume", str(out)]) == 0    # and resumable


def test_a_second_run_into_a_held_folder_fails_at_once_naming_the_first(tiny_file, tmp_path):
    out = tmp_path / "new" / "out"
    first = _start(str(tiny_file), "--trials", "1", "--out", str(out), *SLOW)
    _wait_for((out / ownership.MARKER).exists, first)
    seed_user_files(out)
    user = _user_files(out)
    try:
        for args in (["--out", str(out)], ["--out", str(out), "--overwrite"], ["--resume", str(out)]):
            start = time.perf_counter()
            second = subprocess.run([*CLI, str(tiny_file), *args], capture_output=True, text=True, timeout=120)
            wall = time.perf_counter() - start
            print(f"second run {' '.join(args[::2])}: failed in {wall:.2f} s")       # measured, not asserted
            assert second.returncode == 2, second.stderr
            option = args[0]
            assert second.stderr.splitlines() == [
                f"drake-avic: error: {option} {out}: another drake-avic run (pid {first.pid}) is writing into it; "
                "wait for it to end, or give another --out"]
            assert first.poll() is None                # told while the first still runs
    finally:
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=120)
    assert first.returncode == 130, err
    assert _user_files(out) == user                   # the first's files gone, the user's kept
    assert not (out / ownership.MARKER).exists() and not (out / "trial_1").exists()


def test_two_runs_started_together_into_one_new_out_never_mix(tiny_file, tmp_path):
    out = tmp_path / "together"
    a = _start(str(tiny_file), "--trials", "2", "--out", str(out))
    b = _start(str(tiny_file), "--trials", "1", "--out", str(out), "--set", "plan.segments[0].duration=0.8")
    (_, err_a), (_, err_b) = a.communicate(timeout=300), b.communicate(timeout=300)
    codes = sorted([a.returncode, b.returncode])
    assert codes == [0, 2], (err_a, err_b)
    winner, loser_err = (a, err_b) if a.returncode == 0 else (b, err_a)
    assert len(loser_err.splitlines()) == 1 and f"--out {out}: " in loser_err and "Traceback" not in loser_err
    summary = strict_json(out / "summary.json")
    trials = 2 if winner is a else 1
    assert [t["trial"] for t in summary["trials"]] == list(range(1, trials + 1))
    assert summary["nominal_duration_s"] == (0.6 if winner is a else 0.8)
    assert sorted(p.name for p in out.glob("trial_*")) == [f"trial_{k}" for k in range(1, trials + 1)]
    assert strict_json(out / ownership.MARKER)["pid"] == winner.pid


def test_a_run_over_lcm_is_marked_and_overwritten_as_one_in_simulation(tmp_path):
    out = tmp_path / "lcm"
    plan = "plan.segments=[{to: [0.55, -0.38, 0.22], duration: 1.0}, {to: [0.55, -0.38, 0.30], duration: 0.5}]"
    argv = ["-q", "run", "sliding_surfaces", "--robot", "lcm", "--lcm-url", "memq://", "--sim-robot", "--out",
            str(out), "--set", plan]
    assert main(argv) == 0
    assert sorted(strict_json(out / ownership.MARKER)["files"]) == [
        "summary.json", "trial_1/log.npz", "trial_1/overview.png"]
    seed_user_files(out)
    user = _user_files(out)
    assert main([*argv, "--overwrite"]) == 0
    assert _user_files(out) == user and not (out / ownership.PREVIOUS).exists()
    assert strict_json(out / "summary.json")["robot"] == "lcm"


def test_resume_will_not_write_through_a_symlinked_trial_folder(tiny_file, tmp_path, capsys):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "log.npz").write_bytes(b"the user's")
    out = tmp_path / "r"
    assert main(["-q", "run", str(tiny_file), "--trials", "1", "--out", str(out)]) == 0
    (out / "trial_2").symlink_to(victim)              # planted where the next trial would go
    before = snapshot(out)
    assert main(["-q", "run", str(tiny_file), "--trials", "1", "--resume", str(out)]) == 2
    assert f"{out}: not written, as 'trial_2/log.npz' goes through the symlink trial_2" in one_line_error(capsys)
    assert (victim / "log.npz").read_bytes() == b"the user's" and [p.name for p in victim.iterdir()] == ["log.npz"]
    after = snapshot(out)
    assert {k: v for k, v in after.items() if k != ownership.MARKER} == \
        {k: v for k, v in before.items() if k != ownership.MARKER}        # trial 1 kept as it was
