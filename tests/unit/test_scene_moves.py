"""faults.scene_moves: obstacles and surfaces moved per trial (config/scene_moves.py), and the
one-line errors of a bad move (no simulation)."""
import pytest

from drake_avic.config import ScenarioError, parse_scenario
from drake_avic.config.scene_moves import scene_change_trials, scene_for_trial

SCENE = """\
name: moved
plan:
  start: [0.6, -0.3, 0.35]
  segments:
    - {to: [0.6, -0.3, 0.22], duration: 2.0}
    - {to: [0.6, 0.0, 0.22], duration: 3.0, force: [0, 0, -10]}
surfaces:
  - {name: S1, center: [0.55, -0.25], size: [0.3, 0.3], friction: 0.15}
obstacles:
  - {name: wall, center: [0.6, 0.22, 0.215], size: [0.4, 0.04, 0.03]}
"""


def _with(moves: str) -> str:
    return SCENE + f"faults: {{scene_moves: [{moves}]}}\n"


def test_moves_apply_from_their_trial_on_and_add_up():
    s = parse_scenario(_with("{name: wall, trial: 2, offset: [0, 0.01, 0]}, "
                             "{name: wall, trial: 4, offset: [0, 0.02, 0]}, {name: S1, trial: 4, offset: [0.01, 0]}"),
                       "m.yaml")
    assert scene_change_trials(s) == [2, 4]
    centers = [scene_for_trial(s, k).obstacles[0].center[1] for k in (1, 2, 3, 4, 5)]
    assert centers == pytest.approx([0.22, 0.23, 0.23, 0.25, 0.25])
    assert scene_for_trial(s, 4).surfaces[0].center == pytest.approx([0.56, -0.25])
    assert s.obstacles[0].center == [0.6, 0.22, 0.215]                   # the scenario itself is unchanged
    assert scene_for_trial(s, 4).faults.scene_moves == [] and not scene_for_trial(s, 4).faults.any


@pytest.mark.parametrize("moves, field, words", [
    ("{name: door, trial: 2, offset: [0, 0, 0]}", "faults.scene_moves[0].name",
     "no obstacle or surface is named 'door'"),
    ("{name: wall, trial: 2, offset: [0, 0.01]}", "faults.scene_moves[0].offset", "3"),
    ("{name: S1, trial: 2, offset: [0, 0.01, 0]}", "faults.scene_moves[0].offset", "2"),
    ("{name: wall, trial: 0, offset: [0, 0.01, 0]}", "faults.scene_moves[0].trial", ">= 1"),
    ("{name: S1, trial: 3, offset: [0, 0.8]}", "faults.scene_moves", "the world of trial 3, moved: surfaces[0]"),
])
def test_a_bad_move_is_a_one_line_error_naming_it(moves, field, words):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_with(moves), "m.yaml")
    assert info.value.field == field and words in info.value.message, str(info.value)
    assert "\n" not in str(info.value)
