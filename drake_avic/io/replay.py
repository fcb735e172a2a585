"""Meshcat for the replay: a server that says nothing unless a live view was asked for, and a
camera framed on the task instead of Meshcat's default view (the scene at a quarter of the frame).
"""
from __future__ import annotations

import logging
from typing import Any, Sequence

import numpy as np

# Seen from the front right and above (the arm's base is at the origin, the task in +x).
_VIEW_DIRECTION = np.array([1.0, -0.8, 0.7]) / np.linalg.norm([1.0, -0.8, 0.7])
_MIN_EXTENT_M = 0.3


def make_meshcat(port: int | None = None, quiet: bool = False) -> Any:
    """A pydrake `Meshcat` on `port` (None: the first free one from 7000). `quiet` keeps Drake
    from logging the 'Meshcat listening for connections' line, for a server that only records
    the replay and is gone when the run ends."""
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    if port is not None:
        params.port = port
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    if quiet:
        drake_log.setLevel(logging.WARNING)
    try:
        return Meshcat(params)
    finally:
        drake_log.setLevel(level)


def task_points(plan: Any) -> np.ndarray:
    """The points the tool visits in a scenario's `plan` (start, every segment's end, and a
    circular segment's extremes), one row each."""
    points = [np.asarray(plan.start, float)]
    for seg in plan.segments:
        end = np.asarray(seg.to, float)
        if getattr(seg, "circle_center", None) is not None:
            center = np.asarray(seg.circle_center, float)
            radius = np.linalg.norm(end[:2] - center[:2])
            points += [center + radius * np.array([dx, dy, 0.0])
                       for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))]
        points.append(end)
    return np.array(points)


def camera_pose(points: Sequence[Sequence[float]]) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, target) in Drake's world frame: the target at the centre of the
    points' bounding box, the camera far enough along the view direction to show all of them."""
    points = np.asarray(points, float)
    lo, hi = points.min(axis=0), points.max(axis=0)
    target = (lo + hi) / 2
    extent = max(float(np.max(hi - lo)), _MIN_EXTENT_M)
    return target + (0.5 + 2.0 * extent) * _VIEW_DIRECTION, target


def frame_task(meshcat: Any, plan: Any) -> None:
    """Point `meshcat`'s camera at the task of a scenario's `plan` (kept in its StaticHtml)."""
    camera, target = camera_pose(task_points(plan))
    meshcat.SetCameraPose(camera, target)
