"""Whether a launch may use a run folder, decided before anything is written there.

A run folder's `config.yaml` is the run's config. `resume=<run>` continues the run with it;
the command may change only the keys of CHANGEABLE_ON_RESUME (how many explorers, how long,
how Ray runs, the display, fault injection): any other key it sets to a value that differs
from the run's is refused, with the keys named. A group override (`preset=cpu`) sets every key
of that group option; it is refused where those keys differ from the run's. The run's own
command-line overrides are kept in `overrides.yaml`, so that a resume's overrides are read as
changes to that command (`resume=<run> preset=tiny` on a `preset=tiny explorer.steps=5` run
changes nothing); for a run made before that file existed, the group option's keys are compared
as the option sets them. A launch with `run_dir=<a folder holding a run>` and no `resume` is
accepted only if its whole config agrees with the run's, outside the same changeable keys.
An evaluation's folder is resumed by the same rules with its own changeable keys,
CHANGEABLE_ON_EVALUATION_RESUME (its starts, its policies, its Ray actors, its progress bar),
taken from the command only where the command sets them (resolved_evaluation).

Then the launch claims the folder (lock: the run folder, and the memory it writes: a lock file
beside a local memory, a lease object beside one on an object store, object_lock) and
runs its remaining checks under that lock; a refusal releases it and removes what the claim
created (lock files, folders that did not exist), so a refused launch leaves the folder as it
found it. Once accepted, the Ray processes a dead earlier session of the folder left running
are stopped (processes).

No file of a run folder is a symbolic link (check_links): a run writes its records there (its
lock, config.yaml, summary.json, checkpoints, metrics), and through a link planted in a folder
that anyone else can write it would overwrite the link's target. A link is refused naming it,
before the folder's config.yaml is even read; the writes themselves never follow one either
(macarons_config.safe_files).
"""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import OmegaConf

from macarons_config.errors import ConfigError
from macarons_config.safe_files import UnsafeFileError, refuse_link
from macarons_launch.config import CONF, plain_config, run_dir_of

# What a resume may change: explorers, budget, Ray, the display and polling, fault injection.
CHANGEABLE_ON_RESUME = ("workers", "budget", "ray", "train", "fault")
# ... and where the networks run (a run may move to a GPU and back): the same computation.
CHANGEABLE_DEVICES = ("learner.device", "explorer.device")
# ... and whether a resume whose learner checkpoint is missing or unreadable may start the
# learner fresh: the command's say for its own session (training.fresh_start).
CHANGEABLE_START = ("learner.fresh_on_resume",)
# ... and how much of a damaged memory the run tolerates: what it checks, not what it computes.
CHANGEABLE_CHECKS = ("learner.max_refused_share",)
TRAINING_CHANGEABLE = CHANGEABLE_ON_RESUME + CHANGEABLE_DEVICES + CHANGEABLE_START + CHANGEABLE_CHECKS
CHANGEABLE = ", ".join(TRAINING_CHANGEABLE)
# What a resume of an evaluation may change: how many of the seeded starts (the first N), which
# policies, how many Ray actors fly, the progress bar; the rest decides what a trajectory is.
CHANGEABLE_ON_EVALUATION_RESUME = ("evaluation.n_starts", "policy", "workers", "evaluation.progress",
                                   # whether `macarons` may fly perfect-depth stages: not what a trajectory is
                                   "evaluation.allow_perfect_depth_stages")
# Where the run is, not what it computes.
PLACE_KEYS = ("resume", "run_dir", "hydra")
OVERRIDES = "overrides.yaml"
# Folders of a run folder that hold data of their own, not the run's records: a memory is many
# chunk files written by zarr (and may be a link to a larger disk, by its owner's choice).
NOT_RECORDS = ("memory.zarr",)


def check_links(folder: Path, key: str, also: tuple[Path, ...] = ()) -> None:
    """ConfigError (key `key`) naming the first symbolic link among the files and folders of
    the run folder `folder` (its memory's content aside), or among `also` (a memory's lock
    file). Read-only, so it runs before anything else looks into the folder."""
    try:
        for path in also:
            refuse_link(path)
        if folder.is_symlink():
            refuse_link(folder)
        if not folder.is_dir():
            return
        for root, folders, files in os.walk(folder):
            if Path(root) == folder:
                folders[:] = [name for name in folders if name not in NOT_RECORDS]
                files = [name for name in files if name not in NOT_RECORDS]
            for name in files + folders:
                refuse_link(Path(root) / name)
    except UnsafeFileError as error:
        raise ConfigError(key, str(error)) from None


class _Absent:
    def __repr__(self) -> str:
        return "(absent)"


ABSENT = _Absent()


def task_of(cfg) -> str | None:
    """The task to run: the command's, or on a resume the run's (a task=replay run resumed
    without `task=replay` on the command line stays a replay, not a training run writing into
    the memory it replays; an evaluation resumed stays an evaluation; a `task=` that differs is
    refused with the other keys it changes)."""
    resume = cfg.get("resume")
    if resume is None:
        return cfg.get("task_name")
    folder = Path(str(resume)).expanduser().resolve()
    check_links(folder, "resume")
    saved = folder / "config.yaml"
    return OmegaConf.load(saved).get("task_name") if saved.is_file() else cfg.get("task_name")


def resolved_config(cfg, overrides: list[str] | None) -> tuple[dict, Path, bool]:
    """(plain config, run folder, resumed). `resume=<run folder>` takes that run's config.yaml,
    with the CHANGEABLE_ON_RESUME keys from this command; a command that changes another key, or
    a new launch into a folder holding a different run, is refused (ConfigError). `overrides`:
    the command line's; None (a caller that composed the config itself) compares the whole
    composed config."""
    plain = plain_config(cfg)
    resume = plain.get("resume")
    if resume is None:
        run_dir = run_dir_of(cfg)
        check_links(run_dir, "run_dir")
        saved = run_dir / "config.yaml"
        if saved.is_file():
            run = plain_config(OmegaConf.load(saved))
            changes = differences(run, plain, set(leaves(plain)) | set(leaves(run)))
            if changes:
                raise ConfigError("run_dir", f"{run_dir} holds a run whose config differs from this command's in "
                                             f"{describe(changes)}. Continue that run with resume={run_dir} (it may "
                                             f"change only {CHANGEABLE}), or use another run_dir")
        return plain, run_dir, False
    folder = _resumed_folder(plain)
    base = plain_config(OmegaConf.load(folder / "config.yaml"))
    if not (folder / "memory.zarr").exists() and not (base.get("memory") or {}).get("url"):
        raise ConfigError("resume", f"{folder} holds no memory.zarr to continue")
    _refuse_changes(folder, base, plain, overrides, TRAINING_CHANGEABLE)
    for key in TRAINING_CHANGEABLE:
        _carry(base, plain, key)
    base["resume"] = str(folder)
    return base, folder, True


def resolved_evaluation(cfg, overrides: list[str] | None) -> tuple[dict, Path]:
    """(plain config, run folder) of `resume=<evaluation folder>`: that evaluation's config.yaml
    with the CHANGEABLE_ON_EVALUATION_RESUME keys the command sets (the others stay the
    evaluation's: `resume=<folder>` alone keeps its starts, policies and workers); a command that
    changes another key is refused naming it (ConfigError), before anything is written.
    `overrides`: the command line's; None (a caller that composed the config itself) compares
    the whole composed config and takes every changeable key from it."""
    plain = plain_config(cfg)
    folder = _resumed_folder(plain)
    base = plain_config(OmegaConf.load(folder / "config.yaml"))
    if base.get("task_name") != "evaluate":
        raise ConfigError("resume", f"{folder} holds a task={base.get('task_name')} run, not an evaluation")
    if overrides is not None:
        # `task=evaluate` is the evaluation's own task (command_line.expand_aliases adds it): no change.
        overrides = [line for line, o in zip(overrides, _parse(overrides))
                     if not (o.key_or_group == "task" and o.value() == "evaluate")]
    _refuse_changes(folder, base, plain, overrides, CHANGEABLE_ON_EVALUATION_RESUME)
    if overrides is None:
        asked = CHANGEABLE_ON_EVALUATION_RESUME
    else:
        named = [o.key_or_group for o in _parse(overrides)]
        asked = [key for key in CHANGEABLE_ON_EVALUATION_RESUME if any(_covers(key, name) for name in named)]
    for key in asked:
        _carry(base, plain, key)
    base["resume"] = str(folder)
    return base, folder


def _resumed_folder(plain: dict) -> Path:
    """The folder `resume=` names, once it is known to hold a run and the command's run_dir,
    if any, is that folder."""
    folder = Path(str(plain["resume"])).expanduser().resolve()
    check_links(folder, "resume")
    if not (folder / "config.yaml").is_file():
        raise ConfigError("resume", f"{folder} is not a run folder (no config.yaml there)")
    if plain.get("run_dir") and Path(str(plain["run_dir"])).expanduser().resolve() != folder:
        raise ConfigError("run_dir", f"resume={folder} continues the run in its own folder; drop "
                                     f"run_dir={plain['run_dir']}")
    return folder


def _refuse_changes(folder: Path, base: dict, plain: dict, overrides: list[str] | None,
                    changeable: tuple[str, ...]) -> None:
    original = folder / OVERRIDES
    changes = resume_changes(base, plain, overrides,
                             [str(line) for line in OmegaConf.load(original)] if original.is_file() else None,
                             changeable)
    if changes:
        raise ConfigError("resume", f"resume={folder} continues that run with its own config.yaml; this command "
                                    f"changes {describe(changes)}. A resume may change only "
                                    f"{', '.join(changeable)}: for other settings start a new run "
                                    f"(another run_dir)")


def _carry(base: dict, plain: dict, key: str) -> None:
    """base[key] = plain[key] (a dotted key) where the command's config has it and base has its
    section."""
    value = value_at(plain, key)
    *sections, name = key.split(".")
    target = base
    for section in sections:
        target = target.get(section) if isinstance(target, dict) else None
    if value is not ABSENT and isinstance(target, dict):
        target[name] = value


def resume_changes(saved: dict, composed: dict, overrides: list[str] | None,
                   original: list[str] | None,
                   changeable: tuple[str, ...] = TRAINING_CHANGEABLE) -> list[tuple[str, object, object]]:
    """(key, the run's value, the asked value) for every key outside `changeable` (sections or
    dotted keys; a training run's by default) and PLACE_KEYS that the resume command sets to
    another value than the run's config.yaml."""
    if overrides is None:
        return differences(saved, composed, set(leaves(composed)), changeable)
    typed = [o for o in _parse(overrides) if _compared(o.key_or_group, changeable)]
    if not typed:
        return []
    keys = {o.key_or_group for o in typed if not _is_group(o.key_or_group)}
    if original is not None:
        # The run's own command with this one's overrides in place of the same keys'.
        replaced = {o.key_or_group for o in typed}
        kept = [o.input_line for o in _parse(original) if not o.key_or_group.startswith("hydra")]
        merged = [line for line, o in zip(kept, _parse(kept)) if o.key_or_group not in replaced]
        merged += [o.input_line for o in typed]
        before, asked = _compose(kept), _compose(merged)
        flat_before, flat_asked = leaves(before), leaves(asked)
        keys |= {key for key in set(flat_before) | set(flat_asked)
                 if flat_before.get(key, ABSENT) != flat_asked.get(key, ABSENT)}
    else:
        asked = composed
        for o in typed:
            if _is_group(o.key_or_group):
                keys |= group_keys(o.key_or_group, o.value())
    return differences(saved, asked, keys, changeable)


def group_keys(group: str, option) -> set[str]:
    """The keys a group option sets, as Hydra composes it: those that differ between the config
    with that option and the config without the group."""
    with_option = leaves(_compose([f"{group}={option}"], resolve=False))
    without = leaves(_compose([f"~{group}"], resolve=False))
    return {key for key in set(with_option) | set(without) if with_option.get(key, ABSENT) != without.get(key, ABSENT)}


def differences(saved: dict, asked: dict, keys,
                changeable: tuple[str, ...] = TRAINING_CHANGEABLE) -> list[tuple[str, object, object]]:
    out = []
    for key in sorted(k for k in keys if _compared(k, changeable)):
        before, after = value_at(saved, key), value_at(asked, key)
        if before != after:
            out.append((key, before, after))
    return out


def describe(changes, limit: int = 10) -> str:
    shown = "; ".join(f"{key} (run {before!r}, this command {after!r})" for key, before, after in changes[:limit])
    more = f"; ... and {len(changes) - limit} more" if len(changes) > limit else ""
    return f"{len(changes)} key(s): {shown}{more}"


def value_at(tree, key: str):
    for part in key.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return ABSENT
        tree = tree[part]
    return tree


def leaves(tree, prefix: str = "") -> dict:
    """Dotted key -> value of every non-mapping value (lists are values)."""
    if not isinstance(tree, dict) or (prefix and not tree):
        return {prefix: tree} if prefix else {}
    out = {}
    for key, value in tree.items():
        out.update(leaves(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def _compared(key: str, changeable: tuple[str, ...] = TRAINING_CHANGEABLE) -> bool:
    dotted = key.replace("/", ".")
    return dotted.split(".")[0] not in PLACE_KEYS and not any(_covers(c, dotted) for c in changeable)


def _covers(changeable: str, key: str) -> bool:
    """Whether the changeable section or key covers `key` (itself or a key inside it)."""
    key = key.replace("/", ".")
    return key == changeable or key.startswith(changeable + ".")


def _is_group(key: str) -> bool:
    return (CONF / key).is_dir()


def _parse(lines: list[str]):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return OverridesParser.create().parse_overrides(list(lines))


def _compose(overrides: list[str], resolve: bool = True) -> dict:
    """The project's config with these overrides, as Hydra composes it (inside the running Hydra
    app, or on its own)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        cfg = compose("config", overrides=list(overrides))
    else:
        with initialize_config_dir(config_dir=str(CONF), version_base=None):
            cfg = compose("config", overrides=list(overrides))
    return plain_config(cfg, resolve=resolve)


class Claim:
    """The run folder (and the memory a training run writes) locked for this launch. refuse():
    give it back as it was; accept(): the run goes ahead; release(): at the end of the run."""

    def __init__(self, run_dir: Path, memory_url: str | None, key: str):
        from macarons_launch.lock import RUN_LOCK, acquire, memory_lock_path

        self.run_dir = Path(run_dir)
        self.created: list[Path] = []
        self.locks = []
        lock = memory_lock_path(memory_url) if memory_url else None
        # Before the first lock file is made: a link anywhere the run writes is refused first.
        check_links(self.run_dir, key, () if lock is None else (lock,))
        try:
            self._make(self.run_dir)
            self.locks.append(acquire(self.run_dir / RUN_LOCK, f"run folder {self.run_dir}", key))
            if lock is not None and lock.parent != self.run_dir:
                self._make(lock.parent)
            if lock is not None:
                self.locks.append(acquire(lock, f"memory {memory_url}", "memory.url"))
            elif memory_url:  # on an object store: a lease object beside it
                from macarons_launch.object_lock import acquire_object

                self.locks.append(acquire_object(memory_url, f"memory {memory_url}", "memory.url"))
        except BaseException:
            self.refuse()
            raise

    def _make(self, folder: Path) -> None:
        missing = [p for p in [folder, *folder.parents] if not p.exists()]
        folder.mkdir(parents=True, exist_ok=True)
        self.created += reversed(missing)        # outermost first, removed last

    def refuse(self) -> None:
        self.release()
        for folder in reversed(self.created):
            try:
                folder.rmdir()                    # only if still empty
            except OSError:
                pass

    def accept(self) -> list[str]:
        """Console lines: stale locks taken over, leftover processes of a dead session stopped."""
        from macarons_launch.lock import describe as holder
        from macarons_launch.processes import stop_leftovers

        lines = [f"{lock.path}: took over the lock of {holder(lock.previous)}, which has ended"
                 for lock in self.locks if lock.previous]
        stopped = stop_leftovers(self.run_dir)
        if stopped:
            lines.append(f"stopped {len(stopped)} process(es) that a dead earlier session of this run left "
                         f"running: " + ", ".join(f"{p['pid']} ({p['name'][:40]})" for p in stopped))
        return lines

    def release(self) -> None:
        for lock in reversed(self.locks):
            lock.release()
        self.locks = []
