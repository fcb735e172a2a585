"""`drake-avic sweep` on Ray: a tiny sweep end to end (a failing cell among them), --resume, a real
local cluster joined through --address, a worker killed mid-cell. Every test stops the Ray
processes it started (by their pids)."""
from __future__ import annotations

import csv
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from drake_avic.cli import main

# sliding_surfaces in 2 simulated seconds (+0.5 s settling): touch down, slide, turn, back, lift.
SHORT = [f"--set=plan.segments[{i}].duration={d}" for i, d in enumerate((0.6, 1.2, 0.3, 1.2, 1.0))]  # <= 1 m/s
RAY = str(Path(sys.executable).with_name("ray"))
UNREACHABLE = "[1.3,-0.38,0.30]"   # the lift-off point 1.3 m out: beyond the arm, found in the worker


def _table(out: Path) -> list[dict]:
    with open(out / "sweep.csv", newline="") as f:
        return list(csv.DictReader(f))


def _attempts(out: Path, cell: str) -> list[str]:
    return (out / "cells" / cell / "attempts.txt").read_text().splitlines()


def test_tiny_sweep_end_to_end_with_a_failing_cell_then_resume(tmp_path, capsys):
    out = tmp_path / "sweep"
    grid = f"--grid=plan.segments[4].to=[0.62,-0.38,0.30],{UNREACHABLE}"
    code = main(["sweep", "sliding_surfaces", *SHORT, grid, "--controller", "impedance,avic", "--workers", "2",
                 "--out", str(out), "--plot"])
    assert code == 1                                   # not every cell ok
    rows = _table(out)
    assert [r["cell"] for r in rows] == ["0000", "0001", "0002", "0003"]
    assert [r["controller"] for r in rows] == ["impedance", "avic", "impedance", "avic"]
    ok, bad = rows[:2], rows[2:]
    assert all(r["status"] == "ok" and r["trial"] == "1" and r["completed"] == "True" for r in ok)
    assert all(0 < float(r["tracking_error_rms_m"]) < 0.05 and float(r["peak_force_N"]) > 5 for r in ok)
    assert all(r["status"] == "error" and "ScenarioError" in r["error"] and "reach" in r["error"] and r["trial"] == ""
               for r in bad)
    for r in ok:                                       # each cell's results folder, as `run` writes it
        assert (out / "cells" / r["cell"] / "summary.json").is_file()
        assert (out / "cells" / r["cell"] / "trial_1" / "log.npz").is_file()
    assert (out / "sweep.png").stat().st_size > 10_000
    assert "cells: 2 ok, 0 failed, 2 error" in capsys.readouterr().out

    # --resume keeps the complete cells and reruns the rest: the errors run (and fail) again.
    assert main(["sweep", "--resume", str(out), "--workers", "1"]) == 1
    assert [len(_attempts(out, c)) for c in ("0000", "0001", "0002", "0003")] == [1, 1, 2, 2]
    again = _table(out)
    assert again[:2] == ok and [r["status"] for r in again[2:]] == ["error", "error"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def ray_cluster():
    """A head and a second node on 127.0.0.1, one CPU each, each `ray start --block` in its own
    process group: stopping them is a SIGTERM to the groups this fixture started."""
    port = _free_port()
    address = f"127.0.0.1:{port}"
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")      # short: Ray's socket paths have a length limit
    common = ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--block", "--disable-usage-stats"]
    procs = [subprocess.Popen([RAY, "start", "--head", f"--port={port}", "--include-dashboard=false",
                               f"--temp-dir={temp}", *common], start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_for(lambda: subprocess.run([RAY, "status", f"--address={address}"], capture_output=True).returncode == 0,
                  60, "the head node")
        procs.append(subprocess.Popen([RAY, "start", f"--address={address}", *common], start_new_session=True,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _wait_for(lambda: "/2.0 CPU" in subprocess.run([RAY, "status", f"--address={address}"], capture_output=True,
                                                      text=True).stdout, 60, "the second node")
        yield address
    finally:
        for p in reversed(procs):
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=60)
        shutil.rmtree(temp, ignore_errors=True)


def test_sweep_through_address_runs_on_both_nodes(tmp_path, ray_cluster):
    out = tmp_path / "sweep"
    assert main(["sweep", "sliding_surfaces", *SHORT, "--grid=surfaces[1].friction=0.2,0.8",
                 "--address", ray_cluster, "--out", str(out)]) == 0
    rows = _table(out)
    assert [(r["surfaces[1].friction"], r["status"]) for r in rows] == [("0.2", "ok"), ("0.8", "ok")]
    # one CPU a node and both cells submitted at once: they ran on the two nodes
    assert len({r["worker"].rsplit(":", 1)[1] for r in rows}) == 2


def test_a_worker_killed_mid_cell_costs_only_a_retry(tmp_path):
    out = tmp_path / "sweep"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(Path(__file__).parents[2]),
                                                                    os.environ.get("PYTHONPATH")) if p)}
    driver = subprocess.Popen([sys.executable, "-m", "drake_avic.cli", "sweep", "sliding_surfaces", *SHORT,
                               "--grid=surfaces[1].friction=0.3", "--workers", "1", "--out", str(out)],
                              env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
    try:
        attempts = out / "cells" / "0000" / "attempts.txt"
        first = _wait_for(lambda: attempts.exists() and attempts.read_text().splitlines(), 120, "the cell to start")
        time.sleep(1.0)                                # mid-cell: building its diagram or simulating
        os.kill(int(first[0].split(":")[1]), signal.SIGKILL)
        output, _ = driver.communicate(timeout=300)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGTERM)
            driver.wait(timeout=60)
    assert driver.returncode == 0, output
    (row,) = _table(out)
    assert row["status"] == "ok" and row["attempts"] == "2" and row["completed"] == "True"
    pids = [line.split(":")[1] for line in attempts.read_text().splitlines()]
    assert len(pids) == 2 and pids[0] != pids[1] and row["worker"].split(":")[1] == pids[1]
