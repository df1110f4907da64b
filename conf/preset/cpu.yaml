# @package _global_
# Preset "cpu". Each room owns one top-level section below; edit only your own.
preset_name: cpu

# evaluation room (ground-truth coverage benchmark); lengths are fractions of the box diagonal.
evaluation:
  n_points: 20000
  steps: 100
  n_starts: 5
  frames_per_step: 4
  sensor_range: 1.0
  depth_tolerance: 0.005
  cover_distance: 0.012
  voxel_cells: 40
  ray_stride: 4
  progress: true

# scenes room: every render's image size and field of view (short side), and the
# approximate pose-grid size per scene (the paper's ~10,000-pose grid).
camera:
  height: 90
  width: 160
  fov_deg: 60.0
  grid_poses: 10000
