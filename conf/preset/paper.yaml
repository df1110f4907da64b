# @package _global_
# Preset "paper". Each room owns one top-level section below; edit only your own.
preset_name: paper

# evaluation room (ground-truth coverage benchmark); lengths are fractions of the box diagonal.
evaluation:
  n_points: 100000
  steps: 100
  n_starts: 5
  frames_per_step: 4
  sensor_range: 1.0
  depth_tolerance: 0.005
  cover_distance: 0.005
  voxel_cells: 64
  ray_stride: 4
  progress: true
