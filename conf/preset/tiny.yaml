# @package _global_
# Preset "tiny". Each room owns one top-level section below; edit only your own.
preset_name: tiny

# evaluation room (ground-truth coverage benchmark); lengths are fractions of the box diagonal.
evaluation:
  n_points: 2000
  steps: 8
  n_starts: 2
  frames_per_step: 2
  sensor_range: 1.0
  depth_tolerance: 0.005
  cover_distance: 0.03
  voxel_cells: 16
  ray_stride: 4
  progress: false

# scenes room: every render's image size and field of view (short side), and the
# approximate pose-grid size per scene (coarse grid (2 x 2 x 2 positions at least) for fast tests).
camera:
  height: 36
  width: 64
  fov_deg: 60.0
  grid_poses: 800
