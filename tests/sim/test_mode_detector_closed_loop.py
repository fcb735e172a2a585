"""ModeDetector wired to AVIC on the real station (issue: ModeDetector, closed-loop tests)."""
import json

import numpy as np

from drake_avic.config import parse_scenario
from drake_avic.runner import simulate_trial
from drake_avic.closed_loop import build_closed_loop

TWO_PATCHES_AND_BACK = """
name: two_patches
surfaces:
  - {name: low, center: [0.55, -0.15], size: [0.3, 0.3], friction: 0.15}
  - {name: high, center: [0.55, 0.15], size: [0.3, 0.3], friction: 0.55}
plan:
  start: [0.55, -0.22, 0.27]
  segments:
    - {to: [0.55, -0.22, 0.218], duration: 1.5}
    - {to: [0.55, 0.22, 0.218], duration: 4.5, force: [0, 0, -10]}
    - {to: [0.55, -0.22, 0.218], duration: 4.5, force: [0, 0, -10]}
controller: {kind: avic}
mode_detection: {enabled: true}
"""


def test_two_patches_and_back_give_two_contact_modes_and_recognise_the_revisit():
    loop = build_closed_loop(parse_scenario(TWO_PATCHES_AND_BACK, "<test>"))
    log, entry, learned = simulate_trial(loop, 1)
    assert entry["completed"]
    decisions = [(round(m["position"][1], 3), m["mode"], m["new"]) for m in entry["modes"] if m["transition"]]
    assert entry["mode_count"] == 3, decisions                  # free space, low, high
    modes = [m for _, m, _ in decisions]
    low, high = modes[1], modes[2]
    assert modes[:3] == [0, low, high] and [n for _, _, n in decisions][:3] == [True, True, True]
    back = [m for m in entry["modes"] if m["transition"] and m["t"] > 6.0]         # on the way back
    assert back and back[0]["mode"] == low and not back[0]["new"]    # high -> low (B -> A) recognised
    assert back[0]["confidence"] >= 0.8 and back[0]["runner_up_confidence"] <= 0.5
    # AVIC held Kmax while detecting (it reads the detector one tick later: both are
    # zero-order holds) and used its compliant stiffness in between.
    k = log["stiffness"][1:, 0]
    detecting = log["in_detection"][:-1, 0] > 0.5
    assert np.all(k[detecting] == 2000.0) and k[~detecting].min() < 400.0

    # learned_state.json's content, into a new closed loop: its first trial knows the three modes
    state = json.loads(json.dumps(loop.dump_learned(learned)))
    assert state["mode_library"]["version"] == 2 and state["mode_library"]["mode_count"] == 3
    again = build_closed_loop(parse_scenario(TWO_PATCHES_AND_BACK, "<test>"))
    loaded = again.load_learned(state)
    assert np.array_equal(loaded.parts["mode_library"]["library"], learned.parts["mode_library"]["library"])
    _, second, _ = simulate_trial(again, 2, loaded)
    assert second["completed"] and second["mode_count"] == 3
    assert [m["mode"] for m in second["modes"] if m["transition"]][:3] == [0, low, high]
    assert not any(m["new"] for m in second["modes"])


def test_an_injected_sensor_spike_creates_no_mode():
    text = TWO_PATCHES_AND_BACK.replace("name: two_patches",
                                        "name: spiky\nsensor: {spike_times_s: [3.2], spike_force_N: [0, -6, 8]}")
    loop = build_closed_loop(parse_scenario(text, "<test>"))
    _, entry, _ = simulate_trial(loop, 1)
    at_spike = [m for m in entry["modes"] if abs(m["trigger_t"] - 3.2) < 0.01]
    assert at_spike and at_spike[0]["trigger"] == "force jump"       # the spike opened a detection ...
    assert not at_spike[0]["transition"] and not at_spike[0]["new"]  # ... and was judged an anomaly
    assert entry["mode_count"] == 3
