"""The eight monuments ship in the repository: every file of the manifest is there with its
sha256, and the monument scene groups name exactly those files (the seen and unseen halves
split them without overlap)."""

import hashlib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
ASSETS = ROOT / "assets" / "monuments"


def _manifest() -> dict[str, str]:
    lines = (ASSETS / "SHA256SUMS").read_text().splitlines()
    return {name.strip(): digest for digest, name in (line.split(maxsplit=1) for line in lines if line.strip())}


def _group(name: str) -> list[str]:
    return yaml.safe_load((ROOT / "conf" / "scene" / f"{name}.yaml").read_text())["files"]


def test_every_shipped_monument_has_the_sha256_of_its_manifest():
    manifest = _manifest()
    assert len(manifest) == 8
    assert sorted(p.name for p in ASSETS.glob("*.glb")) == sorted(manifest)
    for name, digest in manifest.items():
        assert hashlib.sha256((ASSETS / name).read_bytes()).hexdigest() == digest, name


def test_the_monument_groups_name_the_shipped_files_and_split_them_in_two():
    shipped = {f"assets/monuments/{name}" for name in _manifest()}
    everything, seen, unseen = (set(_group(g)) for g in ("monuments", "monuments_seen", "monuments_unseen"))
    assert everything == shipped
    assert seen | unseen == shipped and not seen & unseen and (len(seen), len(unseen)) == (6, 2)
    mix = yaml.safe_load((ROOT / "conf" / "scene" / "procedural_and_monuments_seen.yaml").read_text())
    assert set(mix["files"]) == seen and len(mix["procedural"]) == 6
