"""Obstacles and surfaces moved between trials (`faults.scene_moves`): the world of each trial.

A move shifts one named obstacle (x, y, z) or surface (x, y) by its offset from its trial on;
moves of the same name add up. The runner builds the world again for a trial whose scene
differs from the one before (the learned state carries over), so that what the robot learned
meets a world that changed under it.
"""
from __future__ import annotations

import copy

from drake_avic.config.schema import Scenario

__all__ = ["scene_for_trial", "scene_change_trials"]


def scene_for_trial(scenario: Scenario, trial: int) -> Scenario:
    """The scenario as trial `trial` (1-based) meets the world: every move of that trial or an
    earlier one applied, and no moves left."""
    moved = copy.deepcopy(scenario)
    moved.faults.scene_moves = []
    by_name = {item.name: item for item in (*moved.obstacles, *moved.surfaces)}
    for move in scenario.faults.scene_moves:
        if move.trial <= trial:
            item = by_name[move.name]
            item.center = [c + d for c, d in zip(item.center, move.offset)]
    return moved


def scene_change_trials(scenario: Scenario) -> list[int]:
    """The trials (after the first) whose world differs from the trial before's."""
    return sorted({m.trial for m in scenario.faults.scene_moves if m.trial > 1})
