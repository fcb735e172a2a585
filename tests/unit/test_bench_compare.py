"""benchmarks/compare.py, the regression guard: figures are taken relative to each run's plant
alone, so a machine slowed by a neighbour flags nothing and a system that got slower is named.
The old run is the committed `benchmarks/baseline.json`; the new ones are it as a machine at 75 %
of its speed would have measured it."""
from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).parents[2] / "benchmarks"
_spec = importlib.util.spec_from_file_location("compare", BENCHMARKS / "compare.py")
compare = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare)

SPEED = 0.75


@pytest.fixture(scope="module")
def baseline() -> dict:
    with open(BENCHMARKS / "baseline.json") as f:
        return json.load(f)


def slowed(run: dict, speed: float) -> dict:
    """`run` on a machine `speed` times as fast: every real-time factor times it, every cost over it."""
    out = copy.deepcopy(run)
    for result in out["diagrams"].values():
        for row in result["variants"].values():
            row["real_time_factor"] *= speed
            for timing in row["systems"].values():
                timing["median_us"] /= speed
    return out


def test_a_uniformly_slower_machine_is_not_a_regression(baseline):
    assert compare.changes(baseline, slowed(baseline, SPEED), 0.15) == []
    absolute = compare.changes(baseline, slowed(baseline, SPEED), 0.15, absolute=True)
    assert absolute and all(slower == pytest.approx(1 / SPEED - 1) for slower, _ in absolute)


def test_a_slower_system_and_stack_are_named(baseline):
    new = slowed(baseline, SPEED)
    row = new["diagrams"]["wall_friction"]["variants"]["avic"]
    row["systems"]["TaskSpaceController"]["median_us"] *= 1.4
    row["real_time_factor"] /= 1.25
    found = compare.changes(baseline, new, 0.15)
    assert [text.split(":")[0] for _, text in found] == [
        "wall_friction avic TaskSpaceController", "wall_friction avic"]
    assert [round(slower, 6) for slower, _ in found] == [0.4, 0.25]


def test_runs_on_two_cpu_models_are_flagged(baseline, tmp_path, monkeypatch, capsys):
    """The reference run predates the recorded CPU model: a run that records one is flagged."""
    new = slowed(baseline, SPEED)
    new["machine"]["cpu"] = "AMD EPYC"
    paths = []
    for name, run in (("old", baseline), ("new", new), ("same", new)):
        paths.append(tmp_path / f"{name}.json")
        paths[-1].write_text(json.dumps(run))
    for pair, flagged in (((0, 1), True), ((1, 2), False)):
        monkeypatch.setattr("sys.argv", ["compare.py", *(str(paths[i]) for i in pair)])
        assert compare.main() == 0
        out = capsys.readouterr().out
        assert ("CPUs differ" in out) is flagged and "AMD EPYC" in out
