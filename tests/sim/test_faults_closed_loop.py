"""Learning that survives faults (issue 15's targets), on the real station over trials: no
phantom contacts, the press stopped at a felt contact, a moved wall recognised, impacts read
through a sensor's low-pass filter, and sensor noise (the noise runs are `slow`)."""
import json

import pytest

from conftest import ONE_WALL
from drake_avic.config import load_scenario, parse_scenario
from drake_avic.io.resources import builtin_diagrams
from drake_avic.runner import RunOptions, run_trials

COLLISIONS = ("table", "wall", "block")


def _multi_collision(out, trials: int, *overrides: str) -> dict:
    scenario = load_scenario(builtin_diagrams()["multi_collision"], list(overrides))
    return run_trials(scenario, out, RunOptions(trials=trials, progress=False))


def _felt(trial: dict) -> dict[str, dict]:
    """The first (not re-contact) entry of each contact felt in a trial, by name."""
    out = {}
    for c in trial["contacts"]:
        if c["detected"] and not c["recontact"]:
            out.setdefault(c["name"], c)
    return out


@pytest.fixture(scope="module")
def clean_run(quick_reproduction):
    """multi_collision with contact handling, no sensor fault: the 3 trials of `reproduce h4
    --quick` (the full run's 5 are checked, impacts within 8 N ± 10 % by trial 5 among them, by
    tests/repro/test_reproduce_h4.py's slow test)."""
    return json.loads((quick_reproduction / "h4" / "multi_collision" / "summary.json").read_text())["trials"]


def test_multi_collision_discovers_no_phantom_contact_and_feels_every_collision(clean_run):
    for trial in clean_run:
        assert not any(c["discovered"] for c in trial["contacts"]), trial["contacts"]
        felt = _felt(trial)
        assert set(COLLISIONS) <= set(felt) and all(felt[n]["kind"] == "collision" for n in COLLISIONS)
        assert trial["mode_count"] == clean_run[0]["mode_count"]            # the same modes every trial


def test_the_press_stops_at_a_felt_contact(clean_run):
    peaks = [t["peak_force_N"] for t in clean_run]
    # trial 1 meets the contacts at the paper's first approach speed (0.05 m/s), trials 2-3 at
    # learned ones (docs/faults.md, "Limits")
    assert max(peaks[1:]) <= 25.0, peaks
    assert max(peaks) < 35.0, peaks          # before the hold: 31.6, 53.2, 56.3 N over trials 1-3




def test_a_wall_moved_3_cm_between_trials_is_the_same_wall_flagged_moved(tmp_path):
    """faults.scene_moves brings the wall 3 cm closer from trial 3 on: the tool, still at the
    plan's speed there, pushes into it without slowing down (detected by the push-through force)."""
    thick = ONE_WALL.replace("center: [0.5, 0.22, 0.215], size: [0.3, 0.04, 0.03]",
                             "center: [0.5, 0.25, 0.215], size: [0.3, 0.1, 0.03]")       # face still 0.20
    moved = parse_scenario(thick + "faults: {scene_moves: [{name: wall, trial: 3, offset: [0, -0.03, 0]}]}\n",
                           "<test>")
    trials = run_trials(moved, tmp_path, RunOptions(trials=4, progress=False))["trials"]
    assert abs(_felt(trials[1])["wall"]["estimate_mean"][1] - 0.16) < 0.003
    assert trials[1]["scene_moves"] == [] and trials[2]["scene_moves"][0]["offset"] == [0.0, -0.03, 0.0]
    for trial in trials:
        assert not any(c["discovered"] for c in trial["contacts"]), trial["contacts"]
    t3, t4 = _felt(trials[2])["wall"], _felt(trials[3])["wall"]
    assert t3["moved"] and not t4["moved"]
    assert abs(t3["estimate_mean"][1] - 0.13) < 0.005                 # face 0.17 − half tool 0.04
    assert abs(t4["estimate_mean"][1] - 0.13) < 0.003
    assert t4["impact_force_N"] < 0.5 * t3["impact_force_N"]           # slowed down where it is now


@pytest.mark.slow
def test_a_first_approach_at_0_03_m_s_keeps_every_trial_s_peak_within_25_N(tmp_path):
    """The paper's first approach (0.05 m/s) meets the block at 0.030 m/s: a 16 N impact and a
    29.1 N peak in trial 1, set by that speed (docs/faults.md, "Limits"). The scenario's first
    speed bounds it; the learning still reaches 8 N ± 10 % and discovers nothing."""
    trials = _multi_collision(tmp_path, 5, "contact_handling.initial_approach_speed_m_s=0.03")["trials"]
    assert max(t["peak_force_N"] for t in trials) <= 25.0, [t["peak_force_N"] for t in trials]
    for trial in trials:
        assert set(COLLISIONS) <= set(_felt(trial)) and not any(c["discovered"] for c in trial["contacts"])
    assert all(abs(_felt(trials[-1])[n]["impact_force_N"] - 8.0) <= 0.8 for n in COLLISIONS)


@pytest.mark.slow
def test_multi_collision_s_wall_moved_3_cm_closer_is_the_wall_flagged_moved(tmp_path):
    """The same on multi_collision (5 trials, the wall 3 cm towards the tool from trial 3; it
    then overlaps the block's back, which the scene allows). Moved 3 cm away, below."""
    trials = _multi_collision(tmp_path, 5, "faults.scene_moves=[{name: wall, trial: 3, offset: [0, -0.03, 0]}]")["trials"]
    t3 = _felt(trials[2])
    assert t3["wall"]["moved"] and not any(c["discovered"] for c in trials[2]["contacts"]), trials[2]["contacts"]
    assert set(COLLISIONS) <= set(t3)
    for trial in trials[2:]:                         # the contact at the moved face: 0.17 − half tool 0.04
        assert abs(_felt(trial)["wall"]["estimate_mean"][1] - 0.13) < 0.005
    assert not _felt(trials[4])["wall"]["moved"]


@pytest.mark.slow
def test_multi_collision_s_wall_moved_3_cm_away_is_the_wall_moved_where_a_later_segment_meets_it(tmp_path):
    """Moved 3 cm away from trial 3, the wall is out of segment 2's reach; segment 3's force target
    presses the sliding tool into it. That is the wall (an earlier segment's belief not felt in the
    trial), flagged `moved` once, then the same wall where it is now. Every collision is felt (the
    block where the tool, 3 cm further along y, overlaps its face by 5 of 8 cm), and nothing is
    discovered (not the slide's end short of the wall: the tool at rest there)."""
    trials = _multi_collision(tmp_path, 5, "faults.scene_moves=[{name: wall, trial: 3, offset: [0, 0.03, 0]}]")["trials"]
    walls = [_felt(trial)["wall"] for trial in trials[2:]]
    assert [w["moved"] for w in walls] == [True, False, False]
    for w in walls:                                          # the contact at the moved face: 0.23 − half tool 0.04
        assert abs(w["estimate_mean"][1] - 0.19) < 0.005
    for trial in trials:
        assert set(COLLISIONS) <= set(_felt(trial)), trial["contacts"]
        assert not any(c["discovered"] for c in trial["contacts"]), trial["contacts"]


def test_a_sensor_low_pass_at_5_Hz_reads_the_impact_within_20_percent(tmp_path):
    clean = run_trials(parse_scenario(ONE_WALL, "<test>"), tmp_path / "clean", RunOptions(trials=1, progress=False))
    filtered = run_trials(parse_scenario(ONE_WALL, "<test>", ["sensor.cutoff_hz=5"]), tmp_path / "filtered",
                          RunOptions(trials=1, progress=False))
    f_clean, f_filtered = (_felt(s["trials"][0])["wall"]["impact_force_N"] for s in (clean, filtered))
    assert abs(f_filtered - f_clean) <= 0.2 * f_clean, (f_clean, f_filtered)


@pytest.mark.slow
@pytest.mark.parametrize("noise_N, seed", [(1.0, 0), (1.0, 1), (2.0, 0), (2.0, 1)])
def test_multi_collision_under_force_noise_feels_every_collision(tmp_path, noise_N, seed):
    trials = _multi_collision(tmp_path, 5, f"sensor.force_noise_std={noise_N}", f"seed={seed}")["trials"]
    discovered = sum(c["discovered"] for t in trials for c in t["contacts"])
    for trial in trials:
        assert set(COLLISIONS) <= set(_felt(trial)), (noise_N, trial["contacts"])
    assert discovered <= (0 if noise_N <= 1.0 else 1), [t["contacts"] for t in trials]


def test_sliding_surfaces_finds_the_same_modes_under_1_N_of_noise(tmp_path):
    def trial(noise_N: float) -> dict:
        scenario = load_scenario(builtin_diagrams()["sliding_surfaces"], [
            "controller.kind=avic", "mode_detection.enabled=true", f"sensor.force_noise_std={noise_N}"])
        return run_trials(scenario, tmp_path / str(noise_N), RunOptions(trials=1, progress=False))["trials"][0]

    clean, noisy = trial(0.0), trial(1.0)
    assert clean["mode_count"] == 5                           # free space, the table, S1, S2, S3
    # Under 1 N of noise every surface is still a mode of its own (before: 1 mode for all; 7 with
    # the noise floor started at 0 and contact judged sample by sample)
    assert noisy["mode_count"] == clean["mode_count"]
