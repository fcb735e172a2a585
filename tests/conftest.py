"""Shared helpers: short scenarios simulated for real."""
from __future__ import annotations

import json

import numpy as np
import pytest


# A short press-and-slide run for the command-line tests (2.5 s with the settling time).
SHORT_PRESS = """
name: short_press
surfaces:
  - {name: S1, center: [0.55, 0.0], size: [0.2, 0.2], friction: 0.3}
plan:
  start: [0.55, -0.03, 0.27]
  segments:
    - {to: [0.55, -0.03, 0.218], duration: 1.0}
    - {to: [0.55, 0.03, 0.218], duration: 1.0, force: [0, 0, -8]}
"""

# The shortest run: a 6 cm move in free space (1.1 s with the settling time).
TINY_MOVE = """
name: tiny_move
plan:
  start: [0.55, -0.03, 0.27]
  segments:
    - {to: [0.55, 0.03, 0.27], duration: 0.6}
"""


@pytest.fixture
def tiny_file(tmp_path):
    """TINY_MOVE as a scenario file."""
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY_MOVE)
    return path


@pytest.fixture
def short_file(tmp_path):
    """SHORT_PRESS as a scenario file."""
    path = tmp_path / "short.yaml"
    path.write_text(SHORT_PRESS)
    return path


def simulate(text: str, duration_s: float | None = None, overrides=()) -> dict[str, np.ndarray]:
    """Build the scenario's station, simulate, return the logs (see drake_avic.io.metrics)."""
    from pydrake.systems.analysis import Simulator         # here: the learning tests load no Drake

    from drake_avic.closed_loop import build_closed_loop
    from drake_avic.config import parse_scenario

    scenario = parse_scenario(text, "<test>", overrides)
    loop = build_closed_loop(scenario)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.begin_trial(context)
    simulator.Initialize()
    simulator.AdvanceTo(duration_s or scenario.nominal_duration_s)
    return loop.logs(context)


def window(log: dict, start: float, end: float) -> np.ndarray:
    return (log["t"] >= start) & (log["t"] <= end)


def one_line_error(capsys) -> str:
    """What a command said on stderr, which must be one line and no traceback (stripped)."""
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err.strip()


def strict_json(path):
    """A JSON file as a strict reader takes it: NaN, Infinity and -Infinity refused."""
    def refuse(token):
        raise AssertionError(f"{path}: non-standard JSON token {token}")
    return json.loads(open(path).read(), parse_constant=refuse)



#: One wall in front of the tool, met in free space (contact handling over trials; faults).
ONE_WALL = """
name: one_wall
table: {center: [0.6, 0.0, 0.1], size: [0.8, 1.2, 0.2], friction: 0.3}
obstacles:
  - {name: wall, center: [0.5, 0.22, 0.215], size: [0.3, 0.04, 0.03], friction: 0.3}   # face at y = 0.20
plan:
  start: [0.5, 0.0, 0.228]             # 8 mm above the table: free space, at the wall's height
  segments:
    - {to: [0.5, 0.175, 0.228], duration: 2.0}
expected_contacts:                     # true: y = 0.16
  - {name: wall, kind: collision, position: [0.5, 0.12, 0.228], std: [0.05, 0.05, 0.05], segment: 0}
controller: {kind: avic}
contact_handling: {enabled: true}
"""


def pytest_collection_modifyitems(items):
    """Every test of the shared quick reproduction runs in one xdist worker (`--dist loadgroup`):
    a session fixture is made once per worker, and `reproduce all --quick` is the costliest."""
    for item in items:
        if "quick_reproduction" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("quick_reproduction"))


@pytest.fixture(scope="session")
def quick_reproduction(tmp_path_factory):
    """`drake-avic reproduce all --quick`, once per test session, through the real command.

    The quick tests of every experiment (h1, h2, h3, ...) and of the report read their
    outputs from this folder (DIR/<name>/, DIR/report.md, report.html, report.json)
    instead of each running its experiment again.
    """
    from drake_avic.cli import main

    out = tmp_path_factory.mktemp("reproduce_all_quick")
    main(["reproduce", "all", "--quick", "--out", str(out)])
    return out


def experiment_status(out, name: str) -> dict:
    """The report.json entry of one experiment of `quick_reproduction` (fails the test if it failed)."""
    summary = json.loads((out / "report.json").read_text())
    entry = next((e for e in summary["experiments"] if e["name"] == name), None)
    assert entry is not None, f"{name} is not in the report"
    assert entry["status"] == "ok", entry.get("traceback", entry)
    return entry


def assert_report_is_its_numbers(out, experiment, numbers: dict) -> None:
    """NAME.md regenerates from `numbers` and NAME.json holds them (the quick tests read
    them from NAME.json; the full ones get them from run())."""
    name = experiment.__name__.rsplit(".", 1)[-1]
    as_json = json.loads(json.dumps(numbers))
    assert (out / f"{name}.md").read_text() == experiment.markdown(as_json)
    assert json.loads((out / f"{name}.json").read_text()) == as_json
