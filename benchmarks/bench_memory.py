"""Memory store with the explorer's real schema: write throughput vs numpy.save, bytes per
trajectory, ms per sampled batch.

    python benchmarks/bench_memory.py                     # paper preset write/bytes, cpu preset sampling
    python benchmarks/bench_memory.py --steps 30 --repeats 3

Content is one trajectory flown through a scene by the explorer's own loop
(workers.explorer.Explorer: its phases perceive, decide, fly, supervise and record, down to
build_step_record, the explorer's record byte for byte), with the substitutions below put in
through its seams (BenchExplorer: depth_source, occupancy, choose), so every array compresses
like the real thing:
- scene, camera, explorer and models settings from conf/preset/<preset>.yaml (paper:
  456x256, n = 4 frames per step, 100k proxies, 4096 occupancy queries, 7 x 14 history
  bins) on the procedural castle; RGB rendered by the scenes renderer;
- depth "network-like": the rendered depth blurred (a network's output is smooth), times a
  smooth 3 % error field and 0.2 % pixel noise, sky at d_max (the network's far planes,
  discarded as unusable like NetworkDepth does), fed to Reconstruction.perceive /
  integrate / refill (edge-filtered back-projection into S_t, carving counts, camera
  histories, S'_t) and the explorer's supervised queries;
- occupancy: running the occupancy network on 100k proxies per step is too slow on this
  CPU, so a stand-in field is derived from the carving state at the step's start (carved
  empty 0.03, carved occupied 0.9, never seen 0.5) plus a smooth spatial wave (+-0.1) and
  per-proxy noise (0.01), a continuous float16 field like a network's;
- planning: the coverage network is replaced by counting, per candidate pose (valid
  neighbours, unvisited first), the proxies in its frustum whose stand-in occupancy is
  above the threshold and that were never seen (the quantity the network predicts);
- weights version: step // 10 (as if the learner sent new weights every 10 steps).
numpy.save writes the same arrays (one .npy per array per step) to the same disk.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import torch
import zarr
from omegaconf import OmegaConf
from scipy.ndimage import gaussian_filter

from learner.replay import sampling_kinds
from memory_store import MemorySampler, MemoryStore, MemoryWriter, TrajectoryMeta, layout
from models.config import ModelsConfig
from scenes.camera import project
from scenes.config import ScenesConfig
from scenes.scene import load_scenes
from workers.config import ExplorerConfig
from workers.depth_source import DepthSource
from workers.explorer import Cursor, Explorer
from workers.reconstruction import Reconstruction
from macarons_contracts.step_record import (SHIPPED_CODECS, MemoryCodecs, StepRecord, Trajectory0, _blosc, blosc_codecs,
                                            explorer_schema, macarons_store_settings)
from memory_store.schema import Codec

ROOT = Path(__file__).resolve().parents[1]

# Alternatives to the shipped codecs, for the trade-off table.
ALTERNATIVES = {
    "lz4 (fastest)": blosc_codecs("lz4", 1, predictors=False),
    "zstd 1, no predictors": blosc_codecs("zstd", 1, predictors=False),
    "zstd 3 + predictors": blosc_codecs("zstd", 3, predictors=True),
    "compact (zstd 19)": MemoryCodecs(
        images=Codec(compressor="zstd", level=19, predictor="greendelta", transpose=(2, 0, 1)),
        depth=Codec(compressor="zstd", level=19, predictor="bitdelta"),
        cloud=Codec(compressor="zstd", level=19),
        bits=_blosc("zstd", 9, "bitshuffle"), records=_blosc("zstd", 9, "shuffle"),
        default=_blosc("zstd", 9, "shuffle")),
}


def preset(name: str) -> dict:
    return OmegaConf.to_container(OmegaConf.load(ROOT / f"conf/preset/{name}.yaml"), resolve=True)


class NetworkLikeDepth(DepthSource):
    """Rendered depth made to look like the depth network's output (see the module doc)."""

    needs_sources = False

    def __init__(self, d_max: float, seed: int):
        self.d_max = d_max
        self.far_limit = 0.98 * d_max
        self.rng = np.random.default_rng(seed)

    def depth(self, frame, world_T_cam, sources, K, scale):
        depth = np.asarray(frame.depth, dtype=np.float64) / scale
        filled = np.where(np.isfinite(depth) & (depth > 0), depth, self.d_max)
        error = gaussian_filter(self.rng.normal(size=depth.shape), 25.0)
        error *= 0.03 / max(error.std(), 1e-9)
        noisy = gaussian_filter(filled, 2.0) * (1 + error) * (1 + 0.002 * self.rng.normal(size=depth.shape))
        return np.minimum(noisy, self.d_max).astype(np.float32)


def stand_in_occupancy(recon: Reconstruction, threshold: float, rng: np.random.Generator) -> np.ndarray:
    occupied, known = recon.proxies.pseudo_occupancy(threshold)
    base = np.where(~known, 0.5, np.where(occupied, 0.9, 0.03))
    p = recon.proxies.points
    wave = 0.1 * np.sin(17 * p[:, 0] + 3) * np.cos(13 * p[:, 1] - 1) * np.sin(11 * p[:, 2] + 2)
    return np.clip(base + wave + 0.01 * rng.normal(size=len(p)), 0, 1).astype(np.float32)


def fly(preset_name: str, steps: int, seed: int = 0, cache: str | None = None):
    """(Trajectory0, [StepRecord], config, models, scene, seconds): one trajectory (module doc);
    kept in / read from the `cache` folder when given (flying 100 paper steps takes minutes)."""
    if cache:
        path = Path(cache) / f"flown_{preset_name}_{steps}_{seed}.npz"
        if path.exists():
            start, records, seconds = read_flown(path)
            config, models, scene = _settings(preset_name, steps)
            return start, records, config, models, scene, seconds
        out = fly(preset_name, steps, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_flown(path, out[0], out[1], out[5])
        return out
    config, models, scene = _settings(preset_name, steps)
    began = time.perf_counter()
    result = BenchExplorer(config, models, seed).run(scene, int(scene.start_poses[0]), seed)
    return result.start, list(result.records), config, models, scene, time.perf_counter() - began


class BenchExplorer(Explorer):
    """The explorer's loop with the module doc's substitutions: network-like depth, the stand-in
    occupancy and the counting planner; no networks and no memory writer; random numbers from
    np.random.default_rng(seed); the weights version steps every 10 NBV steps (set in on_step,
    where a distributed explorer takes new weights)."""

    def __init__(self, config: ExplorerConfig, models: ModelsConfig, seed: int):
        super().__init__(config, models, networks=None, on_step=self._next_version)
        self.seed = int(seed)

    def trajectory_rng(self, seed: int) -> np.random.Generator:
        return np.random.default_rng(seed)

    def depth_source(self) -> DepthSource:
        return NetworkLikeDepth(self.models.depth.d_max, self.seed)

    def occupancy(self, cursor: Cursor):
        return stand_in_occupancy(cursor.recon, self.config.carving_threshold, cursor.rng), None

    def choose(self, cursor: Cursor, pool: np.ndarray) -> int:
        """The candidate whose frustum holds the most never-seen proxies above the threshold."""
        recon, occupancy = cursor.recon, cursor.step.occupancy
        _, known = recon.proxies.pseudo_occupancy(self.config.carving_threshold)
        wanted = recon.proxies.points[np.flatnonzero((occupancy > self.models.coverage.occupancy_threshold) & ~known)]
        height, width = cursor.scene.height, cursor.scene.width
        scores = []
        for candidate in pool:
            world_T_cam = cursor.scene.pose_grid.world_T_cam(int(candidate))
            world_T_cam[:3, 3] /= recon.scale
            uv, z = project(wanted, world_T_cam, recon.K)
            scores.append(int(np.sum((z > 0) & (z <= self.config.sensor_range) & (uv[:, 0] >= 0) & (uv[:, 0] <= width)
                                     & (uv[:, 1] >= 0) & (uv[:, 1] <= height))))
        return int(pool[int(np.argmax(scores))])

    def _next_version(self, record: StepRecord) -> None:
        self.weights_version = (record.step + 1) // 10


def write_flown(path: Path, start: Trajectory0, records: list, seconds: float) -> None:
    """A flown trajectory as plain arrays (.npz): unlike a pickle, reading it runs no code."""
    arrays = {f"start/{f.name}": getattr(start, f.name) for f in fields(Trajectory0)}
    for i, record in enumerate(records):
        arrays.update({f"step{i:05d}/{f.name}": np.asarray(getattr(record, f.name)) for f in fields(StepRecord)})
    np.savez(path, seconds=np.float64(seconds), **arrays)


def read_flown(path: Path) -> tuple[Trajectory0, list, float]:
    """What write_flown wrote, read with allow_pickle=False; the int fields come back as ints."""
    with np.load(path, allow_pickle=False) as data:
        start = Trajectory0(**{f.name: data[f"start/{f.name}"] for f in fields(Trajectory0)})
        steps = sorted({key.split("/")[0] for key in data.files if key.startswith("step")})
        records = [StepRecord(**{f.name: (int(data[f"{step}/{f.name}"]) if f.type in ("int", int)
                                          else data[f"{step}/{f.name}"]) for f in fields(StepRecord)})
                   for step in steps]
        return start, records, float(data["seconds"])


def _settings(preset_name: str, steps: int):
    values = preset(preset_name)
    values["explorer"]["steps"] = steps
    scenes = ScenesConfig.from_dict({"procedural": [{"family": "castle", "seed": 0}]}, values["camera"])
    scene = load_scenes(scenes)[0]
    return (ExplorerConfig.from_dict(values["explorer"], preset_margin()), ModelsConfig.from_dict(values["models"]),
            scene)


def preset_margin() -> dict:
    return OmegaConf.to_container(OmegaConf.load(ROOT / "conf/margin/arctan.yaml"), resolve=True)


def as_trajectory(record: StepRecord, explorer: int, trajectory: int) -> StepRecord:
    return replace(record, explorer_id=explorer, trajectory=trajectory)


def write_trajectory(store, start: Trajectory0, records, explorer: int = 0, background: bool = False,
                     explorer_ms: float = 0.0) -> list[float]:
    """Write one trajectory; returns the ms the caller waited in each write_step."""
    writer = MemoryWriter(store, explorer, background=background)
    trajectory = writer.begin_trajectory(TrajectoryMeta(explorer, "castle_0", 0, 0), start.slot_arrays(),
                                         start.frame0())
    waits = []
    for record in records:
        if explorer_ms:
            time.sleep(explorer_ms / 1e3)  # depth, planning, rendering: the GIL is released in torch / embree
        t0 = time.perf_counter()
        writer.write_step(as_trajectory(record, explorer, trajectory).to_memory())
        waits.append(1e3 * (time.perf_counter() - t0))
    writer.end_trajectory()
    writer.close()
    return waits


def numpy_save(directory: Path, start: Trajectory0, records) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    for name, value in {**start.slot_arrays(), **start.frame0()}.items():
        np.save(directory / f"start_{name}.npy", value)
    for record in records:
        memory = record.to_memory()
        for group in (memory.frames, memory.row, memory.append):
            for name, value in group.items():
                np.save(directory / f"s{record.step:03d}_{name}.npy", value)


def tree_bytes(path: Path) -> tuple[int, int]:
    files = [p for p in path.rglob("*") if p.is_file()]
    return sum(p.stat().st_size for p in files), sum(p.stat().st_blocks * 512 for p in files)


def raw_bytes(start: Trajectory0, records) -> int:
    memory = [r.to_memory() for r in records]
    return (sum(v.nbytes for v in {**start.slot_arrays(), **start.frame0()}.values())
            + sum(v.nbytes for m in memory for g in (m.frames, m.row, m.append) for v in g.values()))


def bench_write(args, workdir: Path):
    start, records, config, models, scene, flown = fly("paper", args.steps, cache=args.content_cache)
    H, W, S = scene.height, scene.width, len(records)
    raw = raw_bytes(start, records)
    rows_cov = [len(r.coverage_index) for r in records]
    queries = [int(r.query_count[0]) for r in records]
    print(f"content: paper preset {W}x{H}, {config.proxies} proxies, Q={config.occupancy_queries}, {S} steps x "
          f"{config.frames_per_step} frames flown in {flown:.1f} s; coverage rows per step median "
          f"{int(np.median(rows_cov))} (min {min(rows_cov)}, max {max(rows_cov)}) of {config.proxies}; "
          f"queries per step median {int(np.median(queries))}")
    settings = macarons_store_settings(config, H, W, slots_per_explorer=10, preset="paper")
    codec_sets = {"shipped": SHIPPED_CODECS, **ALTERNATIVES}
    if not args.with_compact:
        codec_sets.pop("compact (zstd 19)")
    schemas = {name: explorer_schema(config, models, H, W, codecs) for name, codecs in codec_sets.items()}
    writers = (*schemas, "numpy.save")
    if args.zarr_workers:
        zarr.config.set({"threading.max_workers": args.zarr_workers})
    times = []
    for repeat in range(args.repeats):  # interleaved, so load drifts on the shared machine hit every writer
        for which in writers:
            target = workdir / f"w{writers.index(which)}_{repeat}"
            t0 = time.perf_counter()
            if which == "numpy.save":
                numpy_save(target, start, records)
            else:
                write_trajectory(MemoryStore.create(target / "memory.zarr", schemas[which], settings), start, records)
            written = time.perf_counter() - t0
            os.sync()  # durable on disk: what the disk itself takes, not the page cache
            times.append((which, written, time.perf_counter() - t0))
            if repeat:
                shutil.rmtree(target, ignore_errors=True)
    best = {w: min(t for x, t, _ in times if x == w) for w in writers}
    durable = {w: min(t for x, _, t in times if x == w) for w in writers}
    print(f"\nwrite one paper trajectory ({S} steps, {1 + S * config.frames_per_step} frames, {raw / 1e6:.1f} MB of "
          f"arrays), best of {args.repeats}, interleaved:")
    print(f"  {'writer':22s} {'written':>8s} {'MB/s':>7s} {'ratio':>6s} | "
          f"{'+os.sync':>8s} {'MB/s':>7s} {'ratio':>6s} | stored")
    for which in writers:
        stored = tree_bytes(workdir / f"w{writers.index(which)}_0")[0]
        print(f"  {which:22s} {best[which]:7.2f}s {raw / 1e6 / best[which]:7.1f} "
              f"{best['numpy.save'] / best[which]:6.2f} | "
              f"{durable[which]:7.2f}s {raw / 1e6 / durable[which]:7.1f} "
              f"{durable['numpy.save'] / durable[which]:6.2f} | "
              f"{stored / 1e6:6.1f} MB")
    print("  (MB/s of the uncompressed arrays; ratio = numpy.save time / this time, target >= 0.5; "
          "stored target <= 100 MB)")

    waits_of = {}
    for background in (False, True):
        store = MemoryStore.create(workdir / f"wait_{background}" / "memory.zarr", schemas["shipped"], settings)
        began = time.perf_counter()
        waits_of[background] = (write_trajectory(store, start, records[:args.wait_steps], background=background,
                                                 explorer_ms=args.explorer_ms), time.perf_counter() - began)
    print(f"\nexplorer-visible cost of write_step, shipped codecs, {min(S, args.wait_steps)} steps with "
          f"{args.explorer_ms:.0f} ms of explorer work between them:")
    for background, (waits, total) in waits_of.items():
        print(f"  background={str(background):5s}  median wait {np.median(waits):7.1f} ms/step  "
              f"(whole run {total:5.1f} s)")

    slot = workdir / "w0_0" / "memory.zarr" / "explorer_000" / "slot_00"
    schema = schemas["shipped"]
    print("\nbytes per trajectory at the paper preset, shipped codecs (apparent / allocated on disk):")
    memory = [r.to_memory() for r in records]
    for name, spec in layout.stored_arrays(schema):
        apparent, alloc = tree_bytes(slot / name)
        members = schema.packs[spec.name[len("pack_"):]] if name.startswith("_pack_") else (spec,)
        raw_array = 0
        for m in members:
            if m.kind == "slot":
                raw_array += start.slot_arrays()[m.name].nbytes
            elif m.kind == "frame":
                raw_array += start.frame0()[m.name].nbytes + sum(x.frames[m.name].nbytes for x in memory)
            else:
                raw_array += sum(getattr(x, "row" if m.kind == "step" else "append")[m.name].nbytes for x in memory)
        label = f"{name} ({', '.join(m.name for m in members)})" if name.startswith("_pack_") else name
        print(f"  {label[:60]:60s} {spec.kind:6s} raw {raw_array / 1e6:8.2f} MB  stored {apparent / 1e6:7.2f} MB "
              f"({raw_array / max(apparent, 1):5.1f}x)  on disk {alloc / 1e6:7.2f} MB")
    total, alloc = tree_bytes(slot)
    print(f"  {'(all, with step table and metadata)':60s} {'':6s} raw {raw / 1e6:8.2f} MB  "
          f"stored {total / 1e6:7.2f} MB "
          f"({raw / total:5.1f}x)  on disk {alloc / 1e6:7.2f} MB")
    print(f"  total {total / 1e6:.1f} MB per trajectory (target <= 100 MB; the authors' float32 files ~800 MB)")


def bench_sample(args, workdir: Path):
    start, records, config, models, scene, flown = fly("cpu", args.sample_steps, seed=1, cache=args.content_cache)
    H, W = scene.height, scene.width
    settings = macarons_store_settings(config, H, W, slots_per_explorer=5, preset="cpu")
    store = MemoryStore.create(workdir / "cpu" / "memory.zarr", explorer_schema(config, models, H, W), settings)
    for explorer in range(args.explorers):
        for _ in range(2):
            write_trajectory(store, start, records, explorer)
    batches = preset("cpu")["learner"]["batch"]
    kinds = sampling_kinds(models.depth.num_sources)
    print(f"\nms per sampled batch at the cpu preset ({W}x{H}, {config.proxies} proxies, {args.explorers} explorers "
          f"x 2 trajectories x {len(records)} steps, flown in {flown:.1f} s), learner's sampling kinds, "
          f"{args.sample_batches} batches each:")
    busy = f"sample() with prefetch, learner busy {args.learner_ms:.0f} ms"
    print(f"  {'kind':10s} {'batch':>5s} | {'build, no prefetch':>22s} | {busy}")
    for name, kind in kinds.items():
        batch_size = int(batches[name])
        plain = MemorySampler(store, {name: kind}, seed=0, prefetch_depth=0)
        plain.sample(name, batch_size)
        build = []
        for _ in range(args.sample_batches):
            t0 = time.perf_counter()
            plain.sample(name, batch_size)
            build.append(1e3 * (time.perf_counter() - t0))
        waits = []
        with MemorySampler(store, {name: kind}, seed=0, prefetch_depth=2) as prefetching:
            prefetching.sample(name, batch_size)
            for _ in range(args.sample_batches):
                time.sleep(args.learner_ms / 1e3)  # the learner's update, which releases the GIL in torch
                t0 = time.perf_counter()
                prefetching.sample(name, batch_size)
                waits.append(1e3 * (time.perf_counter() - t0))
        print(f"  {name:10s} {batch_size:5d} | median {np.median(build):6.1f} p90 {np.percentile(build, 90):6.1f} | "
              f"median {np.median(waits):6.2f} p90 {np.percentile(waits, 90):6.2f} max {np.max(waits):6.1f}  "
              f"(target < 20)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=100, help="NBV steps of the paper trajectory")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--sample-steps", type=int, default=30)
    parser.add_argument("--explorers", type=int, default=2)
    parser.add_argument("--sample-batches", type=int, default=40)
    parser.add_argument("--learner-ms", type=float, default=50.0)
    parser.add_argument("--explorer-ms", type=float, default=400.0, help="explorer work per step (background test)")
    parser.add_argument("--wait-steps", type=int, default=20)
    parser.add_argument("--zarr-workers", type=int, default=0, help="zarr threading.max_workers (0: zarr's default)")
    parser.add_argument("--with-compact", action="store_true",
                        help="also the zstd 19 set (minutes per trajectory on 2 cores)")
    parser.add_argument("--content-cache", default=None,
                        help="folder keeping the flown trajectories (.npz) between runs")
    parser.add_argument("--dir", default=None, help="work folder (default: a temporary one, removed after)")
    parser.add_argument("--skip-write", action="store_true")
    parser.add_argument("--skip-sample", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"command: python {' '.join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])}")
    workdir = Path(args.dir or tempfile.mkdtemp(prefix="bench_memory_"))
    try:
        if not args.skip_write:
            bench_write(args, workdir)
        if not args.skip_sample:
            bench_sample(args, workdir)
    finally:
        if args.dir is None:
            shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
