"""How files that leave a machine (results, trajectory files, weights metadata, docs) name a
path: relative to the repository when the path lies inside it, so that nothing shipped names a
folder of the machine it was made on; a path outside the repository (a user's own mesh) stays
as given, since only its owner can resolve it."""

from __future__ import annotations

from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]


def portable_path(path: str | Path, root: Path = REPOSITORY) -> str:
    """`path` relative to `root` when inside it (resolved, links followed), else unchanged."""
    text = str(path)
    if "://" in text:                       # a URL (an object store): not a path of this machine
        return text
    try:
        return Path(text).expanduser().resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return text
