"""Where a weights file's networks learned: its metadata's `stages`, one per training run it came
from, oldest first. Written by learner/export_weights.py (learner/training_stages.py); read by
task=evaluate (seen / unseen scenes, and the rule that `macarons`, the RGB-only policy, flies no
file with a perfect-depth stage: evaluation/learned_weights.py).

A stage record (plain data in the file):
    {"track": "rgb" | "perfect_depth", "task": "train" | "replay",
     "networks": [the networks this stage updated], "updates": {network: updates in this stage},
     "cube_initialisation": the fresh start's occupancy / coverage initialisation on cubes ran,
     "started_from": null | {"file": base name, "sha256"} (the file this stage started from,
         whose stages come before it),
     "scenes": [scenes.identity.SceneIdentity.as_record(), ...], the scenes its explorers flew,
     "scenes_from": [the records that said which scenes were flown]}

A file written before stages were recorded (no `stages` key), a learner checkpoint or a bare
state-dict file reads as one unrecorded stage: its scenes unknown, its track the metadata's
`track` where there is one (else unknown).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from macarons_contracts.tracks import TRACKS
from scenes.identity import SceneIdentity, SceneIdentityError

TASKS = ("train", "replay")
NETWORKS = ("depth", "occupancy", "coverage")


class TrainingRecordError(ValueError):
    """A weights file's record of its stages cannot be read; the message names the file."""


@dataclass(frozen=True)
class TrainingStage:
    """One training run behind a weights file.

    recorded: False for the one stage an older file (or a checkpoint, a bare state-dict file) reads
      as; then everything but `track` is None (unknown) and `track` too when the file has no metadata.
    track: "rgb" | "perfect_depth" | None; task: "train" | "replay" | None.
    networks: the networks this stage updated; updates: network -> updates in this stage.
    scenes: the scenes its explorers flew (None: unknown); scenes_from: the records that said so.
    started_from: {"file", "sha256"} of the file the stage started from, or None (fresh networks).
    """

    recorded: bool
    track: str | None
    task: str | None = None
    networks: tuple[str, ...] | None = None
    updates: Mapping[str, int] | None = None
    cube_initialisation: bool | None = None
    started_from: Mapping[str, str] | None = None
    scenes: tuple[SceneIdentity, ...] | None = None
    scenes_from: tuple[str, ...] = ()

    def describe(self) -> str:
        """One line for consoles and errors."""
        if not self.recorded:
            track = "unknown" if self.track is None else repr(self.track)
            return f"not recorded: a file from before weights files listed their stages; track {track}, scenes unknown"
        networks = "+".join(self.networks) if self.networks else "none"
        return (f"track {self.track!r}, task {self.task}, networks {networks}, "
                f"{len(self.scenes)} scene(s) ({', '.join(s.name for s in self.scenes[:6])}"
                f"{', ...' if len(self.scenes) > 6 else ''})")

    def as_record(self) -> dict:
        if not self.recorded:
            raise ValueError("an unrecorded stage is what a file without a record reads as; it is never written")
        return {"track": self.track, "task": self.task, "networks": list(self.networks),
                "updates": {k: int(v) for k, v in self.updates.items()},
                "cube_initialisation": bool(self.cube_initialisation),
                "started_from": None if self.started_from is None else dict(self.started_from),
                "scenes": [scene.as_record() for scene in self.scenes], "scenes_from": list(self.scenes_from)}

    @classmethod
    def from_record(cls, record: Any, where: str) -> "TrainingStage":
        if not isinstance(record, Mapping):
            raise TrainingRecordError(f"{where}: a stage is a mapping, got {type(record).__name__}")
        problems = []
        if record.get("track") not in TRACKS:
            problems.append(f"track {record.get('track')!r} (expected one of {list(TRACKS)})")
        if record.get("task") not in TASKS:
            problems.append(f"task {record.get('task')!r} (expected one of {list(TASKS)})")
        networks = record.get("networks")
        if not isinstance(networks, list) or any(n not in NETWORKS for n in networks):
            problems.append(f"networks {networks!r} (a list of {list(NETWORKS)})")
        updates = record.get("updates")
        if not isinstance(updates, Mapping) or any(
                k not in NETWORKS or isinstance(v, bool) or not isinstance(v, int) for k, v in updates.items()):
            problems.append(f"updates {updates!r} (network -> count)")
        started = record.get("started_from")
        if started is not None and not (isinstance(started, Mapping) and isinstance(started.get("file"), str)
                                        and isinstance(started.get("sha256"), str)):
            problems.append(f"started_from {started!r} (null or {{file, sha256}})")
        scenes = record.get("scenes")
        if not isinstance(scenes, list):
            problems.append(f"scenes {scenes!r} (a list of scene identities)")
        if problems:
            raise TrainingRecordError(f"{where}: " + "; ".join(problems))
        try:
            identities = tuple(SceneIdentity.from_record(s, f"{where}, scene {i}") for i, s in enumerate(scenes))
        except SceneIdentityError as error:
            raise TrainingRecordError(str(error)) from error
        return cls(recorded=True, track=record["track"], task=record["task"], networks=tuple(networks),
                   updates=dict(updates), cube_initialisation=bool(record.get("cube_initialisation")),
                   started_from=None if started is None else dict(started), scenes=identities,
                   scenes_from=tuple(str(s) for s in record.get("scenes_from") or ()))


def stages_of(metadata: Mapping[str, Any] | None, where: str) -> tuple[TrainingStage, ...]:
    """The stages a weights file's metadata records, oldest first; a file without the record
    (or without metadata) reads as one unrecorded stage. TrainingRecordError naming `where` (the
    file) for a record that is there but malformed."""
    if not metadata or "stages" not in metadata:
        track = (metadata or {}).get("track")
        return (TrainingStage(recorded=False, track=track if track in TRACKS else None),)
    stages = metadata["stages"]
    if not isinstance(stages, list) or not stages:
        raise TrainingRecordError(f"{where}: metadata 'stages' is a non-empty list of stages, got {stages!r}")
    return tuple(TrainingStage.from_record(stage, f"{where}: stage {i + 1} of {len(stages)}")
                 for i, stage in enumerate(stages))
