"""Bytes of a memory with the shipped codecs against the same memory with `memory.portable=true`.

    python benchmarks/bench_portable_memory.py MEMORY.zarr [MEMORY.zarr ...] [--out DIR]

Re-encodes every kept slot of each given memory (one a real run wrote) with the portable
schema (memory_store Schema.portable: the same chunks, compressors, shuffles and transposes,
no predictor), checks that every array reads back equal, and prints the stored bytes per
array for both, with the ratio. The step and commit tables are the same in both and left out.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import zarr  # noqa: E402

from memory_store import MemoryStore, layout  # noqa: E402


def tree_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and p.name != "zarr.json")


def reencode(source: MemoryStore, out: Path) -> dict[str, tuple[int, int]]:
    """name -> (shipped bytes, portable bytes) over every kept slot of every explorer."""
    portable = {name: spec for name, spec in layout.stored_arrays(source.schema.portable())}
    sizes: dict[str, list[int]] = {}
    root = Path(source.url)
    for explorer in source.explorer_ids():
        table = source.read_commit_table(explorer)
        for slot in range(source.settings.slots_per_explorer):
            if table[slot, layout.TRAJECTORY] < 0:
                continue
            prefix = f"{layout.explorer_name(explorer)}/{layout.slot_name(slot)}"
            group = zarr.open_group(out / prefix, mode="w")
            for name, spec in portable.items():
                with layout.quiet_numcodecs():
                    stored = source.root[f"{prefix}/{name}"]
                values = stored[:]
                filters, compressors = layout.zarr_codecs(spec, layout.stored_typesize(spec))
                copy = group.create_array(name, shape=stored.shape, chunks=stored.chunks, dtype=stored.dtype,
                                          filters=filters or None, compressors=compressors, fill_value=0,
                                          config=layout.ARRAY_CONFIG)
                copy[:] = values
                if copy[:].tobytes() != values.tobytes():
                    raise SystemExit(f"{prefix}/{name}: the portable copy does not read back equal")
                both = sizes.setdefault(name, [0, 0])
                both[0] += tree_bytes(root / prefix / name)
                both[1] += tree_bytes(out / prefix / name)
    return {name: (a, b) for name, (a, b) in sizes.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("memories", nargs="+")
    parser.add_argument("--out", default=None, help="where the portable copies go (default: a temporary folder)")
    args = parser.parse_args()
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="portable-"))
    try:
        for number, memory in enumerate(args.memories):
            source = MemoryStore.open(memory, read_only=True)
            sizes = reencode(source, work / f"copy{number}.zarr")
            slots = sum(int((source.read_commit_table(e)[:-1, layout.TRAJECTORY] >= 0).sum())
                        for e in source.explorer_ids())
            shaping = source.settings.shaping
            print(f"\n{memory}: {slots} kept trajectories, images {shaping.get('image_size')}, "
                  f"{shaping.get('proxies')} proxies")
            print("| array | shipped MB | portable MB | portable / shipped |\n| --- | --- | --- | --- |")
            for name, (shipped, portable) in sorted(sizes.items(), key=lambda kv: -kv[1][0]):
                print(f"| {name} | {shipped / 1e6:.2f} | {portable / 1e6:.2f} | {portable / max(shipped, 1):.2f} |")
            total = np.sum(list(sizes.values()), axis=0)
            print(f"| **all arrays** | {total[0] / 1e6:.2f} | {total[1] / 1e6:.2f} | {total[1] / total[0]:.2f} |")
            print(f"per trajectory: shipped {total[0] / slots / 1e6:.2f} MB, portable {total[1] / slots / 1e6:.2f} MB")
        print("\ncommand: python benchmarks/bench_portable_memory.py " + " ".join(sys.argv[1:]))
    finally:
        if not args.out:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
