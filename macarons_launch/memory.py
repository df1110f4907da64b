"""The memory a training or replay run uses: opened or created, checked against the explorer
config and against the run's training track (plan.SystemPlan gives the settings)."""

from __future__ import annotations

from pathlib import Path

from macarons_config.errors import ConfigError


def open_memory(plan, task: str, write: bool = True):
    """The run's memory: created on a first run, opened (and checked to match the explorer
    config) on a resume; for task=replay any MACARONS memory whose images have the camera's size.
    A memory whose trajectories were flown in another track is refused (see memory_depths).
    write=False: the same checks, writing nothing (before the run is accepted); None where a
    training run would create the memory."""
    from memory_store import MemoryStore
    from memory_store.errors import NotAStoreError
    from macarons_contracts.step_record import explorer_schema, macarons_store_settings

    spec = plan.explorer
    camera = spec.scenes.camera
    if task == "replay":
        store = MemoryStore.open(plan.memory_url, read_only=True)
        size = list(store.settings.shaping.get("image_size", []))
        if size != [camera.width, camera.height]:
            raise ConfigError("camera", f"the memory {plan.memory_url} holds {size} (width, height) images, "
                                        f"the camera renders {[camera.width, camera.height]}")
    else:
        schema = explorer_schema(spec.explorer, spec.models, camera.height, camera.width)
        if spec.memory.portable:
            schema = schema.portable()
        settings = macarons_store_settings(spec.explorer, camera.height, camera.width, spec.memory.slots_per_explorer)
        if not write:
            try:
                store = MemoryStore.open(plan.memory_url, schema, settings, read_only=True)
            except NotAStoreError:
                local = Path(plan.memory_url) if "://" not in plan.memory_url else None
                if plan.resumed or (local is not None and local.is_dir() and any(local.iterdir())):
                    raise
                return None
        else:
            store = (MemoryStore.open(plan.memory_url, schema, settings) if plan.resumed
                     else MemoryStore.open_or_create(plan.memory_url, schema, settings))
    if not write:
        check_metadata(store, plan)
    check_memory_track(store, plan)
    return store


def check_metadata(store, plan) -> None:
    """Before the run is accepted (Ray not started): ConfigError naming the first damaged or
    missing zarr.json of the memory's groups and arrays (memory_store.check.metadata_problems).
    An explorer would otherwise commit steps into a damaged memory and the learner fail on it
    after Ray had started."""
    from memory_store.check import metadata_problems

    problems = metadata_problems(store)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ConfigError("memory.url", f"the memory {plan.memory_url} is damaged: {problems[0]}{more}; "
                                        f"python -m memory_store.check {plan.memory_url} lists every problem")


def memory_depths(store) -> set[str]:
    """The depth sources ("network", "ground_truth") the memory's kept trajectories were flown
    with (the explorer records it in each trajectory's attributes)."""
    from memory_store import layout

    depths = set()
    for explorer in store.explorer_ids():
        table = store.read_commit_table(explorer)
        group = store.explorer_group(explorer)
        for slot in range(store.settings.slots_per_explorer):
            if table[slot, layout.TRAJECTORY] < 0:
                continue
            try:
                extra = dict(group[layout.slot_name(slot)].attrs).get("extra") or {}
            except KeyError:          # a slot whose first write has not landed: nothing to replay yet
                continue
            if extra.get("depth"):
                depths.add(str(extra["depth"]))
    return depths


def check_memory_track(store, plan) -> None:
    """Occupancy and coverage targets carved from network depth and from the renderer's are not
    the same experiment: a run replays only trajectories flown in its own track."""
    from workers.config import TRACKS

    flown = memory_depths(store)
    foreign = flown - {TRACKS[plan.track]}
    if foreign:
        tracks = sorted(track for track, depth in TRACKS.items() if depth in flown)
        raise ConfigError("track", f"the memory {plan.memory_url} holds trajectories of track(s) {tracks} "
                                   f"(depth {sorted(flown)}); this run's track is {plan.track!r}. Pass "
                                   f"track=<the memory's track> or use another memory")
