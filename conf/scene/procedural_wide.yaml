# Fifteen procedural training scenes (five seeds of each family), for training runs that fly long
# enough to visit each several times: more scenes to generalise from (scenes/procedural.py).
# Each entry: {family: castle|temple|village, seed: N} (optional: name, and any
# key of `settings` below to override it for that scene).
procedural:
  - {family: castle, seed: 0}
  - {family: temple, seed: 0}
  - {family: village, seed: 0}
  - {family: castle, seed: 1}
  - {family: temple, seed: 1}
  - {family: village, seed: 1}
  - {family: castle, seed: 2}
  - {family: temple, seed: 2}
  - {family: village, seed: 2}
  - {family: castle, seed: 3}
  - {family: temple, seed: 3}
  - {family: village, seed: 3}
  - {family: castle, seed: 4}
  - {family: temple, seed: 4}
  - {family: village, seed: 4}
files: []
# For `files` entries only (procedural scenes are z-up): auto = y for glb/gltf/obj, z otherwise.
up_axis: auto
ground: true
# Scene settings; every length is a fraction of the scene box (unit-free).
settings:
  grid_poses: null          # approximate poses in the grid; null: camera.grid_poses of the preset
  elevations_deg: [-60, -30, 0, 30, 60]
  n_azimuths: 10
  camera_box_margin: 0.35   # horizontal margin, fraction of the box's largest horizontal extent
  camera_box_top: 0.4       # fraction of the box height above its top
  camera_box_bottom: 0.08   # lowest cameras this fraction of the box height above the ground
  clearance: 0.03           # poses nearer geometry than this fraction of the box diagonal are invalid
  n_start_poses: 5
  start_min_fraction: 0.25  # a start pose has at least this share of pixels on non-ground geometry
  start_seed: 0
  ground_extent: 4.0        # ground half-size, multiple of the camera box's horizontal half-extent
  box: null                 # explicit scene box [minx, miny, minz, maxx, maxy, maxz] in world units
