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
  # Learning diagnostics of the learned planner, from ground truth (logged, never trained on):
  # occupancy and coverage-gain diagnostics every this many NBV steps and at the last; 0: none.
  diagnostics_every: 4
  # The map's quality at the same decisions (precision, recall, F-score of S_t against the true
  # surface): threshold, a fraction of the box diagonal (1 % and 2 % are reported beside it), and
  # the most points of a trajectory's S_t measured against the true surface (docs/evaluation.md).
  reconstruction_tau: 0.005
  reconstruction_points: 5000

# scenes room: every render's image size and field of view (short side), and the
# approximate pose-grid size per scene (coarse grid (2 x 2 x 2 positions at least) for fast tests).
camera:
  height: 36
  width: 64
  fov_deg: 60.0
  grid_poses: 800

# models room: network sizes. Lengths (d_min, d_max, tau) are in normalised units
# (scene lengths divided by the box diagonal); image size comes from `camera:`.
models:
  depth:
    encoder_width: 16
    decoder_channels: [8, 16, 16, 32, 64]
    num_planes: 16
    d_min: 0.02
    d_max: 2.0
    num_sources: 2
    ssim_weight: 0.85
    smoothness_weight: 0.001
    point_fraction: 0.05
    # Learning from scratch on CPU (docs/models.md, "What makes depth learn"): log-spaced planes
    # and output over the range the scenes need, an RGB cost beside the features, auto-masking,
    # and Depth Hints from a 8-plane sweep.
    plane_spacing: log
    output_spacing: log
    photometric_cost: true
    automask: true
    hint_planes: 8
    hint_window: 1
  history:
    elevation_bins: 7
    azimuth_bins: 14
    sh_degrees: 8
  occupancy:
    k: 8
    num_scales: 3
    downsample: 4
    surface_points: 2048
    local_width: 16
    local_heads: 2
    local_layers: 1
    global_points: 256
    global_width: 16
    point_width: 16
    history_width: 16
    head_width: 32
    head_layers: 3
    sh_degrees: 8
    knn_chunk: 4096
    knn: cdist               # "tree": scipy KD-tree on CPU, 1.2x faster cpu-preset steps, same neighbours (docs/models.md)
  coverage:
    width: 32
    heads: 2
    layers: 2
    ffn_width: 64
    num_samples: 64
    sh_degrees: 8
    occupancy_threshold: 0.1
    tau: 0.1

# memory_store room: the Zarr memory (url null: <run_dir>/memory.zarr). slots_per_explorer is
# K, the last K trajectories kept per explorer (paper: 10). compressor is the default codec of
# arrays whose schema entry picks none; prefetch_depth batches are built ahead per kind.
memory:
  url: null
  slots_per_explorer: 2
  compressor: {name: blosc-zstd, level: 3, shuffle: shuffle}
  prefetch_depth: 2
  batch_timeout_s: 10.0
  background_writer: true
  # true: only Zarr v3 core codecs (no predictors), for readers other than zarr-python;
  # more bytes (docs/memory_store.md). Fixed when the memory is created.
  portable: false
  cache_slots: 8

# workers room (explorer): trajectory loop and self-supervision. Lengths are fractions of the
# box diagonal; the carving margin schedule is the `margin:` group (conf/margin/).
explorer:
  steps: 8
  frames_per_step: 2
  initial_frames: 2
  proxies: 2000
  carving_tolerance: 0.01
  carving_threshold: 0.95
  history_tolerance: 0.01
  point_fraction: 0.1
  epsilon: 0.04
  cells: 50
  cell_capacity: 200
  refill_points: 200
  refill_every: 3
  sensor_range: 1.0
  occupancy_queries: 512
  surface_capacity: 0
  seed: 0
  # frustums: the proxies the step's own cameras may draw; all: every proxy above the occupancy
  # threshold, which learner.coverage_distant_steps > 0 needs (learner/distant_cameras.py).
  coverage_proxies: frustums
  # Where the explorer's networks and tensors run: auto (CUDA when torch sees a GPU), cpu, cuda, cuda:N.
  device: auto

# learner room: memory replay (counts per inserted step: the `replay:` group), AdamW with linear
# warm-up per network, augmentation, the cube initialisation, weights versions and checkpoints.
learner:
  lr: {depth: 1.0e-4, occupancy: 1.0e-4, coverage: 1.0e-4}
  batch: {depth: 2, occupancy: 1, coverage: 1}
  weight_decay: 0.01
  warmup_steps: 10
  tolerance: 2
  publish_every: 2
  checkpoint_every: 10
  augmentation: {brightness: 0.2, contrast: 0.2, saturation: 0.2, hue: 0.1, mirror_probability: 0.5,
                 rotation_probability: 0.5}
  initialisation: {iterations: 2, cubes: 3, surface_points: 500, proxies: 500, cameras: 3, lr: 1.0e-3}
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
