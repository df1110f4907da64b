"""A real two-node Ray cluster on this machine, a tiny training run on it, and the SIGKILL of the
second node's raylet mid-run (issue 15, part 2).

The head (`ray start --head --node-ip-address=127.0.0.1`, custom resource `learner_node`) holds
the learner; a second node (`ray start --address=127.0.0.1:PORT`, resource `explorer_node`) holds
the explorers (`ray.learner_resources` / `ray.explorer_resources`). Once every explorer has
committed `--kill-after` steps, the second node's raylet is SIGKILLed; `--replace-after` seconds
later a replacement node with the same resources joins, where Ray restarts the explorers. The
bench then checks that the run finished its budget, that no step committed before the kill was
lost (commit tables before / after, `python -m memory_store.check`), and where each actor ran
(the raylet each actor process is a child of). Prints the numbers and the command.

Every Ray process it starts belongs to its own --temp-dir and ports, under a token of its own
(RAY_AUTH_TOKEN): at the end it stops those processes by pid and nothing else (not `ray stop`,
which would stop every Ray session of the machine).

`ray start` replaces a loopback --node-ip-address with the machine's outward address unless Ray
believes no cluster can form, and then refuses to start a second node; the bench runs Ray's own
command line with that replacement switched off (RAY_CLI below), so both nodes listen on
127.0.0.1 only.

    python benchmarks/bench_ray_cluster.py [--steps 6] [--trajectories 2] [--kill-after 2]
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RAY_CLI = ("import sys, ray._private.services as services; services.resolve_ip_for_localhost = lambda host: host; "
           "from ray.scripts.scripts import main; sys.argv[0] = 'ray'; main()")
AGENT_PORTS = ("--node-manager-port", "--object-manager-port", "--dashboard-agent-listen-port",
               "--dashboard-agent-grpc-port", "--runtime-env-agent-port", "--metrics-export-port")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def ray_start(env: dict, *args: str) -> float:
    """`ray start <args>` with ports of its own; returns its seconds."""
    ports = [f"{flag}={free_port()}" for flag in AGENT_PORTS]
    began = time.monotonic()
    done = subprocess.run([sys.executable, "-c", RAY_CLI, "start", "--disable-usage-stats", *ports, *args], env=env,
                          capture_output=True, text=True, timeout=300)
    if done.returncode:
        raise RuntimeError(f"ray start {' '.join(args)} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return time.monotonic() - began


def processes() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, command line) of every process."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        out[int(entry.name)] = (parent, command)
    return out


def raylets(temp_dir: Path) -> set[int]:
    return {pid for pid, (_, command) in processes().items() if "/raylet " in command and str(temp_dir) in command}


def cluster_processes(temp_dir: Path) -> set[int]:
    """Every process of the cluster: those naming its temp dir, and their descendants (actors)."""
    table = processes()
    ours = {pid for pid, (_, command) in table.items() if str(temp_dir) in command}
    grown = True
    while grown:
        children = {pid for pid, (parent, _) in table.items() if parent in ours} - ours
        ours |= children
        grown = bool(children)
    return ours - {os.getpid()}


def actors_under(raylet_pids: set[int]) -> dict[str, int]:
    """Actor processes (ray::ExplorerActor / ray::LearnerActor) whose parent is one of the raylets."""
    counts = {"ExplorerActor": 0, "LearnerActor": 0}
    for _, (parent, command) in processes().items():
        for name in counts:
            if parent in raylet_pids and command.startswith(f"ray::{name}"):
                counts[name] += 1
    return counts


def committed(memory: Path) -> dict[tuple[int, int], int]:
    """(explorer, trajectory) -> committed steps, from the commit tables."""
    from memory_store import MemoryStore
    from memory_store import layout

    if not memory.exists():
        return {}
    try:
        store = MemoryStore.open(str(memory), read_only=True)
        out = {}
        for explorer in store.explorer_ids():
            table = store.read_commit_table(explorer)[:-1]
            for row in table[table[:, layout.TRAJECTORY] >= 0]:
                out[(explorer, int(row[layout.TRAJECTORY]))] = int(row[layout.COMMITTED])
        return out
    except Exception:          # the memory is being created: not readable yet
        return {}


def stop(pids: set[int]) -> int:
    """SIGTERM, then SIGKILL after 10 s, to exactly these processes; returns how many were left."""
    for pid in pids:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() for p in pids):
        time.sleep(0.5)
    left = {p for p in pids if Path(f"/proc/{p}").exists()}
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return len(left)


def launch_command(args, gcs: int, run_dir: Path) -> list[str]:
    return [sys.executable, "launch.py", "preset=tiny", f"workers={args.workers}", f"explorer.steps={args.steps}",
            f"budget.trajectories={args.trajectories}", "budget.minutes=30", "replay=light", "train.progress=false",
            "train.log_coverage=false", "evaluation.diagnostics_every=0", "memory.slots_per_explorer=8",
            "explorer.device=cpu", "learner.device=cpu", f"ray.address=127.0.0.1:{gcs}",
            "ray.explorer_resources={explorer_node: 1}", "ray.learner_resources={learner_node: 1}",
            f"run_dir={run_dir}"]


def fly(args, env: dict, gcs: int, temp_dir: Path, run_dir: Path, numbers: dict) -> subprocess.Popen:
    """The run, the kill of the explorers' node once each committed args.kill_after steps, the
    replacement node; returns the finished launch process."""
    head = raylets(temp_dir)
    numbers["worker node start s"] = ray_start(env, f"--address=127.0.0.1:{gcs}", "--node-ip-address=127.0.0.1",
                                               f"--num-cpus={args.cpus}", f"--temp-dir={temp_dir}",
                                               f'--resources={{"explorer_node": {args.workers}}}')
    worker = raylets(temp_dir) - head
    log = open(run_dir.parent / "launch.log", "w")
    began = time.monotonic()
    run = subprocess.Popen(launch_command(args, gcs, run_dir), cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    memory = run_dir / "memory.zarr"
    while run.poll() is None:
        steps = committed(memory)
        if len(steps) >= args.workers and all(steps.get((e, 0), 0) >= args.kill_after for e in range(args.workers)):
            break
        time.sleep(0.5)
    numbers["before kill: actors on head / worker node"] = (actors_under(head), actors_under(worker))
    before, killed_at = committed(memory), time.monotonic()
    numbers["steps committed before the kill"] = sum(before.values())
    for pid in worker:
        os.kill(pid, signal.SIGKILL)
    numbers["kill at s"] = killed_at - began
    time.sleep(args.replace_after)
    numbers["replacement node start s"] = ray_start(env, f"--address=127.0.0.1:{gcs}", "--node-ip-address=127.0.0.1",
                                                    f"--num-cpus={args.cpus}", f"--temp-dir={temp_dir}",
                                                    f'--resources={{"explorer_node": {args.workers}}}')
    replacement = raylets(temp_dir) - head - worker
    recovered, placed = None, None
    while run.poll() is None and time.monotonic() - began < args.timeout:
        now = committed(memory)
        if recovered is None and sum(now.values()) > sum(before.values()):
            recovered = time.monotonic() - killed_at
            placed = actors_under(replacement)
        time.sleep(0.5)
    if run.poll() is None:
        run.terminate()
        run.wait(60)
    numbers["run s"] = time.monotonic() - began
    numbers["first new commit after the kill s"] = recovered
    numbers["after: actors on replacement node"] = placed
    numbers["before"] = before
    return run


def check(args, run: subprocess.Popen, run_dir: Path, numbers: dict) -> bool:
    after = committed(run_dir / "memory.zarr")
    before = numbers.pop("before")
    lost = {key: (steps, after.get(key, 0)) for key, steps in before.items() if after.get(key, 0) < steps}
    checked = subprocess.run([sys.executable, "-m", "memory_store.check", str(run_dir / "memory.zarr")], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {}
    finished = summary.get("finished_trajectories", {})
    numbers.update({"launch exit status": run.returncode, "reason": summary.get("reason"),
                    "finished trajectories per explorer": finished, "restarts": summary.get("restarts"),
                    "steps committed at the end": sum(after.values()),
                    "trajectories in the memory (explorer, trajectory): steps": dict(sorted(after.items())),
                    "committed steps lost": lost, "memory_store.check exit status": checked.returncode})
    print(checked.stdout.strip()[-1500:])
    return (run.returncode == 0 and summary.get("reason") == "budget" and not lost and checked.returncode == 0
            and all(finished.get(str(e)) == args.trajectories for e in range(args.workers)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--trajectories", type=int, default=2)
    parser.add_argument("--kill-after", type=int, default=2, help="steps each explorer commits before the kill")
    parser.add_argument("--replace-after", type=float, default=5.0, help="seconds from the kill to the new node")
    parser.add_argument("--cpus", type=int, default=2, help="--num-cpus of each node")
    parser.add_argument("--timeout", type=float, default=900.0)
    args = parser.parse_args()
    temp_dir = Path(tempfile.mkdtemp(prefix="mrc", dir="/tmp"))        # short: Ray's socket paths must fit
    run_dir = temp_dir / "run" / "r"
    run_dir.parent.mkdir(parents=True)
    env = {key: value for key, value in os.environ.items() if key != "RAY_ADDRESS"}
    env.update({"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32),
                "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))})
    gcs, numbers, ok = free_port(), {}, False
    try:
        numbers["head start s"] = ray_start(env, "--head", "--node-ip-address=127.0.0.1", f"--port={gcs}",
                                            f"--num-cpus={args.cpus}", f"--temp-dir={temp_dir}",
                                            "--include-dashboard=false", f"--dashboard-port={free_port()}",
                                            '--resources={"learner_node": 1}')
        run = fly(args, env, gcs, temp_dir, run_dir, numbers)
        ok = check(args, run, run_dir, numbers)
    finally:
        numbers["cluster processes left running, stopped by SIGKILL"] = stop(cluster_processes(temp_dir))
        log = run_dir.parent / "launch.log"
        if not ok and log.exists():
            print(log.read_text()[-6000:])
        shutil.rmtree(temp_dir, ignore_errors=True)
    for key, value in numbers.items():
        print(f"{key}: {value}")
    print("launch command:", shlex.join(launch_command(args, 0, Path("<run_dir>"))).replace("127.0.0.1:0",
                                                                                               "127.0.0.1:<PORT>"))
    print("command:", shlex.join([sys.executable, *sys.argv]))
    print("PASSED" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
