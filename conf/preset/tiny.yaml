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
