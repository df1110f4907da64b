# The two monuments kept unseen by the paper's protocol (monuments_seen.yaml trains on the
# other six): the last two of monuments.yaml in its (alphabetical) order.
procedural: []
files:
  - assets/monuments/0ad_romans_triumphal_arch.glb
  - assets/monuments/0ad_seleucids_wonder.glb
up_axis: auto
# Outdoor monuments stand on a textured ground plane (excluded from coverage points).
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
