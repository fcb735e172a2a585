"""Ownership of folders without a simulation (issue 36, item 1): a crafted sweep.json or marker
cannot reach outside its folder, and --overwrite refuses every folder that is not a marked run
of ours, in one line, leaving every file as it was."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

from drake_avic.cli import main
from drake_avic.io import ownership
from conftest import TINY_MOVE, one_line_error

USER_FILES = {"notes.txt": "my notes", "analysis.ipynb": '{"cells": []}', "thesis.tex": "\\chapter{One}",
              "data/raw.csv": "1,2,3\n"}


def seed_user_files(folder: Path) -> None:
    for rel, text in USER_FILES.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text)


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under `folder` (symlinks as their target's name), by relative path: its hash."""
    out = {}
    for path in sorted(Path(folder).rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if path.is_symlink():
            out[rel] = "-> " + os.readlink(path)
        elif path.is_file():
            out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            out[rel] = "dir"
    return out


def _marker(folder: Path, files) -> None:
    (folder / ownership.MARKER).write_text(json.dumps(
        {"format": 1, "tool": "drake-avic", "run_id": "old", "pid": 1, "files": files}))


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY_MOVE)
    return path


def test_overwrite_refuses_a_folder_with_a_thesis_data_and_a_trial_folder(tiny, tmp_path, capsys):
    out = tmp_path / "thesis"
    seed_user_files(out)
    (out / "trial_1").mkdir()
    (out / "trial_1" / "figure.pdf").write_bytes(b"%PDF")
    before = snapshot(out)
    assert main(["run", str(tiny), "--out", str(out), "--overwrite"]) == 2
    line = one_line_error(capsys)
    assert f"--out {out}: holds results without a .drake-avic marker" in line
    assert "delete the folder yourself, or give a new --out" in line
    assert snapshot(out) == before


def test_overwrite_refuses_an_unmarked_old_run_with_the_users_notes(tiny, tmp_path, capsys):
    out = tmp_path / "old_run"
    out.mkdir()
    (out / "summary.json").write_text('{"scenario": "tiny_move", "trials": []}')
    (out / "learned_state.json").write_text("{}")
    seed_user_files(out)
    before = snapshot(out)
    assert main(["run", str(tiny), "--out", str(out), "--overwrite"]) == 2
    assert "(a run from before this version, or not ours: learned_state.json, summary.json)" in one_line_error(capsys)
    assert snapshot(out) == before


@pytest.mark.parametrize("listed", ["../victim/precious.txt", "/tmp/victim/precious.txt", "trial_1/../../victim/x",
                                    "link/precious.txt", "a\\..\\b", "", ".drake-avic-previous/x", 3])
def test_a_marker_listing_a_path_outside_the_folder_is_refused_and_nothing_moves(tiny, tmp_path, capsys, listed):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "precious.txt").write_text("keep")
    out = tmp_path / "runs" / "r"
    out.mkdir(parents=True)
    (out / "link").symlink_to(victim)              # a symlink inside the folder, out of it
    (out / "summary.json").write_text("{}")
    _marker(out, ["summary.json", listed])
    seed_user_files(out)
    before, victim_before = snapshot(out), snapshot(victim)
    assert main(["run", str(tiny), "--out", str(out), "--overwrite"]) == 2
    line = one_line_error(capsys)
    assert f"--out {out}: .drake-avic lists " in line and "delete the folder yourself, or give a new --out" in line
    assert snapshot(out) == before and snapshot(victim) == victim_before


@pytest.mark.parametrize("text, why", [
    ("[]", "is not a marker of format 1"), ("{", "is not readable JSON"),
    ('{"format": true, "run_id": "x", "pid": 1, "files": []}', "is not a marker of format 1"),
    ('{"format": 1, "run_id": "x", "pid": 1, "files": "summary.json"}', "lacks run_id, pid or files"),
    ("NaN", "is not readable JSON")])
def test_a_broken_marker_is_refused_in_one_line(tiny, tmp_path, capsys, text, why):
    out = tmp_path / "r"
    out.mkdir()
    (out / ownership.MARKER).write_text(text)
    seed_user_files(out)
    before = snapshot(out)
    assert main(["run", str(tiny), "--out", str(out), "--overwrite"]) == 2
    assert f"--out {out}: .drake-avic {why}" in one_line_error(capsys)
    assert snapshot(out) == before


def test_path_problem_accepts_only_plain_paths_inside(tmp_path):
    (tmp_path / "trial_1").mkdir()
    (tmp_path / "out").symlink_to("/tmp")
    for ok in ("summary.json", "trial_1/log.npz", "trial_12/overview.png"):
        assert ownership.path_problem(tmp_path, ok) is None, ok
    for bad in ("..", "../x", "/etc/passwd", "./x", "trial_1//x", "trial_1/", "out/x", "x\0y", ".drake-avic",
                ".drake-avic.lock", None, ["x"], "a\\b"):
        assert ownership.path_problem(tmp_path, bad) is not None, bad


def _crafted_sweep(tmp_path: Path, cell_id: str) -> Path:
    from drake_avic.experiments import sweep

    spec = sweep.plan_sweep(TINY_MOVE, "tiny.yaml", grid=["plan.segments[0].duration=0.5,0.6"])
    folder = tmp_path / "sweeps" / "s"
    sweep.write_spec(folder, spec)
    data = json.loads((folder / sweep.SWEEP).read_text())
    data["cells"][1]["id"] = cell_id
    (folder / sweep.SWEEP).write_text(json.dumps(data))
    return folder


@pytest.mark.parametrize("cell_id", ["../../victim", "/VICTIM", "0001/../../../victim", "cells/../..", ".", ""])
def test_a_crafted_sweep_json_cannot_reach_outside_the_sweep(tmp_path, capsys, cell_id):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "precious.txt").write_text("keep")
    cell_id = cell_id.replace("/VICTIM", str(victim))       # an absolute path
    folder = _crafted_sweep(tmp_path, cell_id)
    seed_user_files(folder)
    before, victim_before = snapshot(folder), snapshot(victim)
    assert main(["sweep", "--resume", str(folder)]) == 2
    assert f"cells[1].id {cell_id!r} is not a cell id" in one_line_error(capsys)
    assert main(["plot", str(folder)]) == 2
    assert "is not a cell id" in one_line_error(capsys)
    assert snapshot(folder) == before and snapshot(victim) == victim_before


def test_a_sweep_whose_cells_folder_is_a_symlink_out_is_refused(tmp_path, capsys):
    victim = tmp_path / "victim"
    (victim / "0000").mkdir(parents=True)
    (victim / "0000" / "precious.txt").write_text("keep")
    folder = _crafted_sweep(tmp_path, "0001")
    (folder / "cells").symlink_to(victim)
    victim_before = snapshot(victim)
    assert main(["sweep", "--resume", str(folder)]) == 2
    assert "goes through the symlink cells" in one_line_error(capsys)
    assert snapshot(victim) == victim_before


def test_a_held_lock_is_told_at_once_with_the_holders_pid(tiny, tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    holder = ownership.RunFolder(out)
    holder.lock()
    try:
        assert ownership.lock_holder(out) == os.getpid()
        assert main(["run", str(tiny), "--out", str(out)]) == 2
        assert one_line_error(capsys) == (f"drake-avic: error: --out {out}: another drake-avic run (pid {os.getpid()}) "
                                          "is writing into it; wait for it to end, or give another --out")
        assert main(["run", str(tiny), "--resume", str(out)]) == 2
        assert f"--resume {out}: another drake-avic run (pid {os.getpid()})" in one_line_error(capsys)
        with pytest.raises(ownership.FolderError, match=f"pid {os.getpid()}"):
            ownership.RunFolder(out).lock()
    finally:
        holder.release()
    assert ownership.lock_holder(out) is None


def test_a_symlink_planted_as_the_lock_file_is_refused_not_followed(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    out = tmp_path / "r"
    out.mkdir()
    (out / ownership.LOCK).symlink_to(victim)
    with pytest.raises(ownership.FolderError, match=f"--out {out}: cannot write in it"):
        ownership.RunFolder(out).lock()
    assert victim.read_text() == "keep" and ownership.lock_holder(out) is None
