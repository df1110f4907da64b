"""Nothing that ships names a folder of the machine it was made on: the weights files' metadata
and every file under docs/ and weights/ (and the README) hold no absolute path of a checkout,
neither this one's nor the developers' (/work/...)."""

import re
from pathlib import Path

from macarons_config.paths import portable_path
from models.weights_file import read_weights

ROOT = Path(__file__).resolve().parents[2]
# An absolute path into a home or work folder, or into this checkout wherever it is.
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(?:work|home|root|Users)/|" + re.escape(str(ROOT)))


def test_no_shipped_text_file_names_a_folder_of_a_machine():
    shipped = [ROOT / "README.md", *(p for p in (ROOT / "docs").rglob("*") if p.is_file())]
    found = []
    for path in shipped:
        if path.suffix in (".png", ".jpg", ".gif", ".mp4", ".glb", ".ply"):
            continue
        text = path.read_text(errors="replace")
        found += [f"{path.relative_to(ROOT)}: {m.group(0)!r}" for m in MACHINE_PATH.finditer(text)]
    assert not found, found[:10]


def test_no_shipped_weights_file_names_a_folder_of_a_machine():
    files = sorted((ROOT / "weights").glob("*.pt"))
    assert files
    for path in files:
        _, metadata = read_weights(path)
        assert not MACHINE_PATH.search(repr(metadata)), path.name


def test_a_path_inside_the_repository_is_written_relative_to_it(tmp_path):
    assert portable_path(ROOT / "assets" / "monuments" / "x.glb") == "assets/monuments/x.glb"
    assert portable_path(str(ROOT / "weights" / ".." / "weights" / "w.pt")) == "weights/w.pt"
    assert portable_path(tmp_path / "mine.obj") == str(tmp_path / "mine.obj")        # a user's own file
    assert portable_path("s3://bucket/memory.zarr") == "s3://bucket/memory.zarr"
