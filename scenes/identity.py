"""What makes a scene the same scene wherever it is loaded from: a file scene is its mesh file's
bytes (SHA-256; the file's base name is kept for people, never a path, which differs between
machines), a procedural scene its family and seed (scenes/procedural.py builds the same mesh from
them everywhere). The scene's name is kept for people too and is no part of the identity: two
configs may name one scene differently.

A weights file records the identities of the scenes its networks trained on
(macarons_contracts/training_record.py), and task=evaluate matches the scenes it flies against
them (seen / unseen). For a multi-file format (a .gltf with external buffers) the identity is the
named file's bytes only.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from scenes.config import FAMILIES, SceneConfig

SOURCES = ("file", "procedural")


class SceneIdentityError(ValueError):
    """A scene identity cannot be computed or read; the message names the file or record."""


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of the file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class SceneIdentity:
    """source: "file" (file: the mesh file's base name, sha256: hex digest of its bytes) or
    "procedural" (family, seed); name: the scene's name where it was recorded (for people)."""

    source: str
    name: str
    file: str | None = None
    sha256: str | None = None
    family: str | None = None
    seed: int | None = None

    @property
    def key(self) -> tuple:
        """What two identities of the same scene share: ("file", sha256) or ("procedural",
        family, seed)."""
        if self.source == "file":
            return ("file", self.sha256)
        return ("procedural", self.family, self.seed)

    def describe(self) -> str:
        if self.source == "file":
            return f"{self.name} (file {self.file}, sha256 {self.sha256[:12]}...)"
        return f"{self.name} (procedural {self.family}, seed {self.seed})"

    def as_record(self) -> dict:
        """Plain data for a weights file's metadata or a results file."""
        if self.source == "file":
            return {"source": "file", "name": self.name, "file": self.file, "sha256": self.sha256}
        return {"source": "procedural", "name": self.name, "family": self.family, "seed": self.seed}

    @classmethod
    def from_record(cls, record: Any, where: str) -> "SceneIdentity":
        """The identity as_record wrote; SceneIdentityError naming `where` for anything else."""
        if not isinstance(record, Mapping) or record.get("source") not in SOURCES:
            raise SceneIdentityError(f"{where}: a scene identity is a mapping with source 'file' or "
                                     f"'procedural', got {record!r}")
        name = record.get("name")
        if not isinstance(name, str):
            raise SceneIdentityError(f"{where}: scene identity without a name: {dict(record)!r}")
        if record["source"] == "file":
            file, sha256 = record.get("file"), record.get("sha256")
            if not isinstance(file, str) or "/" in file or "\\" in file:
                raise SceneIdentityError(f"{where}: a file scene's 'file' is the mesh file's base name, "
                                         f"got {file!r}")
            if not isinstance(sha256, str) or len(sha256) != 64 or any(c not in "0123456789abcdef" for c in sha256):
                raise SceneIdentityError(f"{where}: scene {name!r}: sha256 is 64 lowercase hex digits, got {sha256!r}")
            return cls(source="file", name=name, file=file, sha256=sha256)
        family, seed = record.get("family"), record.get("seed")
        if family not in FAMILIES or isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SceneIdentityError(f"{where}: scene {name!r}: a procedural scene has a family of "
                                     f"{list(FAMILIES)} and a seed >= 0, got family {family!r}, seed {seed!r}")
        return cls(source="procedural", name=name, family=family, seed=seed)


def scene_identity(config: SceneConfig) -> SceneIdentity:
    """The identity of a configured scene; a file scene's file is read (SceneIdentityError naming
    it when it cannot be)."""
    if config.source == "procedural":
        return SceneIdentity(source="procedural", name=config.name, family=config.family, seed=int(config.seed))
    path = Path(config.path)
    try:
        digest = file_sha256(path)
    except OSError as error:
        raise SceneIdentityError(f"{path}: the mesh file of scene {config.name!r} cannot be read to "
                                 f"identify it ({error.strerror or error})") from error
    return SceneIdentity(source="file", name=config.name, file=path.name, sha256=digest)
