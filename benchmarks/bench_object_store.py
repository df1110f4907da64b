"""The memory on an object store against the local disk: the same flown trajectory written to a
LocalStore and to S3 (moto's server, a process of its own on 127.0.0.1, so every request is
real HTTP on loopback), then sampled with the learner's kinds.

    python benchmarks/bench_object_store.py --preset cpu --steps 20 --content-cache /tmp/bench_cache

Content: benchmarks/bench_memory.fly (the explorer's own parts). Per store:
- bytes: what the store holds after one trajectory (local: the files; S3: the objects listed);
- write wait: what the explorer waits in write_step per step with the background writer (the
  preset's), a step of --explorer-ms of work between steps as the explorer's own computing; and
  the synchronous writer's time per step (what storing a step costs, all in the caller);
- sampled batches: the learner's kinds at the cpu preset's batch sizes, newest items included
  as the learner has them, `--batches` calls of sample() --latency-ms apart (a learner update's
  time), with the prefetch (memory.prefetch_depth 2) and without (0). Median and max ms.
moto is a Python server on this machine: a real object store is farther (milliseconds per
request more) but serves requests in parallel; what the prefetch and the background writer
hide here they hide there as long as a batch's reads fit in an update's time.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from bench_memory import fly, preset, tree_bytes, write_trajectory
from learner.replay import sampling_kinds
from macarons_contracts.step_record import explorer_schema, macarons_store_settings
from memory_store import MemorySampler, MemoryStore

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # the tests' S3 server helper
from tests.moto_s3 import BUCKET, s3_server  # noqa: E402


def sampled(url, kinds, batches: dict, count: int, prefetch: int, latency_ms: float) -> dict:
    """kind -> ms of each of `count` sample() calls, latency_ms apart."""
    out = {}
    with MemorySampler(MemoryStore.open(url, read_only=True), kinds, seed=0, prefetch_depth=prefetch,
                       batch_timeout_s=120) as sampler:
        for name in kinds:
            sampler.sample(name, int(batches[name]))         # the first starts the prefetch thread
            times = []
            for _ in range(count):
                time.sleep(latency_ms / 1e3)
                t0 = time.perf_counter()
                sampler.sample(name, int(batches[name]))
                times.append(1e3 * (time.perf_counter() - t0))
            out[name] = np.array(times)
    return out


def measure(url, store_bytes, content, args) -> dict:
    start, records, schema, settings, kinds, batches = content
    t0 = time.perf_counter()
    write_trajectory(MemoryStore.create(url, schema, settings), start, records, explorer=0)
    sync_ms = 1e3 * (time.perf_counter() - t0) / len(records)
    store = MemoryStore.open(url)
    t0 = time.perf_counter()
    waits = write_trajectory(store, start, records, explorer=1, background=True, explorer_ms=args.explorer_ms)
    background_s = time.perf_counter() - t0
    result = {"bytes": store_bytes(url), "sync_ms": sync_ms, "waits": np.array(waits), "background_s": background_s}
    for prefetch in (2, 0):
        result[f"prefetch {prefetch}"] = sampled(url, kinds, batches, args.batches, prefetch, args.latency_ms)
    return result


def flown(args) -> tuple:
    """(start, records, schema, settings, kinds, batch sizes) of the benchmark's trajectory."""
    start, records, config, models, scene, _ = fly(args.preset, args.steps, cache=args.content_cache)
    return (start, records, explorer_schema(config, models, scene.height, scene.width),
            macarons_store_settings(config, scene.height, scene.width, slots_per_explorer=2, preset=args.preset),
            sampling_kinds(models.depth.num_sources), preset("cpu")["learner"]["batch"])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--explorer-ms", type=float, default=400.0, help="the explorer's own work per step")
    parser.add_argument("--batches", type=int, default=30, help="sample() calls per kind, store and prefetch")
    parser.add_argument("--latency-ms", type=float, default=100.0, help="time between sample() calls")
    parser.add_argument("--content-cache", default=None, help="folder keeping the flown trajectory between runs")
    args = parser.parse_args(argv)
    print(f"command: python {' '.join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])}")
    torch.set_num_threads(1)
    content = flown(args)
    workdir = Path(tempfile.mkdtemp(prefix="bench_object_store_"))
    try:
        results = {"local disk": measure(workdir / "memory.zarr", lambda u: tree_bytes(u)[0], content, args)}
        with s3_server() as endpoint:
            print(f"S3: moto server at {endpoint}")
            results["S3 (moto, loopback)"] = measure(f"s3://{BUCKET}/bench/memory.zarr",
                                                     lambda u: MemoryStore.open(u).stored_bytes(), content, args)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    report(results, args, len(content[1]))


def report(results: dict, args, steps: int) -> None:
    names = list(results)
    print(f"content: {args.preset} preset, 2 trajectories of {steps} steps (explorers 0 and 1)")
    print(f"{'':44s} | " + " | ".join(f"{n:>22s}" for n in names))
    rows = [("stored MB", lambda r: f"{r['bytes'] / 1e6:.3f}"),
            ("synchronous write_step, ms per step", lambda r: f"{r['sync_ms']:.1f}"),
            ("background write_step wait, median / max ms", lambda r: f"{np.median(r['waits']):.2f} / "
                                                                        f"{r['waits'].max():.2f}"),
            (f"trajectory with {args.explorer_ms:.0f} ms of work per step, s", lambda r: f"{r['background_s']:.2f}")]
    for prefetch in (2, 0):
        for kind in results[names[0]][f"prefetch {prefetch}"]:
            rows.append((f"sample() {kind}, prefetch {prefetch}, median / max ms",
                         lambda r, k=kind, p=prefetch: f"{np.median(r[f'prefetch {p}'][k]):.1f} / "
                                                       f"{r[f'prefetch {p}'][k].max():.1f}"))
    for label, cell in rows:
        print(f"{label:44s} | " + " | ".join(f"{cell(results[n]):>22s}" for n in names))
    print(f"({args.batches} sample() calls per row, {args.latency_ms:.0f} ms apart; bytes ratio S3 / local "
          f"{results[names[1]]['bytes'] / results[names[0]]['bytes']:.4f})")


if __name__ == "__main__":
    main()
