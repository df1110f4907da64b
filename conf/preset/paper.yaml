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
  ray_stride: 8
  progress: true
  # Learning diagnostics of the learned planner, from ground truth (logged, never trained on):
  # occupancy and coverage-gain diagnostics every this many NBV steps and at the last; 0: none.
  diagnostics_every: 10
  # The map's quality at the same decisions (precision, recall, F-score of S_t against the true
  # surface): threshold, a fraction of the box diagonal (1 % and 2 % are reported beside it), and
  # the most points of a trajectory's S_t measured against the true surface (docs/evaluation.md).
  reconstruction_tau: 0.005
  reconstruction_points: 5000

# scenes room: every render's image size and field of view (short side), and the
# approximate pose-grid size per scene (REFERENCE.md: 456 x 256, fov 60, ~10,000 poses).
camera:
  height: 256
  width: 456
  fov_deg: 60.0
  grid_poses: 10000

# models room: network sizes. Lengths (d_min, d_max, tau) are in normalised units
# (scene lengths divided by the box diagonal); image size comes from `camera:`.
models:
  depth:
    encoder_width: 64
    decoder_channels: [16, 32, 64, 128, 256]
    num_planes: 96
    d_min: 0.001
    d_max: 1.0
    num_sources: 2
    ssim_weight: 0.85
    smoothness_weight: 0.001
    point_fraction: 0.05
  history:
    elevation_bins: 7
    azimuth_bins: 14
    sh_degrees: 8
  occupancy:
    k: 16
    num_scales: 3
    downsample: 4
    surface_points: 100000
    local_width: 192
    local_heads: 4
    local_layers: 2
    global_points: 2048
    global_width: 128
    point_width: 64
    history_width: 64
    head_width: 256
    head_layers: 3
    sh_degrees: 8
    knn_chunk: 4096
    knn: cdist               # "tree": scipy KD-tree on CPU, 1.2x faster cpu-preset steps, same neighbours (docs/models.md)
  coverage:
    width: 256
    heads: 4
    layers: 3
    ffn_width: 320
    num_samples: 2048
    sh_degrees: 8
    occupancy_threshold: 0.1
    tau: 0.1

# memory_store room: the Zarr memory (url null: <run_dir>/memory.zarr). slots_per_explorer is
# K, the last K trajectories kept per explorer (paper: 10). compressor is the default codec of
# arrays whose schema entry picks none; prefetch_depth batches are built ahead per kind.
memory:
  url: null
  slots_per_explorer: 10
  compressor: {name: blosc-zstd, level: 3, shuffle: shuffle}
  prefetch_depth: 2
  batch_timeout_s: 30.0
  background_writer: true
  # true: only Zarr v3 core codecs (no predictors), for readers other than zarr-python;
  # more bytes (docs/memory_store.md). Fixed when the memory is created.
  portable: false
  cache_slots: 64

# workers room (explorer): trajectory loop and self-supervision (REFERENCE.md numbers). Lengths
# are fractions of the box diagonal; the carving margin schedule is the `margin:` group.
explorer:
  steps: 100
  frames_per_step: 4
  initial_frames: 2
  proxies: 100000
  carving_tolerance: 0.05
  carving_threshold: 0.95
  history_tolerance: 0.05
  point_fraction: 0.05
  epsilon: 0.01
  cells: 100
  cell_capacity: 1000
  refill_points: 1000
  refill_every: 20
  sensor_range: 1.0
  occupancy_queries: 4096
  surface_capacity: 0
  seed: 0
  # frustums: the proxies the step's own cameras may draw; all: every proxy above the occupancy
  # threshold, which learner.coverage_distant_steps > 0 needs (learner/distant_cameras.py).
  coverage_proxies: frustums
  # Where the explorer's networks and tensors run: auto (CUDA when torch sees a GPU), cpu, cuda, cuda:N.
  device: auto

# learner room (REFERENCE): AdamW, depth lr 1e-4, occupancy/coverage 1e-4 (no pretraining),
# 200 warm-up steps, depth batch 4 frames; replay counts per inserted step: the `replay:` group.
learner:
  lr: {depth: 1.0e-4, occupancy: 1.0e-4, coverage: 1.0e-4}
  batch: {depth: 4, occupancy: 1, coverage: 1}
  weight_decay: 0.01
  warmup_steps: 200
  tolerance: 10
  publish_every: 10
  checkpoint_every: 500
  augmentation: {brightness: 0.2, contrast: 0.2, saturation: 0.2, hue: 0.1, mirror_probability: 0.5,
                 rotation_probability: 0.5}
  initialisation: {iterations: 300, cubes: 4, surface_points: 10000, proxies: 10000, cameras: 8, lr: 1.0e-3}
  # A weights file the networks start from instead (no cube initialisation); null: fresh.
  initial_weights: null
  # Distant cameras in the coverage replay: the pose frames of steps t - K .. t + K of the item's
  # trajectory, their gains recounted against S_t (learner/distant_cameras.py); 0: the paper's main setup.
  coverage_distant_steps: 0
  # Depth Hints swept once per replayed stored window and kept, at most this many MiB (learner/hint_cache.py;
  # about 72 kB a window at 160 x 90); 0: swept again at every replay (the same hints, slower).
  hint_cache_mb: 512
  # Where the learner trains: auto (CUDA when torch sees a GPU), cpu, cuda, cuda:N.
  device: auto
