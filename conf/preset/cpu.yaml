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
  # Learning diagnostics of the learned planner, from ground truth (logged, never trained on):
  # occupancy and coverage-gain diagnostics every this many NBV steps and at the last; 0: none.
  diagnostics_every: 10
  # The map's quality at the same decisions (precision, recall, F-score of S_t against the true
  # surface): threshold, a fraction of the box diagonal (1 % and 2 % are reported beside it), and
  # the most points of a trajectory's S_t measured against the true surface (docs/evaluation.md).
  reconstruction_tau: 0.005
  reconstruction_points: 5000

# scenes room: every render's image size and field of view (short side), and the
# approximate pose-grid size per scene (the paper's ~10,000-pose grid).
camera:
  height: 90
  width: 160
  fov_deg: 60.0
  supersample: 2
  grid_poses: 10000

# models room: network sizes. Lengths (d_min, d_max, tau) are in normalised units
# (scene lengths divided by the box diagonal); image size comes from `camera:`.
models:
  depth:
    encoder_width: 32
    decoder_channels: [16, 16, 32, 64, 128]
    num_planes: 48
    d_min: 0.02
    d_max: 2.0
    num_sources: 2
    ssim_weight: 0.85
    smoothness_weight: 0.001
    point_fraction: 0.05
    # Learning from scratch on CPU (docs/models.md, "What makes depth learn"): log-spaced planes
    # and output over the range the scenes need, an RGB cost beside the features, auto-masking,
    # and Depth Hints from a 32-plane sweep.
    plane_spacing: log
    output_spacing: log
    photometric_cost: true
    automask: true
    hint_planes: 32
    hint_window: 1
  history:
    elevation_bins: 7
    azimuth_bins: 14
    sh_degrees: 8
  occupancy:
    k: 8
    num_scales: 3
    downsample: 4
    surface_points: 4096
    local_width: 32
    local_heads: 2
    local_layers: 1
    global_points: 512
    global_width: 32
    point_width: 32
    history_width: 32
    head_width: 64
    head_layers: 3
    sh_degrees: 8
    knn_chunk: 4096
    knn: cdist               # "tree": scipy KD-tree on CPU, 1.2x faster cpu-preset steps, same neighbours (docs/models.md)
  coverage:
    width: 64
    heads: 4
    layers: 3
    ffn_width: 128
    num_samples: 128
    sh_degrees: 8
    occupancy_threshold: 0.1
    tau: 0.1

# memory_store room: the Zarr memory (url null: <run_dir>/memory.zarr). slots_per_explorer is
# K, the last K trajectories kept per explorer (paper: 10). compressor is the default codec of
# arrays whose schema entry picks none; prefetch_depth batches are built ahead per kind.
memory:
  url: null
  slots_per_explorer: 5
  compressor: {name: blosc-zstd, level: 3, shuffle: shuffle}
  prefetch_depth: 2
  batch_timeout_s: 30.0
  background_writer: true
  # true: only Zarr v3 core codecs (no predictors), for readers other than zarr-python;
  # more bytes (docs/memory_store.md). Fixed when the memory is created.
  portable: false
  cache_slots: 64

# workers room (explorer): trajectory loop and self-supervision. Lengths are fractions of the
# box diagonal; the carving margin schedule is the `margin:` group (conf/margin/).
explorer:
  steps: 100
  frames_per_step: 4
  initial_frames: 2
  proxies: 5000
  carving_tolerance: 0.02
  carving_threshold: 0.95
  history_tolerance: 0.02
  point_fraction: 0.05
  epsilon: 0.02
  cells: 100
  cell_capacity: 300
  refill_points: 300
  refill_every: 20
  sensor_range: 1.0
  occupancy_queries: 2048
  surface_capacity: 0
  seed: 0
  # frustums: the proxies the step's own cameras may draw; all: every proxy above the occupancy
  # threshold, which learner.coverage_distant_steps > 0 needs (learner/distant_cameras.py).
  # all here: the shipped weights were trained with distant cameras (docs/weights.md).
  coverage_proxies: all
  # Where the explorer's networks and tensors run: auto (CUDA when torch sees a GPU), cpu, cuda, cuda:N.
  device: auto

# learner room: memory replay (counts per inserted step: the `replay:` group), AdamW with linear
# warm-up per network, augmentation, the cube initialisation, weights versions and checkpoints.
learner:
  lr: {depth: 1.0e-4, occupancy: 1.0e-4, coverage: 1.0e-4}
  batch: {depth: 2, occupancy: 1, coverage: 1}
  weight_decay: 0.01
  warmup_steps: 200
  tolerance: 4
  publish_every: 10
  checkpoint_every: 200
  augmentation: {brightness: 0.2, contrast: 0.2, saturation: 0.2, hue: 0.1, mirror_probability: 0.5,
                 rotation_probability: 0.5}
  initialisation: {iterations: 50, cubes: 4, surface_points: 2000, proxies: 2000, cameras: 4, lr: 1.0e-3}
  # A weights file the networks start from instead (no cube initialisation); null: fresh.
  initial_weights: null
  # Distant cameras in the coverage replay: the pose frames of steps t - K .. t + K of the item's
  # trajectory, their gains recounted against S_t (learner/distant_cameras.py); 0: the paper's main
  # setup (the paper preset). 3 here: with it the planner learns to rank candidates in other
  # directions (monuments, perfect depth: AUC 0.568 -> 0.660 at equal data; docs/weights.md).
  coverage_distant_steps: 3
  # Depth Hints swept once per replayed stored window and kept, at most this many MiB (learner/hint_cache.py;
  # about 72 kB a window at 160 x 90); 0: swept again at every replay (the same hints, slower).
  hint_cache_mb: 512
  # Where the learner trains: auto (CUDA when torch sees a GPU), cpu, cuda, cuda:N.
  device: auto
