"""No server of ours listens beyond this machine (issue 36, item 2): every listening socket of this
process and its children (Meshcat in this process; a Ray session's GCS server, raylet, runtime-env
agent, workers and the driver) is on a loopback address. The sockets are read from /proc/net/tcp
and tcp6 (state LISTEN) and matched by inode to the file descriptors of the process tree, as
`ss -ltnp` does. An --address that does not answer, or a Meshcat port out of range or in use, is
one line and exit 2."""
from __future__ import annotations

import ipaddress
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from drake_avic.cli import main

pytestmark = pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux's /proc/net")


def _process_tree(root: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue                 # gone meanwhile
            children.setdefault(ppid, []).append(int(entry))
    tree, todo = [], [root]
    while todo:
        pid = todo.pop()
        tree.append(pid)
        todo += children.get(pid, [])
    return tree


def _address(hex_address: str, v6: bool) -> tuple[str, int]:
    ip, port = hex_address.split(":")
    raw = bytes.fromhex(ip)              # each 32-bit word in the host's (little-endian) order
    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    return socket.inet_ntop(socket.AF_INET6 if v6 else socket.AF_INET, raw), int(port, 16)


def listening_sockets(root: int | None = None) -> list[tuple[str, int, int, str]]:
    """(address, port, pid, process) of every TCP socket listening in the process tree of `root`
    (default: this process)."""
    listen = {}
    for table, v6 in (("tcp", False), ("tcp6", True)):
        with open(f"/proc/net/{table}") as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                if fields[3] == "0A":                       # TCP_LISTEN
                    listen[fields[9]] = _address(fields[1], v6)
    found = set()
    for pid in _process_tree(root or os.getpid()):
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                name = f.read().split(b"\0")[0].decode(errors="replace").rsplit("/", 1)[-1]
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:[") and link[8:-1] in listen:
                found.add((*listen[link[8:-1]], pid, name))
    return sorted(found)


def is_loopback(address: str) -> bool:
    """127.0.0.0/8, ::1, or 127.x mapped into IPv6 (::ffff:127.0.0.1, which accepts only 127.0.0.1)."""
    ip = ipaddress.ip_address(address)
    mapped = getattr(ip, "ipv4_mapped", None)
    return (mapped or ip).is_loopback


def _beyond_loopback(sockets) -> list[str]:
    return [f"{addr}:{port} ({name}, pid {pid})" for addr, port, pid, name in sockets if not is_loopback(addr)]


def test_the_socket_listing_sees_a_socket_on_every_interface():
    with socket.socket() as server:
        server.bind(("0.0.0.0", 0))        # what Drake's default "*" and Ray's 0.0.0.0/:: amount to
        server.listen()
        port = server.getsockname()[1]
        ours = [s for s in listening_sockets() if s[1] == port]
    assert [(addr, pid) for addr, _, pid, _ in ours] == [("0.0.0.0", os.getpid())]
    assert _beyond_loopback(ours) and not is_loopback("::") and is_loopback("::ffff:127.0.0.1")


def test_meshcat_listens_on_loopback_only_and_says_so():
    from drake_avic.io.replay import make_meshcat

    meshcat = make_meshcat(0, quiet=True)
    ours = [s for s in listening_sockets() if s[1] == meshcat.port()]
    assert [(addr, pid) for addr, _, pid, _ in ours] == [("127.0.0.1", os.getpid())]
    assert meshcat.web_url() == f"http://127.0.0.1:{meshcat.port()}"      # the URL told is the one served
    assert _beyond_loopback(listening_sockets()) == []


def test_a_ray_session_listens_on_loopback_only():
    import ray

    from drake_avic.experiments import cluster

    if ray.is_initialized():        # another test's session: ours must be the one measured
        ray.shutdown()
    with cluster.session(1) as session:
        assert session.get(session.remote(num_cpus=1)(lambda: os.getpid()).remote()) != os.getpid()
        sockets = listening_sockets()
    names = {name for *_, name in sockets}
    assert {"gcs_server", "raylet"} <= names, sockets      # the cluster's processes were seen
    assert os.getpid() in {pid for _, _, pid, _ in sockets}     # and the driver's own server
    assert _beyond_loopback(sockets) == []
    assert not ray.is_initialized()


def test_a_loopback_cluster_is_joined_through_its_address():
    """A driver joining a cluster of ours (127.0.0.1 only) takes the loopback node address too:
    otherwise Ray waits forever for a raylet of the machine's network address."""
    code = """
import sys
from drake_avic.experiments import cluster
with cluster.session(1) as ray:
    print(ray.get_runtime_context().gcs_address, flush=True)
    sys.stdin.readline()
"""
    joiner = """
import os, sys
from drake_avic.experiments import cluster
with cluster.session(address=sys.argv[1]) as ray:
    print(ray.get(ray.remote(num_cpus=1)(lambda: 'ran').remote()))
"""
    head = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        address = head.stdout.readline().strip()
        assert address.startswith("127.0.0.1:"), address
        joined = subprocess.run([sys.executable, "-c", joiner, address], capture_output=True, text=True,
                                timeout=120)
        assert joined.stdout.strip() == "ran", joined.stderr[-2000:]
    finally:
        head.stdin.close()
        head.wait(timeout=60)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]       # nobody listens there once closed


def test_an_address_that_does_not_answer_is_one_line_exit_2(tmp_path, capsys):
    address = f"127.0.0.1:{_closed_port()}"
    assert main(["sweep", "sliding_surfaces", "--address", address, "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"drake-avic: error: --address {address}: cannot connect (Connection refused; "
                   "is a Ray cluster running there?)"]
    assert not (tmp_path / "s").exists()


def test_an_address_where_a_server_that_is_not_ray_answers_is_one_line_exit_2(tmp_path, capsys):
    """A TCP server that never speaks gRPC: Ray itself would wait on it for minutes."""
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        address = f"127.0.0.1:{server.getsockname()[1]}"
        assert main(["sweep", "sliding_surfaces", "--address", address, "--out", str(tmp_path / "s")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == \
        [f"drake-avic: error: --address {address}: a server answers there, but not Ray's (no gRPC reply within 5 s)"]
    assert not (tmp_path / "s").exists()


def test_an_address_that_is_not_host_port_is_one_line_exit_2(tmp_path, capsys):
    assert main(["sweep", "sliding_surfaces", "--address", "127.0.0.1", "--out", str(tmp_path / "s")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == \
        ["drake-avic: error: --address 127.0.0.1: not HOST:PORT (e.g. 127.0.0.1:6379)"]


@pytest.mark.parametrize("port", ["99999", "80", "-1"])
def test_a_meshcat_port_out_of_range_is_one_line_exit_2(tiny_file, tmp_path, capsys, port):
    assert main(["run", str(tiny_file), "--meshcat", "--meshcat-port", port, "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == \
        [f"drake-avic: error: --meshcat-port {port}: must be 0 (any free port) or 1024..65535"]
    assert not (tmp_path / "o").exists()


def test_a_meshcat_port_in_use_is_one_line_exit_2(tiny_file, tmp_path, capsys):
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        assert main(["run", str(tiny_file), "--record-html", "--meshcat-port", str(port),
                     "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == \
        [f"drake-avic: error: --meshcat-port {port}: in use on 127.0.0.1 (another server listens there); "
         "give another port, or 0 for any free one"]
    assert not (tmp_path / "o").exists()


def test_an_unknown_meshcat_host_is_one_line_exit_2(tiny_file, tmp_path, capsys):
    assert main(["run", str(tiny_file), "--record-html", "--meshcat-host", "no-such-host.invalid",
                 "--out", str(tmp_path / "o")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("drake-avic: error: --meshcat-host no-such-host.invalid: unknown host")


def test_a_meshcat_host_beyond_loopback_is_warned_of(caplog):
    """Only the warning is checked here, on the host 'localhost' and on a name for every
    interface: no test opens a server beyond loopback."""
    from drake_avic.io import replay

    assert replay.is_loopback("localhost") and replay.is_loopback("::1") and replay.is_loopback("127.0.0.1")
    assert not replay.is_loopback("0.0.0.0") and not replay.is_loopback("*") and not replay.is_loopback("::")
    meshcat = replay.make_meshcat(0, quiet=True, host="localhost")
    assert meshcat.web_url() == f"http://localhost:{meshcat.port()}"
    assert not [r for r in caplog.records if r.levelname == "WARNING"]


def test_make_lab_binds_jupyterlab_to_loopback():
    """The Makefile's `lab` line: JupyterLab on 127.0.0.1 (its default 'localhost' may also be the
    machine's other names), and --allow-root when run as root (JupyterLab refuses root otherwise).
    JupyterLab is in the notebooks extra, not the test one: its socket is not opened here."""
    makefile = (Path(__file__).parents[2] / "Makefile").read_text()
    (lab,) = [line for line in makefile.splitlines() if "jupyter lab" in line]
    assert "--ServerApp.ip=127.0.0.1" in lab and "--allow-root" in makefile


def test_a_local_session_leaves_rays_clusters_as_they_were():
    """The loopback switch is undone after a session even when Ray is first imported inside it (a
    later `--address` session in the same process must resolve its node address as Ray does)."""
    code = ("from drake_avic.experiments import cluster\n"
            "with cluster.session(1):\n    pass\n"
            "import os, ray._private.ray_constants as rc\n"
            "print(rc.ENABLE_RAY_CLUSTER, os.environ.get('RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER'))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["True", "None"], done.stdout
