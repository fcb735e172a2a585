"""A run stopped part-way, by Ctrl-C, SIGTERM or an error nobody foresaw: one line saying what
was kept, no traceback, the committed trials intact, nothing half-made left, and `--resume`
continuing from there. The real command, as a subprocess for the signals."""
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drake_avic.cli import main
from drake_avic.io import results
from conftest import one_line_error, strict_json



# Long enough (5.5 s simulated, near real time here) for a signal sent a second in to land mid-trial.
# A trial long enough that a signal sent 1 s into it still finds it under way: at 5 s of plan the
# tiny trial simulated in about 1 s on this machine and trial 2 was sometimes committed first.
SLOW = ["--set", "plan.segments[0].duration=30"]


def _start(tiny_file: Path, out: Path, trials: int) -> subprocess.Popen:
    """`drake-avic -q run` in its own process; Ctrl-C's SIGINT not ignored even if this shell's
    background jobs ignore it (a shell does that for `cmd &`)."""
    return subprocess.Popen(
        [sys.executable, "-m", "drake_avic.cli", "-q", "run", str(tiny_file), "--trials", str(trials),
         "--out", str(out), *SLOW], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for(condition, proc: subprocess.Popen, timeout_s: float = 300.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert proc.poll() is None, f"the run ended first: {proc.communicate()}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.1)


@pytest.mark.parametrize("stop, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_mid_trial_keeps_the_trials_before_and_resume_continues(tiny_file, tmp_path, capsys,
                                                                         stop, code):
    out = tmp_path / "out"
    proc = _start(tiny_file, out, trials=3)
    # Trial 1 committed and its figure drawn: trial 2 is being simulated (a few seconds).
    _wait_for(lambda: (out / "trial_1" / "overview.png").exists(), proc)
    time.sleep(1.0)
    proc.send_signal(stop)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert err.splitlines() == [
        f"drake-avic: error: interrupted in trial 2; trial 1 kept; continue with `--resume {out}`"]
    summary = strict_json(out / "summary.json")
    assert [t["trial"] for t in summary["trials"]] == [1]
    assert strict_json(out / "learned_state.json")["trials_completed"] == 1
    assert not (out / "trial_2").exists()             # the uncommitted trial leaves nothing
    assert main(["run", str(tiny_file), "--trials", "1", "--resume", str(out), *SLOW]) == 0
    assert "warning" not in capsys.readouterr().err
    summary = strict_json(out / "summary.json")
    assert [(t["trial"], t["completed"]) for t in summary["trials"]] == [(1, True), (2, True)]
    assert (out / "trial_2" / "log.npz").exists()


def test_a_signal_in_the_first_trial_leaves_no_folder(tiny_file, tmp_path):
    out = tmp_path / "new" / "out"
    proc = _start(tiny_file, out, trials=1)
    _wait_for(out.exists, proc)           # made after the build, as the trial starts
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.splitlines() == [f"drake-avic: error: interrupted in trial 1; nothing kept ({out} removed)"]
    assert not (tmp_path / "new").exists()


def _failing_second_write(monkeypatch):
    """The disk fills up as the second trial's log is written (an error no check foresees)."""
    calls, write_log = [], results.write_log

    def write(path, log):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return write_log(path, log)
    monkeypatch.setattr(results, "write_log", write)


def test_an_unexpected_error_is_one_line_and_its_traceback_in_error_log(tiny_file, tmp_path, monkeypatch,
                                                                        capsys):
    _failing_second_write(monkeypatch)
    out = tmp_path / "out"
    assert main(["-q", "run", str(tiny_file), "--trials", "3", "--out", str(out)]) == 1
    assert one_line_error(capsys) == (
        f"drake-avic: error: unexpected error: OSError: [Errno 28] No space left on device (in trial 2; trial 1 "
        f"kept; continue with `--resume {out}`); traceback in {out / 'error.log'}")
    log = (out / "error.log").read_text()
    assert "Traceback (most recent call last)" in log and "write_log" in log
    assert [t["trial"] for t in strict_json(out / "summary.json")["trials"]] == [1]
    assert not (out / "trial_2").exists()


def test_an_unexpected_error_in_the_first_trial_leaves_no_folder(tiny_file, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(results, "write_log", lambda path, log: (_ for _ in ()).throw(OSError(28, "disk full")))
    out = tmp_path / "out"
    assert main(["-q", "run", str(tiny_file), "--out", str(out)]) == 1
    line = one_line_error(capsys)
    assert f"OSError: [Errno 28] disk full (in trial 1; nothing kept ({out} removed)); traceback in " in line
    assert not out.exists()
    log = Path(line.rsplit("traceback in ", 1)[1])      # no results folder: a temporary file
    assert "Traceback (most recent call last)" in log.read_text()
    log.unlink()


def test_a_stop_that_pybind11_reports_as_another_error_is_still_noted_as_a_stop():
    """A signal's KeyboardInterrupt raised while pybind11 converts a callback's arguments comes
    out as a TypeError (a SIGTERM under load once gave a silent exit 1, the trial recorded as
    failed); the runner notes the stop, so `simulate_trial` raises KeyboardInterrupt instead."""
    from pydrake.math import RotationMatrix

    from drake_avic.runner import _stops_noted

    class Angle:
        def __float__(self):
            signal.raise_signal(signal.SIGINT)
            return 0.0

    stops: list[int] = []
    with pytest.raises(TypeError, match="incompatible function arguments"):
        with _stops_noted(stops):
            RotationMatrix.MakeXRotation(Angle())
    assert stops and set(stops) == {signal.SIGINT}     # pybind11 tries the conversion twice
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler      # restored
    with pytest.raises(KeyboardInterrupt):                                     # and still a stop
        with _stops_noted([]):
            signal.raise_signal(signal.SIGINT)
