"""Meshcat for the replay: a server that says nothing unless a live view was asked for, and a
camera framed on the task instead of Meshcat's default view (the scene at a quarter of the frame).
"""
from __future__ import annotations

import errno
import ipaddress
import logging
import socket
from typing import Any, Sequence

import numpy as np

_logger = logging.getLogger(__name__)

# Seen from the front right and above (the arm's base is at the origin, the task in +x).
_VIEW_DIRECTION = np.array([1.0, -0.8, 0.7]) / np.linalg.norm([1.0, -0.8, 0.7])
_MIN_EXTENT_M = 0.3
# Meshcat listens on this machine only unless told otherwise (Drake's default, "*", is every interface).
DEFAULT_HOST = "127.0.0.1"


class MeshcatError(ValueError):
    """Meshcat cannot listen where asked (a port out of range or in use, an unknown host): one line."""


def meshcat_problem(port: int | None, host: str = DEFAULT_HOST) -> str | None:
    """Why Meshcat could not listen on `host`:`port` (one line), or None. Drake takes 0 (any free
    port) or 1024..65535 and would silently use another port for one above 65535; a port in use
    or a host that is not this machine's fails there with no reason given."""
    if port is not None and port != 0 and not 1024 <= port <= 65535:
        return f"--meshcat-port {port}: must be 0 (any free port) or 1024..65535"
    try:
        infos = socket.getaddrinfo(None if host == "*" else host, port or 0, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        return f"--meshcat-host {host}: unknown host ({exc.strerror})"
    if not port:
        return None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return f"--meshcat-port {port}: in use on {host} (another server listens there); " \
                       "give another port, or 0 for any free one"
            return f"--meshcat-host {host}: cannot listen there ({exc.strerror})"
    return None


def is_loopback(host: str) -> bool:
    """Whether `host` names only this machine's loopback addresses (127.0.0.1, ::1, localhost)."""
    if host == "*":
        return False
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except socket.gaierror:
        return False
    return all(ipaddress.ip_address(info[4][0].split("%")[0]).is_loopback for info in infos)


def make_meshcat(port: int | None = None, quiet: bool = False, host: str = DEFAULT_HOST) -> Any:
    """A pydrake `Meshcat` listening on `host` (default 127.0.0.1: this machine only; a warning
    for any other) at `port` (None: the first free one from 7000; 0: any free one). `quiet` keeps
    Drake from logging the 'Meshcat listening for connections' line, for a server that only
    records the replay and is gone when the run ends. Raises MeshcatError when it cannot listen."""
    from pydrake.geometry import Meshcat, MeshcatParams

    if problem := meshcat_problem(port, host):
        raise MeshcatError(problem)
    if not is_loopback(host):
        _logger.warning(f"--meshcat-host {host}: Meshcat listens beyond this machine; anyone who can "
                        "reach it sees the scene and can send it commands")
    params = MeshcatParams(host=host)
    if port is not None:
        params.port = port
    if ":" in host:                    # an IPv6 literal: Drake's URL would be http://::1:PORT
        params.web_url_pattern = "http://[{host}]:{port}"
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    if quiet:
        drake_log.setLevel(logging.WARNING)
    try:
        return Meshcat(params)
    except RuntimeError as exc:        # "Meshcat failed to open a websocket port.": in use meanwhile
        where = f"port {port}" if port else "a port from 7000 to 7999"
        raise MeshcatError(f"Meshcat could not listen on {host}, {where} ({exc})") from None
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
