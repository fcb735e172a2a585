"""Every built-in diagram builds offline and runs end to end with the base controller."""
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import simulate
from drake_avic.io.resources import builtin_diagrams, models_dir
from drake_avic.config import load_scenario
from drake_avic.config import check_plan_reachable
from drake_avic.station import build_station

ROOT = Path(__file__).resolve().parents[2]
BUILTIN = sorted(builtin_diagrams())


def test_the_three_paper_diagrams_are_built_in():
    assert {"sliding_surfaces", "multi_collision", "impactless"} <= set(BUILTIN)


def test_no_shipped_file_names_the_remote_drake_models_package():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    files = [ROOT / f for f in tracked] or [p for p in ROOT.rglob("*") if ".venv" not in p.parts]
    offenders = []
    needle = "package://" + "drake_models"          # split so this file does not match itself
    for path in files:
        if path.is_file() and path.suffix not in {".png", ".npz"}:
            if needle in path.read_text(errors="ignore"):
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_diagram_runs_end_to_end_with_constant_stiffness(name):
    scenario = load_scenario(builtin_diagrams()[name])
    check_plan_reachable(scenario, name)
    text = builtin_diagrams()[name].read_text()
    log = simulate(text, scenario.nominal_duration_s + 0.3,
                   ["controller.kind=impedance", "contact_handling.enabled=false"])
    assert np.isfinite(log["joint_positions"]).all()
    err = np.linalg.norm(log["desired_pose"][:, :3] - log["tool_pose"][:, :3], axis=1)
    motion = (log["force_axes"] < 0.5).all(axis=1)
    assert err[motion].max() < 0.03
    assert np.abs(log["measured_force"]).max() > 5.0          # it did touch the table


def test_installed_package_finds_models_and_diagrams_from_another_directory(tmp_path):
    # A non-editable install (the wheel layout) into a target folder, used from elsewhere.
    # Built from a copy so no build/ folder is left in (or reused from) the checkout.
    source = tmp_path / "src"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "results", "*.egg-info", "__pycache__"))
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(source)], check=True, capture_output=True)
    code = ("import drake_avic.io.resources as r, drake_avic.closed_loop as s, drake_avic.config as sc;"
            "assert 'site' in r.models_dir().parts, r.models_dir();"
            "d = r.builtin_diagrams(); assert 'sliding_surfaces' in d, d;"
            "st = s.build_closed_loop(sc.load_scenario(d['sliding_surfaces'])).station;"
            "print(r.models_dir(), len(d), st.plant.num_positions())")
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert str(target) in out.stdout


def test_models_resolve_through_our_package_xml():
    assert (models_dir() / "package.xml").read_text().count("<name>drake_avic</name>") == 1
    station = build_station(load_scenario(builtin_diagrams()["sliding_surfaces"]))
    assert station.plant.num_actuators() == 7
    gear = [station.plant.get_joint_actuator(i).default_gear_ratio()
            for i in station.plant.GetJointActuatorIndices()]
    assert gear == [160, 160, 160, 160, 100, 160, 160]
