"""NBV steps per second of the whole distributed system (launch.py task=train), by number of
explorers, with and without learning, side by side in one run, and where the CPU went.

Each configuration is one `python launch.py` run (its own local Ray) with one trajectory of
--steps steps per explorer, read back from its summary.json:
- steps/s: all explorers' steps / the longest trajectory's wall time (explorers run at once);
- x w=1: steps/s over that of the fewest workers with the same replay and thread policy;
- cpu/step: CPU seconds per step of an explorer's flying thread (mean over explorers): the
  per-step work, insensitive to other load on the machine (it grows only if the explorers
  slow each other down, e.g. through shared caches or oversubscribed threads);
- wait s: time explorers spent waiting on the learner's rate limiter (summed);
- updates/s: the learner's updates per second over its life in that run;
- cores: CPU cores used while every explorer flies (from /proc, all descendants of the run),
  split into explorers / learner / driver (supervisor) / Ray's own processes, and `other`,
  the rest of the machine (processes that are not ours: compare rows only when it is low).
`--ceiling` adds the same explorers as plain processes outside Ray (no learner, no supervisor,
frozen weights, same thread count): the best the system could do on this machine.
The cube initialisation is skipped (learner.initialisation.iterations=0) so runs compare the
steady state. The issue's table (frozen and paper replay, workers 1, 2, 4) and the ceiling:

    python benchmarks/bench_system.py --preset cpu --workers 1 2 4 --steps 12 --learning-steps 4 --ceiling
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

HZ = os.sysconf("SC_CLK_TCK")


class CpuSampler:
    """Samples, every `period` s, the CPU seconds of every descendant process of `root` (by
    command line) and of the whole machine (/proc/stat), so a time window can be cut out."""

    def __init__(self, root: int, period: float = 0.25):
        self.root, self.period = root, period
        self.samples: list[tuple[float, dict[int, tuple[str, float]], float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.time(), self._processes(), _machine_busy_s()))
            self._stop.wait(self.period)

    def _processes(self) -> dict[int, tuple[str, float]]:
        parents, info = {}, {}
        for name in os.listdir("/proc"):
            if not name.isdigit():
                continue
            try:
                stat = open(f"/proc/{name}/stat").read()
                command = open(f"/proc/{name}/cmdline").read().replace("\0", " ")
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            parents[int(name)] = int(fields[1])
            info[int(name)] = (command, (int(fields[11]) + int(fields[12])) / HZ)
        ours = {}
        for pid in info:
            chain = pid
            while chain not in (0, 1, self.root) and chain in parents:
                chain = parents[chain]
            if chain == self.root and pid != os.getpid():
                ours[pid] = info[pid]
        return ours

    def cores(self, began: float, ended: float) -> dict[str, float]:
        """Mean cores used in [began, ended] by category (processes alive at both ends)."""
        inside = [s for s in self.samples if began <= s[0] <= ended]
        if len(inside) < 2:
            return {}
        (t0, first, busy0), (t1, last, busy1) = inside[0], inside[-1]
        span = t1 - t0
        out = {"explorers": 0.0, "learner": 0.0, "driver": 0.0, "ray": 0.0}
        for pid, (command, cpu) in last.items():
            if pid in first:
                out[_category(command)] += (cpu - first[pid][1]) / span
        out["other"] = max(0.0, (busy1 - busy0) / span - sum(out.values()))
        return out


def _category(command: str) -> str:
    if "ExplorerActor" in command or "multiprocessing" in command:
        return "explorers"
    if "LearnerActor" in command:
        return "learner"
    if "launch.py" in command:
        return "driver"
    return "ray"


def _machine_busy_s() -> float:
    fields = open("/proc/stat").readline().split()[1:]
    values = [int(v) for v in fields]
    idle = values[3] + values[4]
    return (sum(values[:8]) - idle) / HZ


def _row(workers: int, mode: str, trajectories: list[dict], learner: dict, threads, cores=None,
         wall_s: float = 0.0) -> dict:
    steps_done = sum(t["steps"] for t in trajectories)
    longest = max(t["seconds"] for t in trajectories)
    return {"workers": workers, "mode": mode, "threads": threads, "steps": steps_done, "seconds": longest,
            "steps_per_s": steps_done / longest,
            "cpu_per_step": sum(t["thread_cpu_s"] / t["steps"] for t in trajectories) / len(trajectories),
            "wait_s": sum(t.get("wait_s", 0.0) for t in trajectories),
            "updates": sum((learner.get("updates") or {}).values()),
            "updates_per_s": learner.get("updates_per_s") or 0.0, "cores": cores or {}, "wall_s": wall_s}


def _flying_window(trajectories: list[dict]) -> tuple[float, float]:
    """While every explorer flies (a trajectory's start and end are stamped by its explorer)."""
    return max(t["began_at"] for t in trajectories), min(t["ended_at"] for t in trajectories)


def run_once(preset: str, workers: int, steps: int, replay: str, folder: Path, timeout: float,
             threads: int | None) -> dict:
    command = [sys.executable, "launch.py", f"preset={preset}", f"workers={workers}", f"explorer.steps={steps}",
               f"replay={replay}", "budget.trajectories=1", "budget.minutes=null", "train.progress=false",
               "train.log_coverage=false", "learner.initialisation.iterations=0", f"run_dir={folder}"]
    if threads is not None:
        command.append(f"ray.explorer_threads={threads}")
    began = time.monotonic()
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with CpuSampler(process.pid) as sampler:
        try:
            _, stderr = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            raise
    if process.returncode:
        raise RuntimeError(f"{shlex.join(command)} failed:\n{stderr[-2000:]}")
    summary = json.loads((folder / "summary.json").read_text())
    trajectories = summary["trajectories"]
    return _row(workers, replay, trajectories, summary["learner"] or {}, summary.get("explorer_threads"),
                sampler.cores(*_flying_window(trajectories)), time.monotonic() - began)


class _FrozenLink:
    """A learner that never trains (version 0, the seed's fresh weights): the explorer outside Ray."""

    def __init__(self, models, seed: int):
        from models.networks import Networks

        self._weights = Networks.fresh(models, seed).state_dicts()

    def status(self) -> dict:
        return {"version": 0, "may_insert": True}

    def weights(self) -> tuple[int, dict]:
        return 0, self._weights


def _plan(preset: str, workers: int, steps: int, folder: Path, threads: int | None):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from macarons_launch.plan import plan_of

    overrides = [f"preset={preset}", f"workers={workers}", f"explorer.steps={steps}", "replay=frozen",
                 "train.log_coverage=false", f"run_dir={folder}"]
    if threads is not None:
        overrides.append(f"ray.explorer_threads={threads}")
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        cfg = compose("config", overrides=overrides)
    return plan_of(OmegaConf.to_container(cfg, resolve=True), folder, False, "train")


def _fly_alone(spec, explorer_id: int, barrier, results) -> None:
    from workers.service import ExplorerService

    service = ExplorerService(spec, explorer_id, _FrozenLink(spec.models, spec.seed))
    service._scene(service.share[0])           # scenes built before the common start
    barrier.wait()
    (summary,) = service.run(1)
    service.close()
    results.put(summary)


def run_outside_ray(preset: str, workers: int, steps: int, folder: Path, threads: int | None) -> dict:
    """The ceiling: `workers` ExplorerServices as plain processes (no Ray, no learner, no
    supervisor), started together once every scene is built, each writing its memory group."""
    import multiprocessing

    from macarons_launch.memory import open_memory

    began = time.monotonic()
    plan = _plan(preset, workers, steps, folder, threads)
    folder.mkdir(parents=True, exist_ok=True)
    open_memory(plan, "train")
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(workers), context.Queue()
    processes = [context.Process(target=_fly_alone, args=(plan.explorer, i, barrier, results)) for i in range(workers)]
    # As Ray does for its actors: BLAS/OpenMP pools of one thread (torch's count is spec.threads).
    saved = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"
    with CpuSampler(os.getpid()) as sampler:
        for process in processes:
            process.start()
        if saved is None:
            os.environ.pop("OMP_NUM_THREADS")
        else:
            os.environ["OMP_NUM_THREADS"] = saved
        summaries = [results.get(timeout=3600) for _ in processes]
        for process in processes:
            process.join()
    return _row(workers, "no Ray", summaries, {}, plan.explorer.threads, sampler.cores(*_flying_window(summaries)),
                time.monotonic() - began)


def _print_table(rows: list[dict]) -> None:
    print(f"{'mode':>8} {'workers':>7} {'threads':>7} {'steps':>5} {'steps/s':>8} {'x w=1':>6} {'cpu/step':>8} "
          f"{'wait s':>7} {'updates':>7} {'upd/s':>6} | cores: {'expl':>5} {'learn':>5} {'drive':>5} {'ray':>5} "
          f"{'other':>5} | {'wall s':>6}")
    for row in rows:
        base = min((r for r in rows if (r["mode"], r["threads_policy"], r["repeat"]) ==
                    (row["mode"], row["threads_policy"], row["repeat"])),
                   key=lambda r: r["workers"])
        c = row["cores"]
        cells = " ".join(f"{c.get(k, float('nan')):>5.2f}" for k in ("explorers", "learner", "driver", "ray", "other"))
        print(f"{row['mode']:>8} {row['workers']:>7} {row['threads']!s:>7} {row['steps']:>5} "
              f"{row['steps_per_s']:>8.3f} "
              f"{row['steps_per_s'] / base['steps_per_s']:>6.2f} {row['cpu_per_step']:>8.3f} {row['wait_s']:>7.1f} "
              f"{row['updates']:>7} {row['updates_per_s']:>6.2f} |        {cells} | {row['wall_s']:>6.0f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--steps", type=int, default=12, help="steps per explorer, frozen weights")
    parser.add_argument("--learning-steps", type=int, default=4, help="steps per explorer, learning")
    parser.add_argument("--learning", default="paper", help="replay group of the learning runs")
    parser.add_argument("--no-learning", action="store_true", help="frozen runs only")
    parser.add_argument("--ceiling", action="store_true", help="also the explorers as plain processes, no Ray")
    parser.add_argument("--threads", type=int, nargs="+", default=[None],
                        help="ray.explorer_threads (torch threads per explorer); default: the config's policy")
    parser.add_argument("--repeat", type=int, default=1, help="the whole table this many times, interleaved")
    parser.add_argument("--timeout", type=float, default=1800)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        modes = [("frozen", args.steps)] + ([] if args.no_learning else [(args.learning, args.learning_steps)])
        for repeat in range(args.repeat):
            for threads in args.threads:
                for replay, steps in modes:
                    for workers in args.workers:
                        folder = Path(scratch) / f"{replay}_{workers}_{threads}_{repeat}"
                        row = run_once(args.preset, workers, steps, replay, folder, args.timeout, threads)
                        rows.append({**row, "threads_policy": threads, "repeat": repeat})
                        print(f"  done: {row}", file=sys.stderr, flush=True)
                if args.ceiling:
                    for workers in args.workers:
                        folder = Path(scratch) / f"ceiling_{workers}_{threads}_{repeat}"
                        row = run_outside_ray(args.preset, workers, args.steps, folder, threads)
                        rows.append({**row, "threads_policy": threads, "repeat": repeat})
                        print(f"  done: {row}", file=sys.stderr, flush=True)
    print(f"command: {shlex.join([sys.executable, *sys.argv])}")
    print(f"preset {args.preset}, {os.cpu_count()} cores; steps/s are wall-clock (noisy on a shared machine: "
          f"compare ratios within one table, and only rows whose `other` cores are low)")
    _print_table(rows)


if __name__ == "__main__":
    main()
