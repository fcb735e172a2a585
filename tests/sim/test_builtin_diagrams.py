"""Every built-in diagram builds offline, runs end to end with the base controller and writes a
summary.json that keeps the whole results contract."""
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drake_avic.io import results
from drake_avic.io.resources import builtin_diagrams, models_dir
from drake_avic.config import ExpectedContact, check_plan_reachable, load_scenario
from drake_avic.runner import RunOptions, run_trials
from drake_avic.resolved import resolve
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


# A contact that is expected but never met: its entry must stay in contacts[], not felt.
UNFELT = ExpectedContact(name="unfelt", kind="impactless", position=[0.3, -0.4, 0.5], std=[0.01, 0.01, 0.01])


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_diagram_runs_end_to_end_with_constant_stiffness_and_keeps_the_results_contract(name, tmp_path):
    # Contact handling stays on where the diagram has it, approaching at the plan's own speed: one
    # trial as long as the plan, whose contacts[] the contract covers (felt, and one missed).
    scenario = load_scenario(builtin_diagrams()[name], [
        "controller.kind=impedance", "contact_handling.initial_approach_speed_m_s=0.25"])
    check_plan_reachable(scenario, name)
    handled = scenario.contact_handling.enabled
    if handled:
        scenario.expected_contacts.append(UNFELT)
    summary = run_trials(scenario, tmp_path, RunOptions(trials=1, progress=False), source=name)
    assert results.contract_problems(results.read_json(tmp_path / results.SUMMARY)) == []
    (trial,) = summary["trials"]
    log = results.read_log(tmp_path / "trial_1" / "log.npz")
    assert trial["completed"] and np.isfinite(log["joint_positions"]).all()
    err = np.linalg.norm(log["desired_pose"][:, :3] - log["tool_pose"][:, :3], axis=1)
    motion = (log["force_axes"] < 0.5).all(axis=1)
    assert err[motion].max() < 0.03
    assert np.abs(log["measured_force"]).max() > 5.0          # it did touch the table
    # Success is completion and every criterion; the unfelt contact is one that fails. (On constant
    # stiffness multi_spring's springs pull the tool 10.2 mm RMS off its circle: that fails too.)
    assert trial["succeeded"] is (trial["failed_criteria"] == [])
    assert ("expected_contacts: unfelt not felt" in trial["failed_criteria"]) is handled
    if handled:
        felt = {c["name"] for c in trial["contacts"] if c["detected"]}
        assert felt >= {ec.name for ec in scenario.expected_contacts[:-1]}     # every contact of the diagram
        (unfelt,) = [c for c in trial["contacts"] if not c["detected"]]
        assert unfelt["name"] == "unfelt" and unfelt["t"] is None and unfelt["impact_force_N"] is None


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
    station = build_station(resolve(load_scenario(builtin_diagrams()["sliding_surfaces"])))
    assert station.plant.num_actuators() == 7
    gear = [station.plant.get_joint_actuator(i).default_gear_ratio()
            for i in station.plant.GetJointActuatorIndices()]
    assert gear == [160, 160, 160, 160, 100, 160, 160]
