"""A local run's Ray listens on the loopback interface only.

A driver process started here runs the project's local Ray start (macarons_launch.ray_local.start_local_ray)
and one actor; then every listening TCP socket owned by that driver or a process below it (GCS,
raylet, dashboard and runtime-env agents, monitors, workers) is read from /proc: the sockets of
/proc/net/tcp and tcp6 matched by inode with each process's /proc/<pid>/fd. No other process of
the machine is looked at.
"""

import ipaddress
import os
import select
import signal
import socket
import subprocess
import sys
import time

from macarons_launch.processes import descendants
from system_config import ROOT

DRIVER = """
import os, sys
import ray
from macarons_launch.ray_local import start_local_ray

start_local_ray(1)


@ray.remote(num_cpus=0)
class Probe:
    def pid(self):
        return os.getpid()


probe = Probe.remote()
print(ray.get(probe.pid.remote()), flush=True)
sys.stdin.read()  # until the test closes stdin
ray.shutdown()
"""


def process_tree(root: int) -> dict[int, str]:
    """pid -> command line of root and every process below it."""
    out = {}
    for pid in [root] + [p["pid"] for p in descendants(root)]:
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                out[pid] = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
    return out


def socket_inodes(pid: int) -> set[int]:
    inodes = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return inodes
    for fd in fds:
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(int(link[len("socket:["):-1]))
    return inodes


def listening_tcp() -> dict[int, tuple[str, int]]:
    """inode -> (address, port) of every listening TCP socket of the machine (IPv4 and IPv6)."""
    out = {}
    for table, family in (("tcp", socket.AF_INET), ("tcp6", socket.AF_INET6)):
        with open(f"/proc/net/{table}") as f:
            next(f)
            for line in f:
                fields = line.split()
                if fields[3] != "0A":  # TCP_LISTEN
                    continue
                address, port = fields[1].split(":")
                raw = bytes.fromhex(address)
                # The kernel prints each 32-bit word of the address in host (little-endian) order.
                raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
                out[int(fields[9])] = (socket.inet_ntop(family, raw), int(port, 16))
    return out


def is_loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    if ip.version == 6 and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def test_the_parsing_tells_loopback_from_every_interface():
    with (socket.socket(socket.AF_INET, socket.SOCK_STREAM) as a,
          socket.socket(socket.AF_INET6, socket.SOCK_STREAM) as b):
        a.bind(("127.0.0.1", 0))
        b.bind(("::", 0))
        a.listen()
        b.listen()
        table = listening_tcp()
        mine = {table[i] for i in socket_inodes(os.getpid()) if i in table}
        assert mine == {("127.0.0.1", a.getsockname()[1]), ("::", b.getsockname()[1])}
    assert is_loopback("127.0.0.1") and is_loopback("::ffff:127.0.0.1") and is_loopback("::1")
    assert not is_loopback("::") and not is_loopback("0.0.0.0") and not is_loopback("192.0.2.2")


def test_a_local_ray_listens_on_loopback_only():
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("RAY_ADDRESS", None)
    driver = subprocess.Popen([sys.executable, "-c", DRIVER], cwd=ROOT, env=env, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    seen: dict[int, str] = {}
    try:
        ready, _, _ = select.select([driver.stdout], [], [], 180)
        line = driver.stdout.readline() if ready else ""
        assert line.strip().isdigit(), f"the driver did not start its Ray and actor (exit {driver.poll()})"
        actor = int(line)
        sockets: dict[tuple[int, int], tuple[str, int]] = {}   # (pid, inode) -> (address, port)
        for _ in range(4):  # agents open their ports while they start: look several times
            tree = process_tree(driver.pid)
            seen.update(tree)
            table = listening_tcp()
            for pid in tree:
                sockets.update({(pid, i): table[i] for i in socket_inodes(pid) if i in table})
            time.sleep(1.0)
    finally:
        driver.stdin.close()
        try:
            driver.wait(timeout=60)
        except subprocess.TimeoutExpired:
            driver.kill()
            driver.wait()
        for pid in seen:  # only what this driver started, and only if ray.shutdown left it
            if pid != driver.pid and pid in process_tree(pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
    names = " ".join(seen.values())
    for part in ("gcs_server", "raylet", "DashboardAgent", "RuntimeEnvAgent"):
        assert part in names, f"no {part} below the driver: {sorted(seen.values())}"
    owners = {pid for pid, _ in sockets}
    # The test has something to look at: the GCS, the raylet, the actor and the driver listen.
    for pid, part in ((actor, "actor"), (driver.pid, "driver")):
        assert pid in owners, f"the {part} has no listening socket"
    for part in ("gcs_server", "raylet"):
        assert any(part in seen[pid] for pid in owners), f"the {part} has no listening socket"
    off = sorted((seen[pid][:60], address, port) for (pid, _), (address, port) in sockets.items()
                 if not is_loopback(address))
    assert not off, f"listening off the loopback interface: {off}"
