"""A trial's call path goes down the floors (issue 35, "Done when"): followed through every
Python call from `runner.run_trials` over two trials of the whole framework, the runner calls
only the closed loop, the resolution of the scenario, the learned state's file checks, the
config and io, and no function calls one of a floor above its own (the issue's goal was at most
5; on this trace the code before counted 6 such caller -> callee pairs, among them core calling
back the runner's and the retimer's lambdas, and the runner reached into 6 systems).

Drake's callbacks (a system's Calc*, the monitor, a cache entry's allocator) are called by
Drake, not by the Python frame that called into it: calls made while a pydrake function runs,
or while a line constructs a pydrake object (a Simulator allocates its Context), count as Drake's.
"""
from __future__ import annotations

import collections
import importlib.util
import linecache
import re
import sys
from pathlib import Path

from drake_avic.config import parse_scenario
from drake_avic.runner import RunOptions, run_trials

_spec = importlib.util.spec_from_file_location("layering", Path(__file__).parents[1] / "unit" / "test_layering.py")
layering = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(layering)

# The whole framework (AVIC, modes, contact handling) in 0.3 s: along the table into a wall.
SCENE = """
name: call_floors
table: {center: [0.6, 0.0, 0.1], size: [0.8, 1.2, 0.2], friction: 0.3}
obstacles:
  - {name: wall, center: [0.5, 0.22, 0.215], size: [0.3, 0.04, 0.03], friction: 0.3}
plan:
  start: [0.5, 0.15, 0.228]
  segments:
    - {to: [0.5, 0.175, 0.228], duration: 0.3}
expected_contacts:
  - {name: wall, kind: collision, position: [0.5, 0.19, 0.228], std: [0.05, 0.05, 0.05], segment: 0}
controller: {kind: avic}
mode_detection: {enabled: true}
contact_handling: {enabled: true}
"""
DRAKE = "<drake>"
RUNNER_CALLS = ("drake_avic.closed_loop", "drake_avic.resolved", "drake_avic.learned", "drake_avic.config",
                "drake_avic.io")


def _module(filename: str) -> str:
    parts = Path(filename).relative_to(layering.PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _constructs_drake_object(frame) -> bool:
    """Whether the frame's current line calls a pydrake type (type calls have no c_call event)."""
    line = linecache.getline(frame.f_code.co_filename, frame.f_lineno)
    for name in re.findall(r"\b([A-Za-z_]\w*)\s*\(", line):
        obj = frame.f_locals.get(name, frame.f_globals.get(name))
        if isinstance(obj, type) and obj.__module__.startswith("pydrake"):
            return True
    return False


def _trace_calls(tmp_path) -> collections.Counter:
    """(caller module, caller function, callee module, callee function) -> calls, between modules."""
    package = str(layering.PACKAGE) + "/"
    edges: collections.Counter = collections.Counter()
    in_drake = []                         # the frames that called into pydrake, innermost last

    def profile(frame, event, arg):
        if event in ("c_call", "c_return", "c_exception"):
            if str(getattr(arg, "__module__", None) or getattr(type(getattr(arg, "__self__", None)),
                                                                "__module__", "")).startswith("pydrake"):
                if event == "c_call":
                    in_drake.append(frame)
                elif in_drake:
                    in_drake.pop()
            return
        if event != "call" or not frame.f_code.co_filename.startswith(package):
            return
        caller = frame.f_back
        while caller is not None and not caller.f_code.co_filename.startswith(package):
            caller = caller.f_back
        if caller is None:
            return
        if in_drake and in_drake[-1] is caller or _constructs_drake_object(caller):     # called back by Drake
            edges[(DRAKE, "", _module(frame.f_code.co_filename), frame.f_code.co_name)] += 1
            return
        a, b = _module(caller.f_code.co_filename), _module(frame.f_code.co_filename)
        if a != b:
            edges[(a, caller.f_code.co_name, b, frame.f_code.co_name)] += 1

    scenario = parse_scenario(SCENE, "<call_floors>")
    sys.setprofile(profile)
    try:
        summary = run_trials(scenario, tmp_path / "out", RunOptions(trials=2, progress=False))
    finally:
        sys.setprofile(None)
    assert [t["completed"] for t in summary["trials"]] == [True, True]
    assert summary["trials"][1]["contacts"][0]["detected"]        # it learned between the trials
    return edges


def test_a_trial_goes_down_the_floors(tmp_path):
    edges = _trace_calls(tmp_path)
    climbs = sorted(f"{a}.{fa} (floor {layering._floor(a)}) -> {b}.{fb} (floor {layering._floor(b)})"
                    for a, fa, b, fb in edges if a != DRAKE and layering._floor(b) > layering._floor(a))
    assert not climbs, "\n".join(climbs)
    runner_calls = {b for a, _, b, _ in edges if a == "drake_avic.runner"}
    assert runner_calls and all(b.startswith(RUNNER_CALLS) for b in runner_calls), sorted(runner_calls)
    assert not any(b.startswith("drake_avic.systems") for b in runner_calls)
    # Drake called the systems back: the trace saw the controller stack run.
    assert any(a == DRAKE and b == "drake_avic.systems.task_space_controller" for a, _, b, _ in edges)
