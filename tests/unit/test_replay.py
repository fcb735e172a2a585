"""The replay's Meshcat: quiet unless a live view was asked for, the camera framed on the task."""
import io
import logging
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from drake_avic.io.replay import camera_pose, make_meshcat, task_points
from drake_avic.io.resources import builtin_diagrams
from drake_avic.config import load_scenario


def test_the_camera_looks_at_the_middle_of_the_task_from_outside_it():
    plan = load_scenario(builtin_diagrams()["multi_collision"]).plan
    points = task_points(plan)
    assert points.shape == (len(plan.segments) + 1, 3)
    camera, target = camera_pose(points)
    assert target == pytest.approx([0.5875, -0.0125, 0.2725])    # the middle of the box of waypoints
    assert np.linalg.norm(camera - target) == pytest.approx(0.5 + 2 * 0.375)
    assert camera[0] > points[:, 0].max() and camera[2] > points[:, 2].max()


def test_a_circle_is_framed_whole():
    seg = SimpleNamespace(to=[0.62, 0.0, 0.35], circle_center=[0.52, 0.0, 0.35])
    points = task_points(SimpleNamespace(start=[0.62, 0.0, 0.35], segments=[seg]))
    assert points[:, 0].min() == pytest.approx(0.42) and points[:, 1].max() == pytest.approx(0.1)


@pytest.mark.parametrize("quiet", [True, False])
def test_only_a_live_view_announces_its_server(caplog, quiet):
    with caplog.at_level(logging.INFO, logger="drake"):
        meshcat = make_meshcat(quiet=quiet)
        assert logging.getLogger("drake").level == logging.INFO        # restored after a quiet start
    said = [r.getMessage() for r in caplog.records if "Meshcat listening" in r.getMessage()]
    assert said == ([] if quiet else [f"Meshcat listening for connections at {meshcat.web_url()}"])


def test_the_live_view_waits_for_enter(monkeypatch, capsys):
    from drake_avic.cli import _keep_meshcat_alive

    meshcat = make_meshcat(quiet=True)
    stdin = io.StringIO("\n")
    monkeypatch.setattr(sys, "stdin", stdin)
    _keep_meshcat_alive(meshcat)
    assert stdin.read() == ""                                   # the Enter was read
    assert f"Meshcat still at {meshcat.web_url()}; press Enter (or Ctrl-C) to quit" in capsys.readouterr().err
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))          # no terminal: EOF, returns at once
    _keep_meshcat_alive(meshcat)
