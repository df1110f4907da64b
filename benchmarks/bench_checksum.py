"""What the crc32c checksum ending every chunk costs the memory: the same trajectory written,
then read, with the shipped layout and with the checksum left out, interleaved.

    python benchmarks/bench_checksum.py --preset cpu --steps 20 --repeats 5 --content-cache /tmp/bench_cache

Content: one trajectory flown by benchmarks/bench_memory.fly (the explorer's own parts: rendered
RGB, network-like depth, its records; see that script). "no checksum" is this layout with
layout.checksum() giving no codec, for this measurement only: this code never writes such a
store (both variants keep every chunk, zeros too, and read through the strict store).
- write: MemoryWriter (synchronous), begin_trajectory + every write_step + end_trajectory;
- check: `python -m memory_store.check`'s walk (memory_store.check.check_store): every chunk under the
  committed steps read one by one, decoded and verified;
- read, sampled: `--batches` batches of each of the learner's sampling kinds (cpu preset batch
  sizes) from the first repeat's two stores, built in the caller (no prefetch, no newest items),
  the two stores' batches alternating one by one, the same draws on both.
Times are wall seconds, and CPU seconds of the process (all its threads), best and median of
the repeats; the ratio is checksum / no checksum.
On a loaded machine these whole-pipeline times drift more than the checksum costs, so the
codec itself is timed too: zarr's Crc32cCodec encoding and verifying every stored chunk of the
trajectory (its real compressed bytes), best of 20 passes, one thread.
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
from zarr.codecs import Crc32cCodec
from zarr.core.buffer import default_buffer_prototype

from bench_memory import fly, preset, tree_bytes, write_trajectory
from learner.replay import sampling_kinds
from memory_store import MemorySampler, MemoryStore, layout
from memory_store.check import check_store
from macarons_contracts.step_record import explorer_schema, macarons_store_settings

VARIANTS = ("crc32c", "no checksum")


def codec_alone(url: Path, passes: int = 20) -> tuple[int, int, float, float]:
    """(chunks, bytes, best seconds to encode, to verify) of the checksum over every stored chunk."""
    prototype = default_buffer_prototype()
    spec = type("ChunkSpec", (), {"prototype": prototype})()  # what the codec reads of a chunk spec
    codec = Crc32cCodec()
    stored = [p.read_bytes() for p in sorted(url.rglob("*")) if p.is_file() and "/c/" in p.as_posix()]
    inner = [prototype.buffer.from_bytes(raw[:-4]) for raw in stored]
    whole = [prototype.buffer.from_bytes(raw) for raw in stored]
    encode, verify = [], []
    for _ in range(passes):
        t0 = time.perf_counter()
        for chunk in inner:
            codec._encode_sync(chunk, spec)
        encode.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for chunk in whole:
            codec._decode_sync(chunk, spec)
        verify.append(time.perf_counter() - t0)
    return len(stored), sum(len(raw) for raw in stored), min(encode), min(verify)


def read_sampled(urls: dict, kinds, batches: dict, count: int) -> dict:
    """variant -> kind -> (wall, CPU) seconds of each of `count` batches, the variants' batches
    alternating one by one (same seed, so the same draws on both stores)."""
    samplers = {v: MemorySampler(MemoryStore.open(url, read_only=True), kinds, seed=0, prefetch_depth=0,
                                 with_newest=False) for v, url in urls.items()}
    out = {v: {name: [] for name in kinds} for v in urls}
    for name in kinds:
        for _ in range(count):
            for variant, sampler in samplers.items():
                t0, c0 = time.perf_counter(), time.process_time()
                sampler.sample(name, int(batches[name]))
                out[variant][name].append((time.perf_counter() - t0, time.process_time() - c0))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batches", type=int, default=200, help="sampled batches per kind and store")
    parser.add_argument("--content-cache", default=None, help="folder keeping the flown trajectory between runs")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"command: python {' '.join([Path(sys.argv[0]).as_posix()] + sys.argv[1:])}")
    start, records, config, models, scene, flown = fly(args.preset, args.steps, cache=args.content_cache)
    H, W = scene.height, scene.width
    schema = explorer_schema(config, models, H, W)
    settings = macarons_store_settings(config, H, W, slots_per_explorer=2, preset=args.preset)
    kinds = sampling_kinds(models.depth.num_sources)
    batches = preset("cpu")["learner"]["batch"]
    shipped_checksum = layout.checksum
    times = {v: {w: [] for what in ("write", "check") for w in (what, f"{what}, CPU")} for v in VARIANTS}
    stored = {}
    workdir = Path(tempfile.mkdtemp(prefix="bench_checksum_"))
    try:
        for repeat in range(args.repeats):  # interleaved: load drifts on the shared machine hit both
            for variant in VARIANTS:
                layout.checksum = shipped_checksum if variant == "crc32c" else (lambda: [])
                try:
                    url = workdir / f"{VARIANTS.index(variant)}_{repeat}" / "memory.zarr"
                    for what, work in (
                            ("write", lambda url=url: write_trajectory(MemoryStore.create(url, schema, settings),
                                                                       start, records)),
                            ("check", lambda url=url: check_store(url))):
                        t0, c0 = time.perf_counter(), time.process_time()
                        result = work()
                        times[variant][what].append(time.perf_counter() - t0)
                        times[variant][f"{what}, CPU"].append(time.process_time() - c0)
                        assert what != "check" or result.ok, result
                    stored[variant] = tree_bytes(url)[0]
                    if repeat:
                        shutil.rmtree(url.parent, ignore_errors=True)
                finally:
                    layout.checksum = shipped_checksum
        kept = {v: workdir / f"{VARIANTS.index(v)}_0" / "memory.zarr" for v in VARIANTS}
        sampled = read_sampled(kept, kinds, batches, args.batches)
        chunks, chunk_bytes, encode, verify = codec_alone(kept["crc32c"])
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    print(f"content: {args.preset} preset {W}x{H}, {len(records)} steps x {config.frames_per_step} frames "
          f"(flown in {flown:.1f} s); {chunks} chunks, {chunk_bytes / 1e6:.2f} MB of them; stored "
          f"{stored['crc32c'] / 1e6:.3f} MB with crc32c, {stored['no checksum'] / 1e6:.3f} MB without")
    print(f"{'':18s} | {'crc32c best / median':>22s} | {'no checksum best / median':>26s} | ratio of best, of medians")
    for what in times["crc32c"]:
        a, b = np.array(times["crc32c"][what]), np.array(times["no checksum"][what])
        print(f"{what:18s} | {a.min():9.3f} / {np.median(a):8.3f} s | {b.min():11.3f} / {np.median(b):9.3f} s | "
              f"{a.min() / b.min():.3f}, {np.median(a) / np.median(b):.3f}")
    print(f"({args.repeats} repeats, interleaved)")
    print(f"ms per sampled batch (median of {args.batches}, alternating batch by batch): wall / CPU")
    for name in kinds:
        a, b = (np.median(np.array(sampled[v][name]), axis=0) * 1e3 for v in VARIANTS)
        print(f"  {name:10s} batch {int(batches[name])} | crc32c {a[0]:6.2f} / {a[1]:6.2f} | no checksum "
              f"{b[0]:6.2f} / {b[1]:6.2f} | ratio {a[0] / b[0]:.3f} / {a[1] / b[1]:.3f}")
    best = {what: min(times["no checksum"][what]) for what in ("write", "check")}
    print(f"the codec alone over the {chunks} chunks: encode {1e3 * encode:.2f} ms "
          f"({1e6 * encode / chunks:.1f} us per chunk, {100 * encode / best['write']:.2f} % of the best write "
          f"without it), verify {1e3 * verify:.2f} ms ({1e6 * verify / chunks:.1f} us per chunk, "
          f"{100 * verify / best['check']:.2f} % of the best check without it)")


if __name__ == "__main__":
    main()
