"""Memory store: write throughput vs numpy.save, bytes per trajectory, ms per sampled batch.

    python benchmarks/bench_memory.py                  # paper sizes for write/bytes, cpu for sampling
    python benchmarks/bench_memory.py --unique-frames 101 --sample-batches 40

Content is made to compress like the real thing: RGB frames are rendered by the scenes
renderer along a flown trajectory of a procedural castle (--unique-frames distinct
renders, cycled to fill 1 + steps * n frames); predicted depth is the rendered depth
blurred (a network's output is smooth) with a smooth 3 % error field and 0.2 % pixel
noise, as float16; surface points are back-projected from that depth (5 % of the
pixels); proxies are uniform in the scene box; occupancy targets are mostly carved 0/1;
camera-history bits are sparse.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

from memory_store import (
    ArraySpec, Codec, MemorySampler, MemoryStore, MemoryWriter, SamplingKind, Schema, StepRecord,
    StoreSettings, TrajectoryMeta,
)
from scenes.camera import back_project
from scenes.config import CameraConfig, ScenesConfig
from scenes.scene import build_scene, scene_mesh_for

HISTORY_BYTES = 13  # 7 x 14 = 98 direction bits, packed


def macarons_schema(height, width, proxies, occ_rows, cov_cameras, cov_tokens, surface_capacity, step_rows,
                    codecs="compact"):
    """A representative MACARONS schema (the explorer defines the real one).

    codecs "compact": fewest bytes (zstd 19 on frames, bit-pattern deltas on depth and on the
    surface cloud, whose points are appended in image order);
    "balanced": blosc-zstd level 5 everywhere; "fast": blosc-lz4 (fastest writes)."""
    cname, level = ("blosc-lz4", 5) if codecs == "fast" else ("blosc-zstd", 5)
    floats = Codec(compressor=cname, level=level, shuffle="shuffle")
    bits = Codec(compressor=cname, level=level, shuffle="bitshuffle")
    image = Codec(compressor=cname, level=level, shuffle="noshuffle")
    depth, cloud = bits, floats
    if codecs == "compact":
        image = Codec(compressor="zstd", level=19)
        depth = Codec(compressor="blosc-zstd", level=5, shuffle="bitshuffle", predictor="bitdelta")
        cloud = Codec(compressor="blosc-zstd", level=5, shuffle="shuffle", predictor="bitdelta_rows")
    # Several steps per chunk: a reader of the cloud "as of step t" decodes few chunks, and
    # a step rewrites at most two (the writer appends, whole chunks land atomically).
    chunk_rows = 1 << int(np.ceil(np.log2(8 * step_rows)))
    return Schema(version=1, arrays=(
        ArraySpec("proxy_points", "slot", (proxies, 3), "float32", floats),
        ArraySpec("rgb", "frame", (height, width, 3), "uint8", image),
        ArraySpec("depth", "frame", (height, width), "float16", depth),
        ArraySpec("world_T_cam", "frame", (4, 4), "float32", floats),
        ArraySpec("occ_index", "step", (occ_rows,), "int32", floats),
        ArraySpec("occ_target", "step", (occ_rows,), "float16", bits),
        ArraySpec("occ_history", "step", (occ_rows, HISTORY_BYTES), "uint8", bits),
        ArraySpec("cov_world_T_cam", "step", (cov_cameras, 4, 4), "float32", floats),
        ArraySpec("cov_tokens", "step", (cov_cameras, cov_tokens, 4), "float16", floats),
        ArraySpec("cov_history", "step", (cov_cameras, cov_tokens, HISTORY_BYTES), "uint8", bits),
        ArraySpec("cov_gain", "step", (cov_cameras,), "float32", floats),
        ArraySpec("surface_xyz", "append", (3,), "float16", cloud, capacity=surface_capacity,
                  chunk_rows=chunk_rows, append_group="surface"),
        ArraySpec("surface_step", "append", (), "int16", bits, capacity=surface_capacity,
                  chunk_rows=chunk_rows, append_group="surface"),
    ))


class Content:
    """Frames rendered once, then every array of a trajectory generated from them."""

    def __init__(self, height, width, unique_frames, proxies, seed=0):
        config = ScenesConfig.from_dict({"procedural": [{"family": "castle", "seed": 0}], "files": []},
                                        {"height": height, "width": width}).scenes[0]
        scene = build_scene(scene_mesh_for(config), config, CameraConfig(height, width, 60.0, 10_000))
        rng = np.random.default_rng(seed)
        pose = int(scene.start_poses[0])
        poses = [scene.pose_grid.world_T_cam(pose)]
        while len(poses) < unique_frames:
            nxt = int(rng.choice(scene.neighbours(pose)))
            poses.extend(scene.fly(pose, nxt, 4))
            pose = nxt
        start = time.perf_counter()
        frames = [scene.render(p) for p in poses[:unique_frames]]
        self.render_s = time.perf_counter() - start
        self.K, self.rng = scene.K, rng
        self.poses = np.stack(poses[:unique_frames]).astype(np.float32)
        self.rgb = np.stack([f.rgb for f in frames])
        far = float(np.max([f.depth.max() for f in frames]))
        self.depth = np.stack([self._predicted(f.depth, far, rng) for f in frames])
        lo, hi = scene.box.minimum, scene.box.maximum
        self.proxies = rng.uniform(lo, hi, size=(proxies, 3)).astype(np.float32)

    @staticmethod
    def _predicted(depth, far, rng):
        filled = np.where(depth > 0, depth, far)
        smooth = gaussian_filter(filled, 2.0)
        error = gaussian_filter(rng.normal(size=depth.shape), 25.0)
        error *= 0.03 / max(error.std(), 1e-9)
        return (smooth * (1 + error) * (1 + 0.002 * rng.normal(size=depth.shape))).astype(np.float16)

    def frame(self, f):
        i = f % len(self.rgb)
        return {"rgb": self.rgb[i], "depth": self.depth[i], "world_T_cam": self.poses[i]}

    def surface(self, f, fraction=0.05):
        i = f % len(self.rgb)
        depth = self.depth[i].astype(np.float32)
        count = int(round(fraction * depth.size))
        mask = np.zeros(depth.size, bool)
        mask[self.rng.choice(depth.size, count, replace=False)] = True
        return back_project(depth, self.poses[i].astype(np.float64), self.K, mask.reshape(depth.shape)).astype(np.float16)

    def history(self, shape):
        bits = self.rng.random((*shape, 8 * HISTORY_BYTES)) < 0.03
        return np.packbits(bits, axis=-1)[..., :HISTORY_BYTES]

    def step_record(self, schema, explorer, trajectory, step, n):
        occ = schema["occ_index"].row_shape[0]
        cams, tokens = schema["cov_tokens"].row_shape[:2]
        frames = [self.frame(f) for f in range(step * n + 1, (step + 1) * n + 1)]
        new_frames = range(0 if step == 0 else step * n + 1, (step + 1) * n + 1)
        surface = np.concatenate([self.surface(f) for f in new_frames])
        target = (self.rng.random(occ) < 0.3).astype(np.float16)
        target[self.rng.random(occ) < 0.05] = self.rng.random() * 0.9
        token_xyz = self.proxies[self.rng.integers(0, len(self.proxies), (cams, tokens))].astype(np.float16)
        return StepRecord(
            explorer_id=explorer, trajectory=trajectory, step=step, weights_version=step // 10,
            frames={k: np.stack([fr[k] for fr in frames]) for k in ("rgb", "depth", "world_T_cam")},
            row={
                "occ_index": np.sort(self.rng.choice(len(self.proxies), occ, replace=False)).astype(np.int32),
                "occ_target": target,
                "occ_history": self.history((occ,)),
                "cov_world_T_cam": self.poses[self.rng.integers(0, len(self.poses), cams)],
                "cov_tokens": np.concatenate([token_xyz, self.rng.random((cams, tokens, 1)).astype(np.float16)], -1),
                "cov_history": self.history((cams, tokens)),
                "cov_gain": self.rng.random(cams).astype(np.float32) * 1000,
            },
            append={"surface_xyz": surface, "surface_step": np.full(len(surface), step, np.int16)},
        )


def write_trajectory(store, content, explorer, records):
    writer = MemoryWriter(store, explorer)
    trajectory = writer.begin_trajectory(TrajectoryMeta(explorer, "castle_0", 0, 0),
                                         {"proxy_points": content.proxies}, content.frame(0))
    for record in records:
        writer.write_step(StepRecord(**{**record.__dict__, "explorer_id": explorer, "trajectory": trajectory}))
    writer.end_trajectory()


def explorer_wait(store, content, records, background: bool, explorer_ms: float) -> tuple[float, float]:
    """(median ms the explorer waits in write_step, total s) with explorer work between steps."""
    writer = MemoryWriter(store, 0, background=background)
    start = time.perf_counter()
    trajectory = writer.begin_trajectory(TrajectoryMeta(0, "castle_0", 0, 0), {"proxy_points": content.proxies},
                                         content.frame(0))
    waits = []
    for record in records:
        time.sleep(explorer_ms / 1e3)  # depth prediction, planning, rendering: GIL released in torch / embree
        t0 = time.perf_counter()
        writer.write_step(StepRecord(**{**record.__dict__, "explorer_id": 0, "trajectory": trajectory}))
        waits.append(1e3 * (time.perf_counter() - t0))
    writer.end_trajectory()
    writer.close()
    return float(np.median(waits)), time.perf_counter() - start


def numpy_save(directory: Path, content, records):
    directory.mkdir(parents=True, exist_ok=True)
    np.save(directory / "proxy_points.npy", content.proxies)
    for name, value in content.frame(0).items():
        np.save(directory / f"frame0_{name}.npy", value)
    for record in records:
        for group in (record.frames, record.row, record.append):
            for name, value in group.items():
                np.save(directory / f"s{record.step:03d}_{name}.npy", value)


def tree_bytes(path: Path) -> tuple[int, int]:
    files = [p for p in path.rglob("*") if p.is_file()]
    return sum(p.stat().st_size for p in files), sum(p.stat().st_blocks * 512 for p in files)


def bench_write(args, workdir: Path):
    H, W, n, S = 256, 456, args.frames_per_step, args.steps
    per_frame = int(round(0.05 * H * W))
    schema = macarons_schema(H, W, 100_000, 4096, 5, 2048, (1 + S * n) * per_frame, n * per_frame)
    settings = StoreSettings(slots_per_explorer=10, steps_per_trajectory=S, frames_per_step=n,
                             shaping={"preset": "paper", "image_size": [W, H], "proxy_points": 100_000})
    start = time.perf_counter()
    content = Content(H, W, args.unique_frames, 100_000)
    records = [content.step_record(schema, 0, 0, s, n) for s in range(S)]
    print(f"content: {args.unique_frames} frames rendered at {W}x{H} in {content.render_s:.1f} s "
          f"(all arrays ready in {time.perf_counter() - start:.1f} s)")
    raw = content.proxies.nbytes + sum(v.nbytes for v in content.frame(0).values()) + sum(
        v.nbytes for r in records for g in (r.frames, r.row, r.append) for v in g.values())
    schemas = {f"zarr {c}": macarons_schema(H, W, 100_000, 4096, 5, 2048, (1 + S * n) * per_frame, n * per_frame, c)
               for c in ("compact", "balanced", "fast")}
    writers = (*schemas, "numpy")
    rows = []
    for repeat in range(args.repeats):  # interleave the writers so load drifts hit all of them
        for which in writers:
            target = workdir / f"{which.replace(' ', '_')}_{repeat}"
            t0 = time.perf_counter()
            if which == "numpy":
                numpy_save(target, content, records)
            else:
                store = MemoryStore.create(target / "memory.zarr", schemas[which], settings)
                write_trajectory(store, content, 0, records)
            written = time.perf_counter() - t0
            os.sync()  # durable on disk: what the disk itself can take, not the page cache
            rows.append((which, written, time.perf_counter() - t0))
    best = {w: min(t for x, t, _ in rows if x == w) for w in writers}
    durable = {w: min(t for x, _, t in rows if x == w) for w in writers}
    print(f"\nwrite one trajectory ({S} steps, {1 + S * n} frames, {raw / 1e6:.1f} MB of arrays), best of {args.repeats}:")
    for which in writers:
        stored = tree_bytes(workdir / f"{which.replace(' ', '_')}_0")[0]
        print(f"  {which:13s} written {best[which]:6.2f} s {raw / 1e6 / best[which]:7.1f} MB/s ratio {best['numpy'] / best[which]:.2f}"
              f" | +os.sync {durable[which]:6.2f} s {raw / 1e6 / durable[which]:7.1f} MB/s ratio "
              f"{durable['numpy'] / durable[which]:.2f} | stored {stored / 1e6:6.1f} MB")
    print("  (MB/s of the uncompressed arrays; ratio = numpy time / this time; target ratio >= 0.5)")

    steps = records[:args.wait_steps]
    print(f"\nexplorer-visible cost of write_step, codecs 'compact', {len(steps)} steps with "
          f"{args.explorer_ms:.0f} ms of explorer work between them:")
    for background in (False, True):
        store = MemoryStore.create(workdir / f"wait_{background}" / "memory.zarr", schema, settings)
        wait, total = explorer_wait(store, content, steps, background, args.explorer_ms)
        print(f"  background={str(background):5s}  median wait {wait:7.1f} ms/step  (whole run {total:5.1f} s)")

    slot = workdir / "zarr_compact_0" / "memory.zarr" / "explorer_000" / "slot_00"
    print("\nbytes per trajectory at the paper preset, codecs 'compact' (apparent / allocated on disk):")
    total_apparent = total_alloc = 0
    for spec in schema.arrays:
        apparent, alloc = tree_bytes(slot / spec.name)
        total_apparent, total_alloc = total_apparent + apparent, total_alloc + alloc
        raw_array = (content.proxies.nbytes if spec.kind == "slot" else
                     spec.np_dtype.itemsize * int(np.prod(spec.row_shape)) * (
                         (1 + S * n) if spec.kind == "frame" else S if spec.kind == "step" else
                         sum(len(r.append[spec.name]) for r in records)))
        print(f"  {spec.name:16s} {spec.kind:6s} raw {raw_array / 1e6:8.2f} MB  stored {apparent / 1e6:8.2f} MB "
              f"({raw_array / max(apparent, 1):4.1f}x)  on disk {alloc / 1e6:8.2f} MB")
    meta_apparent, meta_alloc = tree_bytes(slot)
    print(f"  {'(all, with step table and metadata)':40s} stored {meta_apparent / 1e6:8.2f} MB  on disk {meta_alloc / 1e6:8.2f} MB")
    print(f"  total {meta_apparent / 1e6:.1f} MB per trajectory (target <= 100 MB; authors ~800 MB; numpy.save "
          f"raw {tree_bytes(workdir / 'numpy_0')[0] / 1e6:.1f} MB)")


def bench_sample(args, workdir: Path):
    H, W, n, S, P = 90, 160, args.frames_per_step, args.sample_steps, 20_000
    per_frame = int(round(0.05 * H * W))
    schema = macarons_schema(H, W, P, 1024, 5, 256, (1 + S * n) * per_frame, n * per_frame)
    settings = StoreSettings(slots_per_explorer=5, steps_per_trajectory=S, frames_per_step=n,
                             shaping={"preset": "cpu", "image_size": [W, H], "proxy_points": P})
    content = Content(H, W, min(args.unique_frames, 41), P)
    store = MemoryStore.create(workdir / "cpu" / "memory.zarr", schema, settings)
    for explorer in range(args.explorers):
        for _ in range(2):
            write_trajectory(store, content, explorer, [content.step_record(schema, explorer, 0, s, n) for s in range(S)])
    kinds = {
        "depth": (SamplingKind("window", ("rgb", "world_T_cam"), previous=2, following=1), 4),
        "occupancy": (SamplingKind("step", ("occ_index", "occ_target", "occ_history", "proxy_points",
                                            "surface_xyz", "surface_step")), 1),
        "coverage": (SamplingKind("step", ("cov_world_T_cam", "cov_tokens", "cov_history", "cov_gain", "depth",
                                           "world_T_cam", "proxy_points", "surface_xyz", "surface_step")), 1),
    }
    print(f"\nms per sampled batch at the cpu preset ({W}x{H}, {P} proxies, {args.explorers} explorers x 2 "
          f"trajectories x {S} steps), {args.sample_batches} batches each:")
    busy = f"sample() with prefetch, learner busy {args.learner_ms:.0f} ms"
    print(f"  {'kind':10s} {'batch':>5s} | {'build, no prefetch':>22s} | {busy}")
    for name, (kind, batch_size) in kinds.items():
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
              f"median {np.median(waits):6.2f} p90 {np.percentile(waits, 90):6.2f} max {np.max(waits):6.1f}  (target < 20)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--frames-per-step", type=int, default=4)
    parser.add_argument("--unique-frames", type=int, default=101, help="distinct rendered frames, cycled")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--sample-steps", type=int, default=50)
    parser.add_argument("--explorers", type=int, default=2)
    parser.add_argument("--sample-batches", type=int, default=40)
    parser.add_argument("--learner-ms", type=float, default=50.0)
    parser.add_argument("--explorer-ms", type=float, default=400.0, help="explorer work per step (background test)")
    parser.add_argument("--wait-steps", type=int, default=20)
    parser.add_argument("--dir", default=None, help="work folder (default: a temporary one, removed after)")
    parser.add_argument("--skip-write", action="store_true")
    args = parser.parse_args(argv)
    print(f"command: python {' '.join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])}")
    workdir = Path(args.dir or tempfile.mkdtemp(prefix="bench_memory_"))
    try:
        if not args.skip_write:
            bench_write(args, workdir)
        bench_sample(args, workdir)
    finally:
        if args.dir is None:
            shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
