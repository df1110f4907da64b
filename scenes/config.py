"""Typed, validated configuration of the scenes room.

Built once from plain dicts (the `scene:` and `camera:` sections of the
composed config) by the launch layer; nothing here reads Hydra. Every length is
a fraction of the scene box, so no setting depends on a scene's units.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

from macarons_config.errors import ConfigError
from macarons_config.readers import boolean, integer, number, reject_unknown, section_mapping, sequence, text

PROJECT_ROOT = Path(__file__).resolve().parent.parent
FAMILIES = ("castle", "temple", "village")
UP_AXES = ("auto", "x", "y", "z")


@dataclass(frozen=True)
class CameraConfig:
    """Image size and field of view (on the short side) of every render,
    plus the default size of the pose grid (approximate number of poses)."""

    height: int = 90
    width: int = 160
    fov_deg: float = 60.0
    grid_poses: int = 10_000
    # RGB rays per pixel side (the RGB of a pixel is the mean of supersample**2 rays), scenes/render.py.
    supersample: int = 1

    @classmethod
    def from_dict(cls, d, key: str = "camera") -> "CameraConfig":
        d = section_mapping(d, key)
        reject_unknown(d, [f.name for f in fields(cls)], key)
        default = cls()
        return cls(
            height=integer(d.get("height", default.height), f"{key}.height", 1),
            width=integer(d.get("width", default.width), f"{key}.width", 1),
            fov_deg=number(d.get("fov_deg", default.fov_deg), f"{key}.fov_deg", 0.0, 179.0, low_open=True),
            grid_poses=integer(d.get("grid_poses", default.grid_poses), f"{key}.grid_poses", 1),
            supersample=integer(d.get("supersample", default.supersample), f"{key}.supersample", 1),
        )


# Settings a scene entry may override; defaults in SceneConfig.
SETTING_KEYS = ("ground", "box", "grid_poses", "elevations_deg", "n_azimuths", "camera_box_margin",
                "camera_box_top", "camera_box_bottom", "clearance", "n_start_poses",
                "start_min_fraction", "start_seed", "ground_extent", "up_axis")


@dataclass(frozen=True)
class SceneConfig:
    """One scene and its settings (every length relative to the scene box).

    source: "procedural" (family + seed) or "file" (path).
    up_axis: "x" | "y" | "z", or "auto" (files: y for glb/gltf/obj, else z).
    ground: add a textured ground plane under the geometry.
    box: explicit scene box (min x, min y, min z, max x, max y, max z) in
        world units, or None for the bounds of the non-ground geometry.
    grid_poses: approximate number of grid poses; None: camera.grid_poses.
    elevations_deg, n_azimuths: the orientation grid (azimuths evenly spaced).
    camera_box_margin: horizontal margin of the camera box, a fraction of the
        box's horizontal extent added on each side.
    camera_box_top / camera_box_bottom: fractions of the box height added
        above its top / left free above the ground (or the box bottom).
    clearance: poses closer than this fraction of the box diagonal to
        geometry are invalid.
    n_start_poses, start_min_fraction, start_seed: seeded start poses, each
        with at least this fraction of low-res pixels on non-ground geometry.
    ground_extent: half-size of the ground plane, a multiple of the camera
        box's largest horizontal half-extent.
    """

    name: str
    source: str
    family: str | None = None
    seed: int = 0
    path: str | None = None
    up_axis: str = "auto"
    ground: bool = True
    box: tuple[float, ...] | None = None
    grid_poses: int | None = None
    elevations_deg: tuple[float, ...] = (-60.0, -30.0, 0.0, 30.0, 60.0)
    n_azimuths: int = 10
    camera_box_margin: float = 0.35
    camera_box_top: float = 0.4
    camera_box_bottom: float = 0.08
    clearance: float = 0.03
    n_start_poses: int = 5
    start_min_fraction: float = 0.25
    start_seed: int = 0
    ground_extent: float = 4.0

    @classmethod
    def from_dict(cls, d, key: str = "scene", defaults: dict | None = None,
                  root: Path = PROJECT_ROOT) -> "SceneConfig":
        """From an entry such as {family: castle, seed: 3} or {path: a.obj, up_axis: z},
        with shared settings in `defaults` (keys of SETTING_KEYS)."""
        d = section_mapping(d, key)
        reject_unknown(d, ("name", "family", "seed", "path") + SETTING_KEYS, key)
        merged = dict(defaults or {})
        merged.update({k: v for k, v in d.items() if k in SETTING_KEYS})
        family, seed, source, path, name = _source(d, key, root)
        s = lambda k: f"{key}.{k}" if k in d else f"scene.settings.{k}"  # noqa: E731
        default = cls(name="", source="file")
        get = lambda k: merged.get(k, getattr(default, k))  # noqa: E731
        up_axis = get("up_axis")
        if up_axis not in UP_AXES:
            raise ConfigError(s("up_axis"), f"must be one of {', '.join(UP_AXES)}, got {up_axis!r}")
        if source == "procedural" and up_axis not in ("auto", "z"):
            raise ConfigError(s("up_axis"), "procedural scenes are built z-up; leave it 'auto' or 'z'")
        box = get("box")
        if box is not None:
            box = _box(box, s("box"))
        elevations = tuple(number(v, s("elevations_deg"), -89.0, 89.0)
                           for v in sequence(get("elevations_deg"), s("elevations_deg")))
        if not elevations or list(elevations) != sorted(set(elevations)):
            raise ConfigError(s("elevations_deg"), f"needs distinct increasing angles in [-89, 89], got {elevations}")
        n_azimuths = integer(get("n_azimuths"), s("n_azimuths"), 1)
        grid_poses = get("grid_poses")
        if grid_poses is not None:
            grid_poses = integer(grid_poses, s("grid_poses"), 1)
            check_grid_size(grid_poses, len(elevations), n_azimuths, s("grid_poses"))
        return cls(
            name=str(name), source=source, family=family, seed=seed, path=path,
            up_axis=up_axis, ground=boolean(get("ground"), s("ground")), box=box,
            grid_poses=grid_poses, elevations_deg=elevations, n_azimuths=n_azimuths,
            camera_box_margin=number(get("camera_box_margin"), s("camera_box_margin"), 0.0, 10.0),
            camera_box_top=number(get("camera_box_top"), s("camera_box_top"), 0.0, 10.0),
            camera_box_bottom=number(get("camera_box_bottom"), s("camera_box_bottom"), 0.0, 1.0),
            clearance=number(get("clearance"), s("clearance"), 0.0, 0.5),
            n_start_poses=integer(get("n_start_poses"), s("n_start_poses"), 1),
            start_min_fraction=number(get("start_min_fraction"), s("start_min_fraction"), 0.0, 1.0),
            start_seed=integer(get("start_seed"), s("start_seed"), 0),
            ground_extent=number(get("ground_extent"), s("ground_extent"), 1.0, 100.0),
        )


def _source(d: dict, key: str, root: Path) -> tuple:
    """(family, seed, source, path, name) of a scene entry: procedural (family + seed) or a file."""
    if ("family" in d) == ("path" in d):
        raise ConfigError(key, "an entry needs exactly one of 'family' (procedural) or 'path' (file)")
    if "family" in d:
        family = d["family"]
        if family not in FAMILIES:
            raise ConfigError(f"{key}.family", f"unknown scene family {family!r} (known: {', '.join(FAMILIES)})")
        seed = integer(d.get("seed", 0), f"{key}.seed", 0)
        return family, seed, "procedural", None, d.get("name") or f"{family}_{seed}"
    text(d["path"], f"{key}.path", "a file path")
    resolved = Path(d["path"]).expanduser()
    if not resolved.is_absolute():
        resolved = (root / resolved).resolve()
    return None, 0, "file", str(resolved), d.get("name") or resolved.stem


def _box(value, key: str) -> tuple:
    box = tuple(number(v, key) for v in sequence(value, key))
    if len(box) != 6:
        raise ConfigError(key, f"expected [min x, min y, min z, max x, max y, max z], got {len(box)} numbers")
    if any(box[i + 3] <= box[i] for i in range(3)):
        raise ConfigError(key, f"maximum must exceed minimum on every axis, got {box}")
    return box


def check_grid_size(grid_poses: int, n_elevations: int, n_azimuths: int, key: str) -> None:
    """The grid has at least two positions per axis, so every pose has neighbours."""
    smallest = 8 * n_elevations * n_azimuths
    if grid_poses < smallest:
        raise ConfigError(key, f"a grid of {grid_poses} poses is too small to have neighbours: "
                               f"needs at least 2 x 2 x 2 positions x {n_elevations} elevations x "
                               f"{n_azimuths} azimuths = {smallest}")


@dataclass(frozen=True)
class ScenesConfig:
    """The list of scenes to load and the camera that renders them."""

    scenes: tuple[SceneConfig, ...]
    camera: CameraConfig

    @classmethod
    def from_dict(cls, scene, camera=None, root: Path = PROJECT_ROOT) -> "ScenesConfig":
        """From the `scene:` section ({procedural: [...], files: [...], up_axis,
        ground, settings: {...}}) and the `camera:` section."""
        d = section_mapping(scene, "scene")
        reject_unknown(d, ("procedural", "files", "up_axis", "ground", "settings"), "scene")
        camera_config = CameraConfig.from_dict(camera)
        settings = section_mapping(d.get("settings"), "scene.settings")
        reject_unknown(settings, [k for k in SETTING_KEYS if k not in ("up_axis", "ground")], "scene.settings")
        scenes = []
        for i, entry in enumerate(sequence(d.get("procedural") or [], "scene.procedural")):
            scenes.append(SceneConfig.from_dict(entry, f"scene.procedural[{i}]", settings, root))
        file_defaults = dict(settings)
        for k in ("up_axis", "ground"):
            if k in d:
                file_defaults[k] = d[k]
        for i, entry in enumerate(sequence(d.get("files") or [], "scene.files")):
            entry = {"path": entry} if isinstance(entry, str) else entry
            scenes.append(SceneConfig.from_dict(entry, f"scene.files[{i}]", file_defaults, root))
        if not scenes:
            raise ConfigError("scene", "no scenes: give scene.procedural entries or scene.files paths")
        names = [s.name for s in scenes]
        duplicate = next((n for n in names if names.count(n) > 1), None)
        if duplicate is not None:
            raise ConfigError("scene", f"two scenes are named {duplicate!r}; give one a 'name'")
        for s in scenes:
            if s.grid_poses is None:
                check_grid_size(camera_config.grid_poses, len(s.elevations_deg), s.n_azimuths, "camera.grid_poses")
        return cls(scenes=tuple(scenes), camera=camera_config)

    @classmethod
    def from_cfg(cls, cfg, root: Path = PROJECT_ROOT) -> "ScenesConfig":
        """From the composed config as a plain dict (its `scene` and `camera` sections)."""
        return cls.from_dict(cfg.get("scene"), cfg.get("camera"), root)
