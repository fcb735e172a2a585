"""Progress and messages of `drake-avic run`: lines in a log while it runs, each trial's line
as it finishes, -q and -v (issue 16, item 2)."""
import re
import subprocess
import sys

import pytest

from drake_avic.cli import main

PROGRESS = re.compile(r"short_press trial (\d)/\d: +(\d+)% ([\d.]+)/2\.50 s \[")
TRIAL = re.compile(r"trial (\d): ok; tracking rms [\d.]+ mm, (force error rms [\d.]+ N, )?peak force [\d.]+ N, "
                   r"real-time factor [\d.]+")


def test_a_piped_run_shows_progress_lines_and_each_trial_as_it_finishes(short_file, tmp_path):
    """stderr not a terminal: plain lines, read while the process still runs."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "drake_avic.cli", "run", str(short_file), "--trials", "2",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines, running = [], []
    for line in proc.stderr:                   # as they come
        lines.append(line.rstrip("\n"))
        running.append(proc.poll() is None)
    stdout = proc.stdout.read()
    assert proc.wait() == 0, "\n".join(lines)
    assert stdout == ""                        # only messages, all on stderr
    kinds = [("progress", int(m[1])) if (m := PROGRESS.match(l)) else ("trial", int(m[1]))
             if (m := TRIAL.fullmatch(l)) else ("other", 0) for l in lines]
    # Trial 1's progress, then its line, then trial 2's progress (started after that line), then its line.
    order = []
    for k in kinds:
        if k[0] != "other" and (not order or order[-1] != k):
            order.append(k)
    assert order == [("progress", 1), ("trial", 1), ("progress", 2), ("trial", 2)], "\n".join(lines)
    first_trial_line = kinds.index(("trial", 1))
    assert running[0] and running[first_trial_line], "lines only at the end"
    percents = [int(PROGRESS.match(l)[2]) for l in lines if PROGRESS.match(l) and PROGRESS.match(l)[1] == "1"]
    # How many lines come before 100 % depends on the wall time (at most one a second): the
    # periodic rule is tests/unit/test_progress.py's; here they rise and end the trial.
    assert percents and percents == sorted(percents) and percents[-1] == 100
    assert lines[-1] == f"results in {out}/ (summary.json, trial_K/log.npz, figures)"


def test_quiet_silences_the_info_lines_and_verbose_adds_debug(short_file, tmp_path, capsys):
    assert main(["run", str(short_file), "--trials", "1", "--out", str(tmp_path / "quiet"), "-q"]) == 0
    assert capsys.readouterr().err == ""
    assert main(["-v", "run", str(short_file), "--trials", "1", "--out", str(tmp_path / "verbose")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert any(l.startswith("built the impedance closed loop of short_press in ") for l in err), err
    assert any(l.startswith("trial 1: ") and l.endswith(f"wrote {tmp_path / 'verbose' / 'trial_1'}")
               for l in err), err
    assert any(TRIAL.fullmatch(l) for l in err) and any(PROGRESS.match(l) for l in err)
