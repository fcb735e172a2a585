"""The Ray layer every study runs on (`sweep`, `reproduce`): a local cluster on this machine by
default, or an existing cluster at an address. Each task runs in a Ray worker process (never a
fork of the driver, which may hold Meshcat or LCM threads) and builds its own diagrams: tasks
take plain data (scenario text, overrides, paths), since Drake diagrams cannot be pickled."""
from __future__ import annotations

import ipaddress
import os
import socket
from contextlib import contextmanager, nullcontext
from typing import Any, Callable, Iterator, Sequence

# How long an --address may take to accept a TCP connection before we say it does not answer.
CONNECT_TIMEOUT_S = 5.0
# Ray resolves a node address of 127.0.0.1 to the machine's network address (services.
# resolve_ip_for_localhost) unless "Ray clusters" are off, as Ray has them on Windows and macOS:
# then the node's address is the loopback one, and the GCS server, the raylet, the runtime-env
# agent, the workers and the driver all listen on 127.0.0.1 only (tests/sim/test_localhost_only.py).
_RAY_CLUSTERS_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


class ClusterError(ConnectionError):
    """An --address that does not answer, or is not HOST:PORT: one line, exit 2 from the CLI."""


def address_problem(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> str | None:
    """Why Ray at `address` cannot be joined (one line), or None: a HOST:PORT (or ray://HOST:PORT)
    must accept a TCP connection within `timeout_s`, where Ray itself would retry for minutes.
    Ray's own words ("auto", "local") are left to Ray."""
    if address in ("auto", "local"):
        return None
    target = address.removeprefix("ray://")
    host, sep, port_text = target.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        return f"--address {address}: not HOST:PORT (e.g. 127.0.0.1:6379)"
    try:
        with socket.create_connection((host, int(port_text)), timeout=timeout_s) as conn:
            if os.environ.get("RAY_USE_TLS", "0") not in ("", "0") or _speaks_grpc(conn):
                return None
        return f"--address {address}: a server answers there, but not Ray's (no gRPC reply within " \
               f"{timeout_s:g} s)"
    except socket.timeout:
        return f"--address {address}: no answer within {timeout_s:g} s (is a Ray cluster running there?)"
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        return f"--address {address}: cannot connect ({reason}; is a Ray cluster running there?)"


def _speaks_grpc(conn: socket.socket) -> bool:
    """Whether the server on `conn` answers the HTTP/2 connection preface with its SETTINGS frame,
    as Ray's GCS server (gRPC) does at once; anything else at the port would keep Ray waiting."""
    conn.sendall(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0]))
    head = b""
    try:
        while len(head) < 9 and (chunk := conn.recv(9 - len(head))):
            head += chunk
    except OSError:                 # the timeout, or a reset
        return False
    return len(head) == 9 and head[3] == 4          # frame type 4: SETTINGS


def _loopback_cluster(address: str) -> bool:
    """Whether the cluster at `address` (which answers) is on this machine's loopback only, as a
    local cluster of ours is: its host a loopback one and its port closed on the network address.
    The driver's node address must be the cluster's own (Ray waits for a matching raylet forever)."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        hosts = {info[4][0] for info in socket.getaddrinfo(host.strip("[]"), int(port), type=socket.SOCK_STREAM)}
        if not all(ipaddress.ip_address(h).is_loopback for h in hosts):
            return False
    except (OSError, ValueError):       # "auto", "local": Ray's own
        return False
    from ray._private.services import node_ip_address_from_perspective

    try:
        with socket.create_connection((node_ip_address_from_perspective(), int(port)), timeout=1.0):
            return False                # the port answers beyond loopback: a cluster on the network
    except OSError:
        return True


@contextmanager
def _loopback_node() -> Iterator[None]:
    """Ray's node address is 127.0.0.1 for the `ray.init` in the block (module docstring above)."""
    # Ray first, outside the variable: the flag restored afterwards is the one Ray has without it
    # (read after the variable, it would stay off for every later session of this process).
    import ray._private.ray_constants as ray_constants

    before = os.environ.get(_RAY_CLUSTERS_ENV)
    flag = ray_constants.ENABLE_RAY_CLUSTER
    os.environ[_RAY_CLUSTERS_ENV] = "0"            # read by the processes Ray starts
    ray_constants.ENABLE_RAY_CLUSTER = False        # read by this process's Ray
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = flag
        if before is None:
            os.environ.pop(_RAY_CLUSTERS_ENV, None)
        else:
            os.environ[_RAY_CLUSTERS_ENV] = before


@contextmanager
def session(workers: int | None = None, address: str | None = None) -> Iterator[Any]:
    """Ray for the block: joined at `address`, or a local cluster of `workers` CPUs (default: the
    machine's cores), shut down at the end. Inside a session already running (`reproduce` opens one
    for all its experiments) the block reuses it and leaves it running. A local cluster listens on
    127.0.0.1 only, its dashboard off; an `address` that does not answer raises ClusterError within
    CONNECT_TIMEOUT_S."""
    if address is not None and (problem := address_problem(address)):
        raise ClusterError(problem)
    with _loopback_node() if address is None or _loopback_cluster(address) else nullcontext():
        import ray

        running = ray.is_initialized()
        if not running:
            if address is not None:
                ray.init(address=address, log_to_driver=False, _node_ip_address="127.0.0.1")
            else:
                ray.init(num_cpus=workers or os.cpu_count(), include_dashboard=False, log_to_driver=False,
                         _node_ip_address="127.0.0.1")      # this machine only: never its network interface
    if running:
        yield ray
        return
    try:
        yield ray
    finally:
        ray.shutdown()


def imap_unordered(fn: Callable, items: Sequence, workers: int | None = None, address: str | None = None,
                   return_exceptions: bool = False) -> Iterator[tuple[int, Any]]:
    """(index, fn(item)) as the tasks finish, one CPU each. A task whose worker process dies is
    retried once (Ray's ``max_retries=1``); an exception raised by `fn` is not retried and is raised
    here, or with `return_exceptions` yielded in place of the result (a `ray.exceptions.RayError`)."""
    with session(workers, address) as ray:
        task = ray.remote(num_cpus=1, max_retries=1)(fn)
        pending = {task.remote(item): i for i, item in enumerate(items)}
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                i = pending.pop(ready[0])
                try:
                    result = ray.get(ready[0])
                except ray.exceptions.RayError as exc:
                    if not return_exceptions:
                        raise
                    result = exc
                yield i, result
        finally:                      # an error, Ctrl-C or the caller stopping early: cancel the rest
            for ref in pending:
                ray.cancel(ref, force=True)


def cpus() -> int:
    """The CPUs of the running session's cluster."""
    import ray

    return int(ray.cluster_resources().get("CPU", 0))
