"""memory.portable: a MACARONS memory whose every chunk uses Zarr v3 core codecs only, which a
zarr-python that cannot import this project reads, value for value."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from memory_store import MemoryStore, MemoryWriter, StepArrays, TrajectoryMeta
from memory_store.errors import StoreMismatchError
from memory_store.schema import ZARR_V3_CORE_CODECS

ROOT = Path(__file__).resolve().parents[2]


def tiny_schema_and_settings():
    from models.config import ModelsConfig
    from workers.config import ExplorerConfig
    from macarons_contracts.step_record import explorer_schema, macarons_store_settings

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        plain = OmegaConf.to_container(compose("config", overrides=["preset=tiny", "explorer.steps=2"]), resolve=True)
    explorer, models = ExplorerConfig.from_cfg(plain), ModelsConfig.from_cfg(plain)
    height, width = plain["camera"]["height"], plain["camera"]["width"]
    return (explorer_schema(explorer, models, height, width),
            macarons_store_settings(explorer, height, width, slots_per_explorer=1))


def smooth(spec, shape, rng):
    """Content shaped like the real thing for the predictors to bite: smooth ramps plus noise."""
    dtype = spec.np_dtype
    ramp = np.cumsum(rng.integers(0, 3, size=int(np.prod(shape)))).reshape(shape) if shape else np.array(1)
    if dtype.kind in "iu":
        return (ramp % np.iinfo(dtype).max).astype(dtype)
    return (ramp / max(ramp.max(), 1) + 1e-3 * rng.normal(size=shape)).astype(dtype)


def write_one_trajectory(url, schema, settings) -> list[dict[str, np.ndarray]]:
    """One full trajectory of every array of the schema; returns what each step wrote."""
    rng = np.random.default_rng(0)
    n, steps = settings.frames_per_step, settings.steps_per_trajectory
    written: list[dict[str, np.ndarray]] = []
    store = MemoryStore.create(url, schema, settings)
    with MemoryWriter(store, 0) as writer:
        slot = {s.name: smooth(s, s.row_shape, rng) for s in schema.of_kind("slot")}
        frame0 = {s.name: smooth(s, s.row_shape, rng) for s in schema.of_kind("frame")}
        trajectory = writer.begin_trajectory(TrajectoryMeta(0, "synthetic", 0, 0), slot, frame0)
        for step in range(steps):
            rows = {group: 5 + step for group in schema.append_groups}
            frames = {s.name: smooth(s, (n, *s.row_shape), rng) for s in schema.of_kind("frame")}
            row = {s.name: smooth(s, s.row_shape, rng) for s in schema.of_kind("step")}
            append = {s.name: smooth(s, (rows[s.append_group], *s.row_shape), rng) for s in schema.of_kind("append")}
            writer.write_step(StepArrays(0, trajectory, step, 0, frames=frames, row=row, append=append))
            written.append({**frames, **row, **append})
        writer.end_trajectory()
    return written


def chunk_codec_names(url: Path) -> set[str]:
    names = set()
    for metadata in url.rglob("zarr.json"):
        document = json.loads(metadata.read_text())
        for codec in document.get("codecs", []):
            names.add(codec["name"])
    return names


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    schema, settings = tiny_schema_and_settings()
    folder = tmp_path_factory.mktemp("portable")
    written = {}
    for name, chosen in (("shipped", schema), ("portable", schema.portable())):
        written[name] = write_one_trajectory(folder / f"{name}.zarr", chosen, settings)
    return folder, schema, settings, written


def test_portable_chunks_use_only_zarr_v3_core_codecs(stores):
    folder, schema, _, _ = stores
    shipped, portable = chunk_codec_names(folder / "shipped.zarr"), chunk_codec_names(folder / "portable.zarr")
    assert {"macarons.bitdelta", "macarons.greendelta", "numcodecs.delta"} <= shipped
    assert portable and portable <= set(ZARR_V3_CORE_CODECS), portable
    assert all(a.codec.predictor == "none" for a in schema.portable().arrays)
    # Only the predictors go: the compressors, shuffles and transposes stay.
    assert [(a.name, a.codec.compressor, a.codec.shuffle, a.codec.transpose) for a in schema.arrays] == \
           [(a.name, a.codec.compressor, a.codec.shuffle, a.codec.transpose) for a in schema.portable().arrays]


BLOCKED_READER = """
import sys
import numpy as np

class NoProject:
    # A zarr-python that cannot import this project (as a reader elsewhere has it):
    # the entry points of our codecs then fail to load.
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("memory_store", "workers", "learner", "models"):
            raise ImportError("blocked: " + name)

sys.meta_path.insert(0, NoProject())
import zarr

slot = zarr.open_group(sys.argv[1], mode="r")["explorer_000"]["slot_00"]
np.savez(sys.argv[2], **{name: slot[name][:] for name in slot.array_keys()})
"""


def read_without_the_project(url: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCKED_READER, str(url), str(out)], cwd=url.parent,
                          capture_output=True, text=True, timeout=120)


def test_a_zarr_reader_without_the_project_reads_a_portable_memory_exactly(stores):
    folder, _, settings, written = stores
    refused = read_without_the_project(folder / "shipped.zarr", folder / "refused.npz")
    assert refused.returncode != 0 and "blocked" in refused.stderr
    done = read_without_the_project(folder / "portable.zarr", folder / "plain.npz")
    assert done.returncode == 0, done.stderr[-2000:]
    # Both stores hold the same content: the plain reader's arrays of the portable store equal
    # this project's reading of the predictor-coded one, byte for byte (packs and step table too).
    shipped = MemoryStore.open(folder / "shipped.zarr", read_only=True)
    from memory_store import layout
    from memory_store.reading import read_step

    slot = shipped.explorer_group(0)[layout.slot_name(0)]
    with np.load(folder / "plain.npz", allow_pickle=False) as plain, layout.quiet_numcodecs():
        assert sorted(plain.files) == sorted(slot.array_keys())
        for name in plain.files:
            assert plain[name].dtype == slot[name].dtype and plain[name].tobytes() == slot[name][:].tobytes(), name
    # And what the writer was given comes back from the portable store's named reads.
    portable = MemoryStore.open(folder / "portable.zarr", read_only=True)
    for step in range(settings.steps_per_trajectory):
        record = read_step(portable, 0, 0, step)
        for kind in (record.frames, record.row, record.append):
            for name, value in kind.items():
                assert np.array_equal(value, written["portable"][step][name]), (name, step)


def test_a_memory_is_not_reopened_with_the_other_setting(stores):
    folder, schema, settings, _ = stores
    with pytest.raises(StoreMismatchError, match="predictor"):
        MemoryStore.open(folder / "shipped.zarr", schema.portable(), settings)
    assert MemoryStore.open(folder / "portable.zarr", schema.portable(), settings).schema == schema.portable()


def test_a_run_with_memory_portable_creates_a_portable_memory(tmp_path):
    """The launch layer's memory: memory.portable=true stamps and writes the portable schema."""
    from macarons_launch.config import plain_config
    from macarons_launch.memory import open_memory
    from macarons_launch.plan import plan_of

    stores = {}
    for portable in (False, True):
        run_dir = tmp_path / f"portable_{portable}"
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
            plain = plain_config(compose("config", overrides=["preset=tiny", f"run_dir={run_dir}",
                                                        f"memory.portable={str(portable).lower()}"]))
        stores[portable] = open_memory(plan_of(plain, run_dir, False, "train"), "train")
    assert stores[True].schema == stores[False].schema.portable() != stores[False].schema
    assert any(a.codec.predictor != "none" for a in stores[False].schema.arrays)
